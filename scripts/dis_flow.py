#!/usr/bin/env python3
"""OpenCV's DIS optical flow (preset medium, one thread) for the pairs a folder holds, for
the DIS-driven anchor of `cargo bench --bench franck_triplets`: for each a_K.png and
b_K.png it writes fwd_K.flo (a to b: the pixel at x in a is at x + flow in b) and
bwd_K.flo (b to a), Middlebury .flo files. Needs opencv-python-headless and numpy (PyPI),
which are outside miketalk's own build:  pip install opencv-python-headless numpy
Usage: scripts/dis_flow.py FOLDER"""

import sys
from pathlib import Path

import cv2
import numpy as np


def write_flo(path, flow):
    h, w = flow.shape[:2]
    with open(path, "wb") as f:
        f.write(np.array([202021.25], "<f4").tobytes())
        f.write(np.array([w, h], "<i4").tobytes())
        f.write(np.ascontiguousarray(flow, "<f4").tobytes())


def main():
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    folder = Path(sys.argv[1])
    pairs = sorted(folder.glob("a_*.png"))
    if not pairs:
        raise SystemExit(f"no a_*.png in {folder}")
    cv2.setNumThreads(1)
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    for a_path in pairs:
        k = a_path.stem.split("_", 1)[1]
        a = cv2.imread(str(a_path), cv2.IMREAD_GRAYSCALE)
        b = cv2.imread(str(folder / f"b_{k}.png"), cv2.IMREAD_GRAYSCALE)
        if a is None or b is None or a.shape != b.shape:
            raise SystemExit(f"pair {k} in {folder} is missing or of two sizes")
        write_flo(folder / f"fwd_{k}.flo", dis.calc(a, b, None))
        write_flo(folder / f"bwd_{k}.flo", dis.calc(b, a, None))
    print(f"DIS medium: {len(pairs)} pairs in {folder}")


if __name__ == "__main__":
    main()
