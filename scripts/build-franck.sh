#!/usr/bin/env bash
# Builds the default face model, franck, from the FG-NET clip that fetch-franck.sh cached:
# `miketalk model extract` with models/franck/frames.toml, then `miketalk model build`, into
# miketalk's data folder (where `say` and `serve` look for it). Then draws the frames of a
# rendered sentence into docs/franck-sentence.png for the README (not committed: frames of
# the clip are not ours to publish). Skips the work when the model was built from the same
# frame list and the same model code.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
CACHE="${MIKETALK_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/miketalk}"
DATA="${MIKETALK_DATA:-${XDG_DATA_HOME:-$HOME/.local/share}/miketalk}"
MODELS="$DATA/models"
MODEL="$MODELS/franck.mtm"
STAMP="$MODELS/franck.stamp"
CLIP="$CACHE/franck.mp4"
BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/miketalk"

# What the model is made from: the frame list and the code that turns it into a model.
stamp=$(cd "$ROOT" && cat models/franck/frames.toml src/register.rs src/flow/*.rs src/model/*.rs \
  | sha256sum | cut -d' ' -f1)
if [ -f "$MODEL" ] && [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$stamp" ] \
  && [ -f "$ROOT/docs/franck-sentence.png" ]; then
  echo "build-franck: $MODEL is up to date"
  exit 0
fi

echo "build-franck: building miketalk"
cargo build --release --quiet --manifest-path "$ROOT/Cargo.toml"
visemes="$CACHE/franck-visemes"
echo "build-franck: extracting the 16 visemes into $visemes"
"$BIN" model extract --video "$CLIP" --frames "$ROOT/models/franck/frames.toml" -o "$visemes" >/dev/null
mkdir -p "$MODELS"
"$BIN" model build "$visemes/manifest.toml" -o "$MODEL"
echo "$stamp" > "$STAMP"

# The README's picture: every third frame of a rendered sentence, with the default model.
sentence="$CACHE/franck-sentence.mp4"
"$BIN" say "Mama made a pie for Bob." -o "$sentence"
mkdir -p "$ROOT/docs"
"$BIN" video sheet "$sentence" --start 6 --every 3 --count 16 --crop 110,100,160,176 --scale 0.75 \
  --columns 8 -o "$ROOT/docs/franck-sentence.png"
echo "build-franck: $MODEL, and docs/franck-sentence.png"
