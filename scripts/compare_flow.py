#!/usr/bin/env python3
"""OpenCV's DIS and Farneback flows on the pairs `cargo bench --bench flow_compare` writes,
scored as miketalk's accuracy test scores its own: mean end-point error and the share of
pixels over 1 px, 16 px away from the borders. Needs opencv-python-headless (PyPI), which
is outside miketalk's own build:  pip install opencv-python-headless
Usage: scripts/compare_flow.py [target/flow-pairs]"""

import sys
import time
from pathlib import Path

import cv2
import numpy as np


def read_flo(path):
    data = Path(path).read_bytes()
    if np.frombuffer(data[:4], "<f4")[0] != 202021.25:
        raise SystemExit(f"{path} is not a .flo file")
    w, h = np.frombuffer(data[4:12], "<i4")
    return np.frombuffer(data[12:], "<f4").reshape(h, w, 2)


def endpoint_error(estimate, truth, margin=16):
    h, w = truth.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w]
    tx, ty = xs + truth[..., 0], ys + truth[..., 1]
    keep = (xs >= margin) & (xs < w - margin) & (ys >= margin) & (ys < h - margin)
    keep &= (tx >= margin) & (ty >= margin) & (tx <= w - margin) & (ty <= h - margin)
    e = np.linalg.norm(estimate - truth, axis=2)[keep]
    return e.mean(), (e > 1.0).mean()


def main():
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "target/flow-pairs")
    pairs = sorted(folder.glob("truth_*.flo"))
    if not pairs:
        raise SystemExit(f"no pairs in {folder}: run `cargo bench --bench flow_compare` first")
    methods = {
        "DIS medium": lambda b, a: cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(b, a, None),
        "DIS fast": lambda b, a: cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST).calc(b, a, None),
        "Farneback": lambda b, a: cv2.calcOpticalFlowFarneback(b, a, None, 0.5, 5, 15, 5, 7, 1.5, 0),
    }
    cv2.setNumThreads(1)
    for name, method in methods.items():
        scores, seconds = [], 0.0
        for truth_path in pairs:
            k = truth_path.stem.split("_")[1]
            a = cv2.imread(str(folder / f"a_{k}.png"), cv2.IMREAD_GRAYSCALE)
            b = cv2.imread(str(folder / f"b_{k}.png"), cv2.IMREAD_GRAYSCALE)
            started = time.perf_counter()
            estimate = method(b, a)
            seconds += time.perf_counter() - started
            scores.append(endpoint_error(estimate, read_flo(truth_path)))
        epe = np.mean([s[0] for s in scores])
        over = np.mean([s[1] for s in scores]) * 100
        print(f"{name}: EPE {epe:.3f} px, {over:.2f} % over 1 px, {seconds / len(pairs) * 1e3:.0f} ms per pair")


if __name__ == "__main__":
    main()
