#!/usr/bin/env python3
"""Blinks and head motion of a talking-face video, measured with dlib's 68-point landmarks
(issue 12): eye aspect ratio per frame, blinks, head rotation and translation speeds, jumps.

Per frame, from dlib's 68 points (0-based):
- EAR, the eye aspect ratio of Soukupova & Cech (2016), (|p2-p6| + |p3-p5|) / (2 |p1-p4|)
  for each eye (36-41, 42-47), averaged over both.
- Head pose: a similarity (Umeyama) fit of the stable points (nose bridge 27-30 and the
  four eye corners 36 39 42 45, which neither the lips nor the lids move) onto the first
  frame's: its in-plane rotation (degrees) and scale; translation is the stable points'
  centroid displacement (px of the video, and in inter-ocular distances, IOD: between the
  centres of the two eyes).

Blinks: each frame's open-eye EAR is the median EAR of the 2 s around it (blinks are sharp
dips; a slow lowering of the eyes moves that median with it). A blink starts when the EAR
falls under CLOSE x that (0.75) and ends once it is back over REOPEN x that (0.90), the
hysteresis keeping tracker noise from splitting one blink in two; its duration is the run
of frames under REOPEN around the dip (the whole lid movement, not only the closed part),
frames / fps. Runs over 1 s are reported as long closures (eyes shut or cast down), not
blinks.

Head motion: the rotation and centroid series are smoothed with a Gaussian of SMOOTH ms
(dlib jitters by a fraction of a pixel a frame; see --smooth-ms), then differentiated: mean
|angular velocity| in deg/s and mean |translational velocity| (2-D) in px/s and IOD/s. On a
render whose head does not move, these are the tracker's noise floor. Jumps: the raw
(unsmoothed) frame-to-frame rotation and centroid change, per second; with a reference,
frames whose change exceeds 1.2x the reference's largest are counted.

Head pose, speaking and at rest: frames are speaking where the inner lips' opening (points
62-66, in IOD) varies, its SD over the second around over ACTIVE_SD (0.012 IOD; a still
mouth's tracker noise is 0.003-0.008), runs and gaps under 0.5 s merged into their
neighbours; or all frames one class (--activity speaking|idle, for a render known to be
one). Per class: the rotation's SD (deg) and the translation's (the centroid's x and y SDs
combined, IOD) about the class's mean, and the RMS of the smoothed translational speed
(IOD/s) over its frames.

With --reference REAL.json (this script's output on the real talker), checks: blink rate
10-25 a minute, their median duration 150-400 ms and at least 60 % of them within it (the
real talker's own blinks, measured so: 79 %, 64 % in his first minute), angular and
translational speed (IOD/s) within 0.5-1.5x the reference's, no jump beyond 1.2x the
reference's largest; prints one FAIL line per failure and exits 1.

Needs what scripts/lip_metrics.py needs; scripts/life-metrics.sh sets up its venv.
Usage: scripts/life_metrics.py VIDEO [--reference REAL.json] [--landmarks CACHE.npz]
       [--frames START:END] [--detect-every N] [--smooth-ms MS] [--activity auto|speaking|idle]
       [-o OUT.json]"""

import argparse
import json
import os
import sys
from pathlib import Path

import dlib
import face_recognition_models
import numpy as np

# lip_metrics is imported from beside this script: no __pycache__ left in the checkout.
sys.dont_write_bytecode = True
sys.path.insert(0, str(Path(__file__).resolve().parent))
from lip_metrics import frames, nan_none, parse_range, probe  # noqa: E402

RIGHT_EYE = list(range(36, 42))
LEFT_EYE = list(range(42, 48))
# The nose bridge and the four eye corners: the nose base (31-35) follows the upper lip and
# the eyelids blink, so on a render with a still head, adding either triples the measured
# rotation (0.30 deg/s without them, 0.54 with the nose base, on a 6-s sentence).
STABLE = [27, 28, 29, 30, 36, 39, 42, 45]

