#!/usr/bin/env bash
# Runs scripts/life_metrics.py (dlib's blinks and head motion of a video, issue 12), or with
# `--plot` first scripts/plot_aperture.py, in the venv scripts/lip-metrics.sh keeps: the
# same pins (read from that script, so the two never fight over the venv), plus matplotlib
# for the plot, installed beside them when missing. Needs python3 with venv, and ffmpeg.
# scripts/life-metrics.sh VIDEO.mp4 [--reference REAL.json] … | --plot [plot arguments]
set -euo pipefail

CACHE="${MIKETALK_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/miketalk}"
VENV="$CACHE/venv-lips"
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
PINS="$(sed -n 's/^PINS="\(.*\)"$/\1/p' "$HERE/lip-metrics.sh")"
PLOT_PINS="matplotlib==3.10.8"
[ -n "$PINS" ] || { echo "life-metrics: no PINS line in $HERE/lip-metrics.sh" >&2; exit 1; }

mkdir -p "$CACHE"
exec 9>"$CACHE/venv-lips.lock"
flock 9
if [ "$(cat "$VENV/.pins" 2>/dev/null)" != "$PINS" ]; then
  echo "life-metrics: setting up $VENV" >&2
  rm -rf "$VENV"
  python3 -m venv "$VENV"
  # shellcheck disable=SC2086
  "$VENV/bin/pip" install --quiet --disable-pip-version-check $PINS >&2
  echo "$PINS" >"$VENV/.pins"
fi
script="$HERE/life_metrics.py"
if [ "${1:-}" = "--plot" ]; then
  shift
  script="$HERE/plot_aperture.py"
  if [ "$(cat "$VENV/.plot-pins" 2>/dev/null)" != "$PLOT_PINS" ]; then
    echo "life-metrics: installing $PLOT_PINS into $VENV" >&2
    # shellcheck disable=SC2086
    "$VENV/bin/pip" install --quiet --disable-pip-version-check $PLOT_PINS >&2
    echo "$PLOT_PINS" >"$VENV/.plot-pins"
  fi
fi
flock -u 9
exec "$VENV/bin/python" "$script" "$@"
