#!/usr/bin/env bash
# Builds the default face model, franck, from the FG-NET clip that fetch-franck.sh cached:
# `miketalk model extract` with models/franck/frames.toml, then `miketalk model build`, into
# miketalk's data folder (where `say` and `serve` look for it). Then draws the frames of a
# rendered sentence into docs/franck-sentence.png for the README (not committed: frames of
# the clip are not ours to publish). Each step is skipped when what it is made from has not
# changed. Run it as the user who will run miketalk: the model goes into their data folder.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
CACHE="${MIKETALK_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/miketalk}"
DATA="${MIKETALK_DATA:-${XDG_DATA_HOME:-$HOME/.local/share}/miketalk}"
MODELS="$DATA/models"
MODEL="$MODELS/franck.mtm"
CLIP="$CACHE/franck.mp4"
PICTURE="$ROOT/docs/franck-sentence.png"
BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/miketalk"

if [ ! -f "$CLIP" ]; then
  echo "build-franck: $CLIP is missing: run scripts/fetch-franck.sh first" >&2
  exit 1
fi
if ! command -v cargo >/dev/null 2>&1; then
  echo "build-franck: cargo is not on the PATH: install Rust (rustup) first" >&2
  exit 1
fi

# What each product is made from: the frame list, the clip and the code that turns them
# into a model; then the model and the code that renders it.
digest() { (cd "$ROOT" && cat "$@" | sha256sum | cut -d' ' -f1); }
model_stamp=$(digest models/franck/frames.toml Cargo.lock crates/core/src/register.rs crates/core/src/flow/*.rs \
  crates/core/src/model/*.rs crates/core/src/video/*.rs; sha256sum "$CLIP" | cut -d' ' -f1)
model_current() { [ -f "$MODEL" ] && [ "$(cat "$MODEL.stamp" 2>/dev/null)" = "$model_stamp" ]; }

echo "build-franck: building miketalk"
cargo build --release --quiet --manifest-path "$ROOT/Cargo.toml"

if model_current; then
  echo "build-franck: $MODEL is up to date"
else
  visemes="$CACHE/franck-visemes"
  echo "build-franck: extracting the 16 visemes and the eye frames into $visemes"
  "$BIN" model extract --video "$CLIP" --frames "$ROOT/models/franck/frames.toml" \
    -o "$visemes" >/dev/null
  mkdir -p "$MODELS"
  "$BIN" model build "$visemes/manifest.toml" -o "$MODEL"
  echo "$model_stamp" > "$MODEL.stamp"
fi

# The README's picture: every third frame of a rendered sentence.
picture_stamp="$model_stamp $(sha256sum "$BIN" | cut -d' ' -f1)"
if [ -f "$PICTURE" ] && [ "$(cat "$PICTURE.stamp" 2>/dev/null)" = "$picture_stamp" ]; then
  echo "build-franck: $PICTURE is up to date"
  exit 0
fi
sentence="$CACHE/franck-sentence.mp4"
"$BIN" say "Mama made a pie for Bob." --model "$MODEL" -o "$sentence"
mkdir -p "$ROOT/docs"
"$BIN" video sheet "$sentence" --start 6 --every 3 --count 16 --crop 110,100,160,176 \
  --scale 0.75 --columns 8 -o "$PICTURE"
echo "$picture_stamp" > "$PICTURE.stamp"
echo "build-franck: $PICTURE"
