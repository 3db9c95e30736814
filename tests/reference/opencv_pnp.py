#!/usr/bin/env python3
"""OpenCV reference for `lighthouse calibrate` on take 3 (issue 3).

Builds (az, el) correspondences of each lighthouse from shared/data/take3 (angles paired with the
OptiTrack position interpolated at their time), runs cv2.solvePnPRansac + cv2.solvePnP
(SOLVEPNP_ITERATIVE, i.e. Levenberg-Marquardt) with K = I on them, and writes
  tests/reference/take3_correspondences.csv  (the correspondences, so Rust tests need no shared/)
  tests/reference/take3_opencv_pnp.json      (R, C, inliers, reprojection RMS per lighthouse).

Usage (from the project root; needs numpy and opencv-python-headless; CI does not run it):
  python3 tests/reference/opencv_pnp.py [--data ../shared/data/take3] [--window 0 25]

Conventions as in shared/data/README.md: angle columns azA, elA, azB, elB in degrees, -1000 = no
value, 90 = boresight, image point (tan(az - pi/2), tan(el - pi/2)); OptiTrack time =
mote_ticks / 10.82e6 - 52.409; P = R [I | -C].
"""
import argparse
import json
import math
import os
import sys

import cv2
import numpy as np

TICK_HZ = 10.82e6
OFFSET_S = 52.409
MAX_GAP_S = 0.05  # longest OptiTrack gap interpolated across (same as the Rust CLI default)
PAIR_S = 0.020  # an azimuth and an elevation of one lighthouse closer than this form a pair
RANSAC_THRESHOLD_DEG = 2.0
HERE = os.path.dirname(os.path.abspath(__file__))