CLOSE = 0.75
REOPEN = 0.90
BLINKS_PER_MINUTE = (10.0, 25.0)
BLINK_MS = (150.0, 400.0)
# Of the blinks, the share that must last BLINK_MS: measured this way (whole frames, the
# slow reopening included), 79 % of the real talker's 61 blinks do (the rest 42-792 ms),
# and 64 %, 86 % and 80 % in each of his first three minutes.
IN_RANGE_SHARE = 0.6
# A jump: a frame-to-frame change beyond this times the reference's largest. The real clip
# measured from another first frame (the tracker starts elsewhere) reaches 1.04x its own.
JUMP_MARGIN = 1.2
SPEED_RATIO = (0.5, 1.5)
POSE_RATIO = (0.6, 1.5)
# Speaking: the inner lips' opening varies by more than this (SD over ACTIVE_WINDOW_S, IOD).
ACTIVE_SD = 0.012
ACTIVE_WINDOW_S = 1.0
ACTIVE_MERGE_S = 0.5
# A class is compared when it has this many seconds.
CLASS_MIN_S = 10.0
# A dip longer than this is an eye closure (or a look down), not a blink.
LONG_CLOSURE_MS = 1000.0


def iod(points):
    """Inter-ocular distance: between the centres of the two eyes."""
    return float(np.linalg.norm(points[RIGHT_EYE].mean(0) - points[LEFT_EYE].mean(0)))


def box_from(points, calibration):
    """The face box the detector would give for these landmarks: the detector's box on the
    calibration frame, carried by the landmarks' centroid and IOD (so the box follows the
    face smoothly instead of jumping with each detection's 8-px quantisation)."""
    (dx, dy, half_w, half_h) = calibration
    size = iod(points)
    cx, cy = points.mean(0)
    cx, cy = cx + dx * size, cy + dy * size
    return dlib.rectangle(int(round(cx - half_w * size)), int(round(cy - half_h * size)),
                          int(round(cx + half_w * size)), int(round(cy + half_h * size)))


def calibrate(points, box):
    """The detector box relative to the landmarks' centroid, in IOD units."""
    size = iod(points)
    cx, cy = points.mean(0)
    bx, by = (box.left() + box.right()) / 2, (box.top() + box.bottom()) / 2
    return ((bx - cx) / size, (by - cy) / size, box.width() / 2 / size, box.height() / 2 / size)


def overlap(a, b):
    """Intersection over union of two dlib rectangles."""
    inter = a.intersect(b).area() if a.intersect(b).width() > 0 else 0
    union = a.area() + b.area() - inter
    return inter / union if union else 0.0


def landmarks(video, start, end, detect_every, upscale):
    """The 68 points of frames [start, end), in the video's pixels, NaN where no face was
    found; the face is detected on the first frame, then followed from the previous frame's
    landmarks, the detector checking every `detect_every` frames (a new box when the two
    disagree, IoU < 0.5) and taking over when the face is lost."""
    width, height, fps = probe(video)
    if upscale is None:
        upscale = 2 if height < 400 else 1
    detector = dlib.get_frontal_face_detector()
    predictor = dlib.shape_predictor(face_recognition_models.pose_predictor_model_location())
    out, previous, calibration, since = [], None, None, 0
    for index, frame in enumerate(frames(video, width, height, upscale)):
        if index < start:
            continue
        if end is not None and index >= end:
            break
        box = box_from(previous, calibration) if previous is not None else None
        if box is None or since >= detect_every:
            found = detector(frame, 0)
            since = 0
            if len(found):
                detected = max(found, key=lambda r: r.area())
                if box is None or overlap(box, detected) < 0.5:
                    box, calibration = detected, None
            elif box is None:
                out.append(np.full((68, 2), np.nan))
                continue
        since += 1
        shape = predictor(frame, box)
        points = np.array([(p.x, p.y) for p in shape.parts()], dtype=float)
        if calibration is None:
            calibration = calibrate(points, box)
        previous = points
        out.append(points / upscale)
    return np.array(out), fps, upscale


def cached_landmarks(video, args):
    """landmarks(), kept in --landmarks FILE while the video and the options are the same."""
    stat = os.stat(video)
    key = f"{Path(video).resolve()}|{stat.st_size}|{stat.st_mtime_ns}|{args.frames}|" \
          f"{args.detect_every}|{args.upscale}"
    cache = args.landmarks
    if cache and cache.is_file():
        stored = np.load(cache, allow_pickle=False)
        if str(stored["key"]) == key:
            return stored["points"], float(stored["fps"]), int(stored["upscale"])
    start, end = args.frames
    points, fps, upscale = landmarks(video, start, end, args.detect_every, args.upscale)
    if cache:
        np.savez_compressed(cache, key=key, points=points, fps=fps, upscale=upscale)
    return points, fps, upscale


