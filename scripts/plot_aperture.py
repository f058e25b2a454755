#!/usr/bin/env python3
"""Aperture against time for one sentence (issue 12): ours with and without coarticulation,
the phones along the time axis, and a stretch of the real talker of the same length.

Renders TEXT with `miketalk say` twice (the default coarticulation, and `--coarticulation
none`, the paper's morph), takes its phones from `miketalk phonemes`, and measures the
inner-lip aperture over the inter-ocular distance of every frame with dlib's 68 points, as
scripts/lip_metrics.py does. The real talker's phones are unknown, so its panel is the
curve only: the stretch of the FG-NET clip of the sentence's length with the most syllables
(upward crossings of SYLLABLE IOD, the aperture smoothed over 3 frames; ties to the most
motion), from the clip itself or from lip_metrics.py's JSON of it (--real-json, which skips
the half minute of dlib on the whole clip). The most motion alone picks a mouth held open.
The plot holds numbers only, no pixel of the clip.

Needs what lip_metrics.py needs, and matplotlib; `scripts/life-metrics.sh --plot` sets up
the venv. Usage: scripts/plot_aperture.py [--text TEXT] [--miketalk BIN] [--voice NAME]
       [--real CLIP.mp4 | --real-json FRANCK.json] [-o docs/aperture.png]"""

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

# lip_metrics is imported from beside this script: no __pycache__ left in the checkout.
sys.dont_write_bytecode = True
sys.path.insert(0, str(Path(__file__).resolve().parent))
from lip_metrics import CLOSED_BELOW, aperture_series, read_timeline  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_TEXT = "My father saw a large car parked by the dark barn."
# Halfway between closed lips (0.03) and a vowel's opening: one upward crossing a syllable.
SYLLABLE = 0.08


def run(command):
    """Runs a command to success; its standard output as text."""
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, command))} failed: {done.stderr.strip()}")
    return done.stdout


def render(miketalk, text, voice, folder):
    """The two renders' (label, aperture series, fps) and the sentence's phones."""
    voice_args = ["--voice", voice] if voice else []
    timeline = folder / "phones.tsv"
    timeline.write_text(run([miketalk, "phonemes", text, *voice_args]))
    curves = []
    for label, extra in (("miketalk (coarticulation)", []),
                         ("miketalk --coarticulation none (the paper's)",
                          ["--coarticulation", "none"])):
        mp4 = folder / f"{len(curves)}.mp4"
        run([miketalk, "say", text, "-o", str(mp4), *voice_args, *extra])
        series, fps, _ = aperture_series(mp4, 0, None, 10, None)
        curves.append((label, series, fps))
    return curves, read_timeline(timeline)


def real_stretch(args, seconds):
    """(series, fps, first frame) of the real talker's most active stretch of `seconds`."""
    if args.real_json:
        report = json.loads(args.real_json.read_text())
        series = np.array([np.nan if v is None else v for v in report["aperture"]])
        fps = float(report["fps"])
    else:
        if not args.real.is_file():
            raise SystemExit(f"{args.real}: no real clip (scripts/fetch-franck.sh fetches it)")
        series, fps, _ = aperture_series(args.real, 0, None, 10, None)
    length = min(int(round(seconds * fps)), len(series))
    filled = np.where(np.isnan(series), 0.0, series)
    smoothed = np.convolve(filled, np.ones(3) / 3, mode="same")
    rises = ((smoothed[:-1] < SYLLABLE) & (smoothed[1:] >= SYLLABLE)).astype(float)
    motion = np.abs(np.diff(filled))
    window = np.ones(length - 1)
    # Syllables first, motion (under one syllable's worth of score) for ties.
    score = np.convolve(rises, window, "valid") + np.convolve(motion, window, "valid") / (
        motion.sum() + 1.0)
    start = int(np.argmax(score))
    return series[start:start + length], fps, start