def read_angles(path):
    """Valid rows as (time_s, lighthouse, axis, angle_rad); invalid rows skipped (as the Rust reader)."""
    out = []
    with open(path) as f:
        next(f)
        for line in f:
            cols = [float(x) for x in line.strip().split(",")]
            vals = [(k, v) for k, v in enumerate(cols[:4]) if v != -1000]
            ticks = cols[4]
            if len(vals) != 1 or not (0 < vals[0][1] < 180):
                continue
            if not (ticks == math.floor(ticks) and 0 <= ticks < 2**32):
                continue
            k, deg = vals[0]
            out.append((ticks / TICK_HZ - OFFSET_S, k // 2, k % 2, math.radians(deg)))
    return out


def read_motive(path):
    """(time_s, x, y, z) of the first rigid body's position, frames without a position skipped."""
    with open(path) as f:
        lines = f.read().splitlines()
    types = lines[2].split(",")
    kinds = lines[5].split(",")
    axes = lines[6].split(",")
    col = next(
        i for i in range(len(types)) if types[i] == "Rigid Body" and kinds[i] == "Position" and axes[i] == "X"
    )
    rows = []
    for line in lines[7:]:
        p = line.split(",")
        if len(p) <= col + 2 or "" in p[col : col + 3]:
            continue
        rows.append((float(p[1]), float(p[col]), float(p[col + 1]), float(p[col + 2])))
    return np.array(rows)


def position_at(track, t):
    i = int(np.searchsorted(track[:, 0], t, side="right"))
    if i == 0:
        return None
    a = track[i - 1]
    if a[0] == t:
        return a[1:]
    if i >= len(track):
        return None
    b = track[i]
    dt = b[0] - a[0]
    if dt <= 0 or dt > MAX_GAP_S:
        return None
    w = (t - a[0]) / dt
    return a[1:] + w * (b[1:] - a[1:])


def build_pairs(angles, track, window):
    """Per lighthouse: list of (t_mid, X, az, el). Consecutive az/el of one lighthouse within
    PAIR_S, each angle used once; X is the position interpolated at the mean of the two times
    (the OpenCV PnP needs both coordinates of one point)."""
    pairs = {}
    for lh in sorted({a[1] for a in angles}):
        s = [a for a in angles if a[1] == lh]  # file order = time order
        out = []
        i = 0
        while i + 1 < len(s):
            a, b = s[i], s[i + 1]
            if a[2] != b[2] and b[0] - a[0] < PAIR_S and b[0] >= a[0]:
                t = 0.5 * (a[0] + b[0])
                az, el = (a[3], b[3]) if a[2] == 0 else (b[3], a[3])
                x = position_at(track, t)
                if window[0] <= t <= window[1] and x is not None:
                    out.append((t, x, az, el))
                i += 2
            else:
                i += 1
        pairs[lh] = out
    return pairs


def angle_residuals_deg(R, C, X, az, el):
    q = (R @ (X - C).T).T
    paz = np.arctan(q[:, 0] / q[:, 2]) + np.pi / 2
    pel = np.arctan(q[:, 1] / q[:, 2]) + np.pi / 2
    behind = q[:, 2] <= 0
    e = np.degrees(np.concatenate([paz - az, pel - el]))
    e[np.concatenate([behind, behind])] = 180.0
    return e


def rms(e):
    return float(np.sqrt(np.mean(np.square(e)))) if len(e) else 0.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=os.path.join(HERE, "..", "..", "..", "shared", "data", "take3"))
    ap.add_argument("--window", nargs=2, type=float, default=[0.0, 25.0])
    args = ap.parse_args()
    angles = read_angles(os.path.join(args.data, "angles.csv"))
    track = read_motive(os.path.join(args.data, "optitrack.csv"))
    pairs = build_pairs(angles, track, args.window)

    cv2.setRNGSeed(0)
    thr_img = math.tan(math.radians(RANSAC_THRESHOLD_DEG))
    csv_lines = ["lighthouse,t_s,x_m,y_m,z_m,az_rad,el_rad"]
    result = {
        "description": "OpenCV solvePnPRansac + solvePnP (SOLVEPNP_ITERATIVE, LM) with K = I on take 3 (az, el) pairs",
        "opencv_version": cv2.__version__,
        "numpy_version": np.__version__,
        "window_s": args.window,
        "offset_s": OFFSET_S,
        "tick_hz": TICK_HZ,
        "pair_max_dt_s": PAIR_S,
        "ransac_threshold_deg": RANSAC_THRESHOLD_DEG,
        "ransac_threshold_image": thr_img,
        "correspondences_file": "take3_correspondences.csv",
        "lighthouses": [],
    }
    for lh, pl in pairs.items():
        name = "AB"[lh] if lh < 2 else f"L{lh}"
        X = np.array([p[1] for p in pl], dtype=np.float64)
        az = np.array([p[2] for p in pl])
        el = np.array([p[3] for p in pl])
        for p in pl:
            csv_lines.append(
                f"{lh},{p[0]:.9f},{float(p[1][0])!r},{float(p[1][1])!r},{float(p[1][2])!r},{float(p[2])!r},{float(p[3])!r}"
            )
        img = np.stack([np.tan(az - np.pi / 2), np.tan(el - np.pi / 2)], axis=1)
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            X, img, np.eye(3), None,
            iterationsCount=10000, reprojectionError=thr_img, confidence=0.999,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )
        if not ok or inl is None:
            print(f"lighthouse {name}: solvePnPRansac failed", file=sys.stderr)
            continue
        inl = np.sort(inl.ravel())
        ok, rvec, tvec = cv2.solvePnP(
            X[inl], img[inl], np.eye(3), None, rvec=rvec, tvec=tvec,
            useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE,
        )
        R, _ = cv2.Rodrigues(rvec)
        t = tvec.ravel()
        C = -R.T @ t
        e_in = angle_residuals_deg(R, C, X[inl], az[inl], el[inl])
        e_all = angle_residuals_deg(R, C, X, az, el)
        proj, _ = cv2.projectPoints(X[inl], rvec, tvec, np.eye(3), None)
        rms_img = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img[inl]) ** 2, axis=1) / 2)))
        entry = {
            "name": name,
            "index": lh,
            "pairs": len(pl),
            "inliers": [int(i) for i in inl],
            "inlier_count": int(len(inl)),
            "rvec": rvec.ravel().tolist(),
            "tvec": t.tolist(),
            "rotation_world_to_lighthouse": R.tolist(),
            "center_world_m": C.tolist(),
            "reprojection_rms_deg_inliers": rms(e_in),
            "reprojection_rms_deg_all": rms(e_all),
            "reprojection_rms_image_inliers": rms_img,
        }
        result["lighthouses"].append(entry)
        print(
            f"lighthouse {name}: {len(pl)} pairs, {len(inl)} inliers, RMS {rms(e_in):.4f} deg (inliers) "
            f"{rms(e_all):.4f} deg (all), C = {np.round(C, 4).tolist()}"
        )
    with open(os.path.join(HERE, "take3_correspondences.csv"), "w") as f:
        f.write("\n".join(csv_lines) + "\n")
    with open(os.path.join(HERE, "take3_opencv_pnp.json"), "w") as f:
        json.dump(result, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