def eye_aspect_ratio(points):
    """Mean EAR of both eyes for each frame: (|p2-p6| + |p3-p5|) / (2 |p1-p4|)."""
    def one(eye):
        p = points[:, eye]
        vertical = (np.linalg.norm(p[:, 1] - p[:, 5], axis=1)
                    + np.linalg.norm(p[:, 2] - p[:, 4], axis=1))
        return vertical / (2 * np.linalg.norm(p[:, 0] - p[:, 3], axis=1))
    return (one(RIGHT_EYE) + one(LEFT_EYE)) / 2


def similarity(source, target):
    """Rotation (radians) and scale of the least-squares similarity taking source onto
    target (Umeyama 1991), both (n, 2)."""
    a = source - source.mean(0)
    b = target - target.mean(0)
    # The 2-D case in closed form: the rotation that best aligns a onto b.
    dot = np.sum(a * b)
    cross = np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    angle = np.arctan2(cross, dot)
    scale = np.hypot(dot, cross) / np.sum(a * a)
    return angle, scale


def head_pose(points):
    """Per frame: rotation (deg), scale, centroid x and y (px) of the stable points
    against the first frame with a face; NaN where no face was found."""
    valid = ~np.isnan(points[:, 0, 0])
    if not valid.any():
        raise SystemExit("no face found in any frame")
    reference = points[np.argmax(valid)][STABLE]
    pose = np.full((len(points), 4), np.nan)
    for i in np.flatnonzero(valid):
        stable = points[i][STABLE]
        angle, scale = similarity(reference, stable)
        pose[i] = (np.degrees(angle), scale, *stable.mean(0))
    return pose


def fill(series):
    """NaNs replaced by linear interpolation between their neighbours."""
    series = np.array(series, dtype=float)
    bad = np.isnan(series)
    if bad.any() and (~bad).any():
        series[bad] = np.interp(np.flatnonzero(bad), np.flatnonzero(~bad), series[~bad])
    return series


def smooth(series, sigma):
    """A Gaussian of `sigma` frames over the series, edges mirrored."""
    if sigma <= 0:
        return series
    radius = int(np.ceil(3 * sigma))
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.pad(series, radius, mode="reflect") if len(series) > radius else series
    out = np.convolve(padded, kernel, mode="same")
    return out[radius:-radius] if len(series) > radius else out


def rolling_median(series, radius):
    """The median of each frame's window of +-radius frames (clipped at the ends)."""
    n = len(series)
    return np.array([np.median(series[max(0, i - radius):i + radius + 1]) for i in range(n)])


def blinks(ear, fps):
    """The blinks of an EAR series, (first frame, frames, lowest EAR) each; the eye
    closures too long to be blinks (over LONG_CLOSURE_MS), the same way; the median EAR.

    The open-eye EAR each frame is compared with is the median over +-1 s around it: a
    blink is a sharp dip, and a slow lowering of the eyes (the real talker reads, looking
    down for seconds) moves that local median with it instead of counting as a blink."""
    ear = fill(ear)
    local = rolling_median(ear, int(round(fps)))
    close, reopen = CLOSE * local, REOPEN * local
    found, long_, i, n = [], [], 0, len(ear)
    while i < n:
        if ear[i] < close[i]:
            first = i
            while first > 0 and ear[first - 1] < reopen[first - 1]:
                first -= 1
            last = i
            while last + 1 < n and ear[last + 1] < reopen[last + 1]:
                last += 1
            event = (first, last - first + 1, float(ear[first:last + 1].min()))
            (long_ if event[1] / fps * 1000 > LONG_CLOSURE_MS else found).append(event)
            i = last + 1
        else:
            i += 1
    return found, long_, float(np.median(ear))


def runs(mask):
    """(value, first, end) of each run of equal values of a boolean series."""
    out, i, n = [], 0, len(mask)
    while i < n:
        j = i
        while j < n and mask[j] == mask[i]:
            j += 1
        out.append((bool(mask[i]), i, j))
        i = j
    return out