def plot(curves, phones, real, title, output):
    """Two panels on one aperture scale: ours with the phones, the real talker's stretch."""
    real_series, real_fps, real_first = real
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(11, 6), sharey=True,
                                      gridspec_kw={"hspace": 0.45})
    for (label, series, fps), style in zip(curves, ("-", "--")):
        t = np.arange(len(series)) / fps
        top.plot(t, series, style, lw=1.6, label=label)
    high = max(np.nanmax(s) for _, s, _ in curves)
    high = max(high, np.nanmax(real_series)) * 1.1
    marks, names = [], []
    for start, end, phone, label in phones:
        top.axvline(start, color="0.85", lw=0.6, zorder=0)
        name = label or phone
        if name not in ("sil", "pau"):
            marks.append((start + end) / 2)
            names.append(name)
    # The phones along a time axis of their own, above the curves.
    above = top.secondary_xaxis("top")
    above.set_xticks(marks, names, fontsize=8)
    above.tick_params(length=0)
    for ax in (top, bottom):
        ax.axhline(CLOSED_BELOW, color="0.6", lw=0.8, ls=":")
        ax.set_ylim(0, high)
        ax.set_ylabel("inner-lip aperture / IOD")
    top.set_xlim(0, max(len(s) / f for _, s, f in curves))
    top.set_xlabel("time (s); above, each phone by its paper label")
    top.legend(loc="upper right", fontsize=8, frameon=False)
    top.set_title(f"our render of \u201c{title}\u201d", fontsize=10, loc="left", pad=18)
    t = np.arange(len(real_series)) / real_fps
    bottom.plot(t, real_series, color="0.2", lw=1.6)
    bottom.set_xlim(0, top.get_xlim()[1])
    bottom.set_xlabel(f"time (s) from frame {real_first} of the clip")
    bottom.set_title("the real talker (FG-NET franck): the stretch of that length with the most "
                     "syllables (its phones are unknown)", fontsize=10, loc="left")
    fig.savefig(output, dpi=110, bbox_inches="tight")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--text", default=DEFAULT_TEXT, help="the sentence")
    parser.add_argument("--miketalk", type=Path, default=ROOT / "target/release/miketalk",
                        help="the miketalk binary (default target/release/miketalk)")
    parser.add_argument("--voice", help="the Festival voice (default: miketalk's)")
    cache = Path.home() / ".cache/miketalk"
    parser.add_argument("--real", type=Path, default=cache / "franck.mp4",
                        help="the real clip (default ~/.cache/miketalk/franck.mp4)")
    parser.add_argument("--real-json", type=Path,
                        help="lip_metrics.py's JSON of the real clip, instead of measuring it")
    parser.add_argument("-o", "--output", type=Path, default=ROOT / "docs/aperture.png")
    args = parser.parse_args()
    if not args.miketalk.is_file():
        raise SystemExit(f"{args.miketalk}: no miketalk binary (cargo build --release)")

    with tempfile.TemporaryDirectory() as folder:
        curves, phones = render(args.miketalk, args.text, args.voice, Path(folder))
    seconds = max(len(s) / fps for _, s, fps in curves)
    real = real_stretch(args, seconds)
    plot(curves, phones, real, args.text, args.output)
    for label, series, _ in curves:
        print(f"{label}: {len(series)} frames, aperture median {np.nanmedian(series):.3f}, "
              f"max {np.nanmax(series):.3f}, mean |change| a frame "
              f"{np.nanmean(np.abs(np.diff(series))):.3f}", file=sys.stderr)
    print(f"real talker: frames {real[2]}-{real[2] + len(real[0])}, median "
          f"{np.nanmedian(real[0]):.3f}, max {np.nanmax(real[0]):.3f}, mean |change| a frame "
          f"{np.nanmean(np.abs(np.diff(real[0]))):.3f}", file=sys.stderr)
    print(f"wrote {args.output}", file=sys.stderr)


if __name__ == "__main__":
    main()
