#!/usr/bin/env bash
# Runs scripts/lip_metrics.py (dlib's 68-point lip measures of a video, issue 12) in a venv
# of its own under miketalk's cache, creating it and installing the pinned packages below
# the first time, and again only when the pins change. dlib's landmark model comes with
# face-recognition-models at install time and is never committed. Needs python3 with venv,
# and ffmpeg. Arguments go to the script: scripts/lip-metrics.sh VIDEO.mp4 [--timeline T.tsv] …
set -euo pipefail

CACHE="${MIKETALK_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/miketalk}"
VENV="$CACHE/venv-lips"
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# face-recognition-models finds its model with pkg_resources, which setuptools 75 still has.
PINS="dlib-bin==20.0.1.post1 face-recognition-models==0.3.0 numpy==2.4.6 setuptools==75.8.2"

mkdir -p "$CACHE"
exec 9>"$CACHE/venv-lips.lock"
flock 9
if [ "$(cat "$VENV/.pins" 2>/dev/null)" != "$PINS" ]; then
  echo "lip-metrics: setting up $VENV" >&2
  rm -rf "$VENV"
  python3 -m venv "$VENV"
  # shellcheck disable=SC2086
  "$VENV/bin/pip" install --quiet --disable-pip-version-check $PINS >&2
  echo "$PINS" >"$VENV/.pins"
fi
flock -u 9
exec "$VENV/bin/python" "$HERE/lip_metrics.py" "$@"