def speaking_frames(points, fps, activity):
    """Per frame, whether the talker speaks: by the lips' activity (see the docstring), or
    all frames one way."""
    n = len(points)
    if activity != "auto":
        return np.full(n, activity == "speaking")
    size = np.array([iod(p) for p in points])
    opening = fill(np.linalg.norm(points[:, 62] - points[:, 66], axis=1) / size)
    r = int(round(fps * ACTIVE_WINDOW_S / 2))
    spread = np.array([opening[max(0, i - r):i + r + 1].std() for i in range(n)])
    mask = spread > ACTIVE_SD
    short = ACTIVE_MERGE_S * fps
    for value in (False, True):
        for v, a, b in runs(mask):
            if v == value and b - a < short and a > 0 and b < n:
                mask[a:b] = not value
    return mask


def pose_class(mask, angle, cx, cy, speed, size, fps):
    """Pose SDs and RMS speed over the frames of `mask` (speed[i] is frame i to i+1)."""
    frames_ = int(mask.sum())
    if frames_ < 2:
        return None
    moving = speed[mask[1:] & mask[:-1]]
    return {
        "frames": frames_,
        "seconds": frames_ / fps,
        "rotation_sd_deg": float(np.std(angle[mask])),
        "translation_sd_iod": float(np.hypot(np.std(cx[mask]), np.std(cy[mask])) / size),
        "rms_velocity_iod_s": float(np.sqrt(np.mean(moving ** 2)) / size) if len(moving)
        else None,
    }


def summary(values):
    """Mean, median, P99.9 and max of the finite values."""
    values = values[np.isfinite(values)]
    if not len(values):
        return {"mean": None, "median": None, "p999": None, "max": None}
    return {"mean": float(values.mean()), "median": float(np.median(values)),
            "p999": float(np.percentile(values, 99.9)), "max": float(values.max())}


def measure(points, fps, smooth_ms, activity="auto"):
    """The report's numbers (without the per-frame series) and the series."""
    frames_ = len(points)
    ear = eye_aspect_ratio(points)
    pose = head_pose(points)
    size = np.nanmedian([iod(p) for p in points if not np.isnan(p[0, 0])])
    angle, scale, cx, cy = (fill(pose[:, k]) for k in range(4))
    sigma = smooth_ms / 1000 * fps
    sa, sx, sy = smooth(angle, sigma), smooth(cx, sigma), smooth(cy, sigma)
    angular = np.abs(np.diff(sa)) * fps
    translational = np.hypot(np.diff(sx), np.diff(sy)) * fps
    # Jumps: raw frame-to-frame changes, per second so that 24 and 25 fps compare.
    raw_angular = np.abs(np.diff(pose[:, 0])) * fps
    raw_translational = np.hypot(np.diff(pose[:, 2]), np.diff(pose[:, 3])) * fps / size
    speaking = speaking_frames(points, fps, activity)
    classes = {name: pose_class(mask, angle, cx, cy, translational, size, fps)
               for name, mask in (("speaking", speaking), ("idle", ~speaking))}
    found, long_, open_ear = blinks(ear, fps)
    minutes = frames_ / fps / 60
    durations = [n / fps * 1000 for _, n, _ in found]
    report = {
        "fps": fps,
        "frames": frames_,
        "seconds": frames_ / fps,
        "frames_without_face": int(np.isnan(points[:, 0, 0]).sum()),
        "iod_px": float(size),
        "blinks": {
            "rule": f"EAR under {CLOSE} x the median EAR of the 2 s around starts a blink, "
                    f"over {REOPEN} x it ends it; its duration is the run under the second; "
                    f"runs over {LONG_CLOSURE_MS:.0f} ms are closures, not blinks",
            "median_ear": open_ear,
            "count": len(found),
            "per_minute": len(found) / minutes if minutes else None,
            "duration_ms": durations,
            "duration_ms_median": float(np.median(durations)) if durations else None,
            "duration_in_range_share": (float(np.mean([BLINK_MS[0] <= d <= BLINK_MS[1]
                                                       for d in durations]))
                                        if durations else None),
            "events": [{"first_frame": f, "frames": n, "min_ear": m} for f, n, m in found],
            "long_closures": [{"first_frame": f, "frames": n, "min_ear": m}
                              for f, n, m in long_],
        },
        "head": {
            "smooth_ms": smooth_ms,
            "angular_deg_s": float(angular.mean()) if len(angular) else None,
            "translational_px_s": float(translational.mean()) if len(translational) else None,
            "translational_iod_s": (float(translational.mean() / size)
                                    if len(translational) else None),
            "rotation_deg_sd": float(np.std(angle)),
            "translation_px_sd": float(np.hypot(np.std(cx), np.std(cy))),
            "scale_sd": float(np.std(scale)),
            "activity": activity,
            **classes,
        },
        "jumps": {
            "angular_deg_s": summary(raw_angular),
            "translational_iod_s": summary(raw_translational),
        },
    }
    series = {"ear": ear, "rotation_deg": pose[:, 0], "scale": pose[:, 1],
              "x_px": pose[:, 2], "y_px": pose[:, 3]}
    return report, series, (raw_angular, raw_translational)


