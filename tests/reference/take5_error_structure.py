#!/usr/bin/env python3
"""What limits the trackers on take 5 (docs/accuracy.md, issue 6): two analyses of the data alone.

1. Stream freshness: for every valid measurement in the truth window, which of the four angle
   streams (azA, elA, azB, elB) have a measurement at most 100 ms / 300 ms old. With fewer than
   three fresh streams the position is not observable from fresh angles (one lighthouse's two
   angles give a ray; two single angles of different lighthouses give a line).
2. Are the angle errors a fixed function of the angles (the shape of a base station's factory
   calibration: offset, gain, tilt x other-axis, curve x other-axis^2, gibbous sin/cos)? Each
   model is fitted by least squares on one part of the take and scored (RMS, deg) on the other.

Usage (from the project root; needs numpy; CI does not run it):
  python3 tests/reference/take5_error_structure.py [--data ../shared/data/take5]
Output: tests/reference/take5_error_structure.txt (committed).

Conventions as in shared/data/README.md: time_s = mote_ticks / 10.82e6 - 32.0492, truth valid in
[0, 123] s, angles in degrees with 90 = boresight.
"""
import argparse
import csv
from collections import Counter, defaultdict

import numpy as np

STREAMS = ["azA", "elA", "azB", "elB"]
OTHER = {"azA": "elA", "elA": "azA", "azB": "elB", "elB": "azB"}


def load(path):
    by_stream = defaultdict(list)
    events = []
    with open(path) as f:
        for r in csv.DictReader(f):
            t = float(r["time_s"])
            m, tr = float(r["measured_deg"]), float(r["truth_deg"])
            by_stream[r["angle"]].append((t, m, tr))
            events.append((t, r["angle"]))
    return {k: np.array(sorted(v)) for k, v in by_stream.items()}, sorted(events)


def freshness(events, max_age):
    last, classes = {}, Counter()
    for t, stream in events:
        last[stream] = t
        if 0.0 <= t <= 123.0:
            fresh = tuple(s for s in STREAMS if s in last and t - last[s] <= max_age)
            classes[fresh] += 1
    return classes


def features(own_deg, other_deg, model):
    x = np.radians(own_deg - 90.0)
    y = np.tan(np.radians(other_deg - 90.0))
    cols = [np.ones_like(x)]
    if "gain" in model:
        cols.append(x)
    if "tilt" in model:
        cols.append(y)
    if "curve" in model:
        cols.append(y * y)
    if "gib" in model:
        cols += [np.sin(x), np.cos(x)]
    return np.stack(cols, 1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="../shared/data/take5")
    ap.add_argument("--out", default="tests/reference/take5_error_structure.txt")
    args = ap.parse_args()
    streams, events = load(f"{args.data}/truth_angles.csv")
    lines = []
    total = sum(1 for t, _ in events if 0.0 <= t <= 123.0)
    for max_age in (0.1, 0.3):
        classes = freshness(events, max_age)
        by_count = Counter()
        for fresh, n in classes.items():
            lighthouses = {s[-1] for s in fresh}
            kind = f"{len(fresh)} streams" + (
                " (one lighthouse)" if len(fresh) == 2 and len(lighthouses) == 1 else ""
            )
            by_count[kind] += n
        lines.append(f"fresh streams within {max_age * 1000:.0f} ms, {total} measurements:")
        for kind in sorted(by_count, reverse=True):
            lines.append(f"  {kind:28s} {by_count[kind]:5d}  {100 * by_count[kind] / total:5.1f}%")
    models = ["offset", "offset+gain", "offset+tilt", "offset+tilt+curve", "offset+tilt+curve+gib"]
    for fit_window in ((0.0, 40.0), (40.0, 123.0)):
        lines.append(
            f"angle error RMS (deg) on the rest of [0, 123] s, models fitted on {fit_window} s "
            "(errors over 3 deg left out):"
        )
        for model in models:
            cells = []
            for s in STREAMS:
                a = streams[s]
                t, m, tr = a[:, 0], a[:, 1], a[:, 2]
                b = streams[OTHER[s]]
                other = np.interp(t, b[:, 0], b[:, 2])
                e = m - tr
                ok = (t >= 0) & (t <= 123) & (np.abs(e) < 3)
                inside = (t >= fit_window[0]) & (t < fit_window[1])
                fit, test = ok & inside, ok & ~inside
                f = features(tr, other, model)
                c, *_ = np.linalg.lstsq(f[fit], e[fit], rcond=None)
                before = np.sqrt(np.mean(e[test] ** 2))
                after = np.sqrt(np.mean((e - f @ c)[test] ** 2))
                cells.append(f"{s} {before:.3f} -> {after:.3f}")
            lines.append(f"  {model:24s} " + "  ".join(cells))
    text = "\n".join(lines) + "\n"
    print(text, end="")
    with open(args.out, "w") as f:
        f.write(text)


if __name__ == "__main__":
    main()