def check(report, raw, reference):
    """Failures against the ranges of issue 12, the reference's speeds and jumps."""
    failures = []
    b = report["blinks"]
    low, high = BLINKS_PER_MINUTE
    rate = b["per_minute"] or 0.0
    if not low <= rate <= high:
        failures.append(f"blink rate {rate:.1f}/min is outside {low:.0f}-{high:.0f}/min")
    low, high = BLINK_MS
    median = b["duration_ms_median"]
    if median is not None and not low <= median <= high:
        failures.append(f"the blinks' median duration {median:.0f} ms is outside "
                        f"{low:.0f}-{high:.0f} ms")
    share = b["duration_in_range_share"]
    if share is not None and share < IN_RANGE_SHARE:
        outside = [d for d in b["duration_ms"] if not low <= d <= high]
        failures.append(f"{share:.0%} of the blinks last {low:.0f}-{high:.0f} ms (at least "
                        f"{IN_RANGE_SHARE:.0%} must); outside: "
                        + ", ".join(f"{d:.0f}" for d in outside[:10]))
    low, high = SPEED_RATIO
    for key, unit in (("angular_deg_s", "deg/s"), ("translational_iod_s", "IOD/s")):
        ours, theirs = report["head"][key], reference["head"][key]
        ratio = ours / theirs if theirs else float("inf")
        report["head"][key + "_ratio"] = ratio
        if not low <= ratio <= high:
            failures.append(f"head {key.split('_')[0]} speed {ours:.4f} {unit} is {ratio:.2f}x "
                            f"the reference's {theirs:.4f} (allowed {low}-{high}x)")
    low, high = POSE_RATIO
    for name in ("speaking", "idle"):
        ours, theirs = report["head"].get(name), reference["head"].get(name)
        if not ours or not theirs or min(ours["seconds"], theirs["seconds"]) < CLASS_MIN_S:
            continue
        for key in ("translation_sd_iod", "rotation_sd_deg", "rms_velocity_iod_s"):
            if not ours.get(key) or not theirs.get(key):
                continue
            ratio = ours[key] / theirs[key]
            ours[key + "_ratio"] = ratio
            if not low <= ratio <= high:
                failures.append(f"head {name} {key} {ours[key]:.3f} is {ratio:.2f}x the "
                                f"reference's {theirs[key]:.3f} (allowed {low}-{high}x)")
    for (key, unit), values in zip((("angular_deg_s", "deg/s"),
                                    ("translational_iod_s", "IOD/s")), raw):
        limit = JUMP_MARGIN * reference["jumps"][key]["max"]
        beyond = int(np.sum(values > limit))
        report["jumps"][key]["beyond_reference"] = beyond
        report["jumps"][key]["beyond_reference_p999"] = int(
            np.sum(values > reference["jumps"][key]["p999"]))
        if beyond:
            failures.append(f"{beyond} frames jump by more than {JUMP_MARGIN}x the reference's "
                            f"largest {key.split('_')[0]} change ({limit:.3f} {unit})")
    return failures


def readable(report):
    """A few lines for people."""
    b, h, j = report["blinks"], report["head"], report["jumps"]
    durations = b["duration_ms"]
    lines = [
        f"{report['video']}: {report['frames']} frames at {report['fps']:g} fps "
        f"({report['seconds']:.1f} s), {report['frames_without_face']} without a face, "
        f"IOD {report['iod_px']:.1f} px",
        f"blinks: {b['count']} ({(b['per_minute'] or 0):.1f}/min), median EAR "
        f"{b['median_ear']:.3f}, {len(b['long_closures'])} closures over 1 s"
        + (f", durations median {b['duration_ms_median']:.0f} ms "
           f"(min {min(durations):.0f}, max {max(durations):.0f}, "
           f"{b['duration_in_range_share']:.0%} in {BLINK_MS[0]:.0f}-{BLINK_MS[1]:.0f})"
           if durations else ""),
        f"head (smoothed {h['smooth_ms']:g} ms): rotation {h['angular_deg_s']:.3f} deg/s, "
        f"translation {h['translational_px_s']:.3f} px/s = {h['translational_iod_s']:.4f} "
        f"IOD/s; sd {h['rotation_deg_sd']:.3f} deg, {h['translation_px_sd']:.2f} px",
        *(f"head {name} ({c['seconds']:.0f} s): sd {c['translation_sd_iod']:.3f} IOD, "
          f"{c['rotation_sd_deg']:.2f} deg; RMS speed {c['rms_velocity_iod_s']:.3f} IOD/s"
          for name in ("speaking", "idle") if (c := h.get(name)) and c["rms_velocity_iod_s"]),
        f"largest raw frame-to-frame change: {j['angular_deg_s']['max']:.2f} deg/s, "
        f"{j['translational_iod_s']['max']:.3f} IOD/s (P99.9 "
        f"{j['angular_deg_s']['p999']:.2f}, {j['translational_iod_s']['p999']:.3f})",
    ]
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("video", type=Path)
    parser.add_argument("--reference", type=Path,
                        help="this script's JSON of the real talker: check against it")
    parser.add_argument("--landmarks", type=Path, metavar="CACHE.npz",
                        help="keep the landmarks here, reused while video and options match")
    parser.add_argument("--frames", type=parse_range, default=(0, None),
                        help="only frames START:END (0-based, END excluded)")
    parser.add_argument("--detect-every", type=int, default=25, metavar="N",
                        help="check the tracked face box with the detector every N frames")
    parser.add_argument("--upscale", type=int, default=None, metavar="K",
                        help="enlarge frames K times first (default 2 under 400 px tall)")
    parser.add_argument("--smooth-ms", type=float, default=120.0, metavar="MS",
                        help="Gaussian sigma for the head-motion series (default 120 ms)")
    parser.add_argument("--activity", choices=("auto", "speaking", "idle"), default="auto",
                        help="speaking frames by the lips' activity (auto), or all one class")
    parser.add_argument("-o", "--output", type=Path, help="write the JSON here, not stdout")
    parser.add_argument("--series", action="store_true",
                        help="include the per-frame series in the JSON")
    args = parser.parse_args()
    if not args.video.is_file():
        raise SystemExit(f"{args.video}: no such video file")
    if args.detect_every < 1:
        raise SystemExit("--detect-every must be at least 1")
    reference = None
    if args.reference:
        try:
            reference = json.loads(args.reference.read_text())
        except (OSError, ValueError) as e:
            raise SystemExit(f"{args.reference}: not a readable reference JSON ({e})")
        if not isinstance(reference, dict) or not all(
                isinstance(reference.get(k), dict) for k in ("head", "jumps")):
            raise SystemExit(f"{args.reference}: not this script's JSON of a video "
                             "(no head and jumps measures)")

    points, fps, upscale = cached_landmarks(args.video, args)
    if not len(points):
        raise SystemExit(f"{args.video}: no frames in the range asked for")
    report, series, raw = measure(points, fps, args.smooth_ms, args.activity)
    report = {"video": str(args.video), "upscale": upscale, "first_frame": args.frames[0],
              **report}
    failures = check(report, raw, reference) if reference else []
    if reference:
        report["reference"] = str(args.reference)
        report["failures"] = failures
    if args.series:
        report["series"] = {k: [nan_none(v) for v in s] for k, s in series.items()}
    text = json.dumps(report, indent=1)
    if args.output:
        args.output.write_text(text + "\n")
    else:
        sys.stdout.write(text + "\n")
    print(readable(report), file=sys.stderr)
    for failure in failures:
        print(f"FAIL: {failure}", file=sys.stderr)
    if reference:
        print("PASS" if not failures else f"{len(failures)} failures", file=sys.stderr)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
