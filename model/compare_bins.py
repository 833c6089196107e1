#!/usr/bin/env python3
"""Per-bin change of the median absolute depth error between two sets of saved
depth maps (model/eval.py --save-dir), on the same LiDAR pixels.

For every frame of --kitti: LiDAR projected as in model/eval.py; pixels with
LiDAR depth and both predictions > 0. Per 10 m LiDAR bin (0-80 m): median
|pred - LiDAR| of A and of B and the relative change B vs A. With --maxdisp it
also counts the LiDAR pixels nearer than fb/maxdisp and fb/(maxdisp-1) (the
nearest depth a PSMNet with that disparity range can output).

  python model/compare_bins.py /tmp/pred_fp32 /tmp/pred_md144 --maxdisp 144
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plpp_models import kitti  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--kitti", default=str(SHARED / "kitti" / "odometry"))
    ap.add_argument("--maxdisp", type=int, default=0)
    ap.add_argument("--out")
    args = ap.parse_args()
    root = Path(args.kitti)
    A, B = Path(args.a), Path(args.b)
    ea, eb, rr = [], [], []
    near = np.zeros(2, np.int64)
    fbs = []
    ids = kitti.frame_ids(root)
    for fid in ids:
        a = np.load(A / f"{fid}.npy")
        b = np.load(B / f"{fid}.npy")
        cal = kitti.read_calib(root / "calib" / f"{fid}.txt")
        fu, base = kitti.focal_baseline(cal)
        fbs.append(fu * base)
        lid = kitti.lidar_depth_map(kitti.read_velodyne(root / "velodyne" / f"{fid}.bin"), cal, *a.shape)
        m = (lid > 0) & (a > 0) & (b > 0)
        ea.append(np.abs(a[m] - lid[m]))
        eb.append(np.abs(b[m] - lid[m]))
        rr.append(lid[m])
        if args.maxdisp:
            near += [(lid[m] < fu * base / args.maxdisp).sum(), (lid[m] < fu * base / (args.maxdisp - 1)).sum()]
    ea, eb, rr = (np.concatenate(x).astype(np.float64) for x in (ea, eb, rr))
    lines = [f"# command: python {' '.join(sys.argv)}",
             f"{len(ids)} frames of {root}; median |pred - LiDAR| per LiDAR bin, A = {A}, B = {B}",
             f"{'bin_m':>6} {'pixels':>8} {'A':>10} {'B':>10} {'change':>9}"]
    worst = 0.0
    for lo in range(0, 80, 10):
        m = (rr >= lo) & (rr < lo + 10)
        x, y = np.median(ea[m]), np.median(eb[m])
        worst = max(worst, abs(y - x) / x)
        lines.append(f"{lo:>2}-{lo + 10:<3} {m.sum():>8d} {x:>10.6f} {y:>10.6f} {100 * (y - x) / x:>+8.3f}%")
    m = rr < 80
    x, y = np.median(ea[m]), np.median(eb[m])
    lines.append(f"{'all':>6} {m.sum():>8d} {x:>10.6f} {y:>10.6f} {100 * (y - x) / x:>+8.3f}%")
    lines.append(f"largest |change| of a bin median: {100 * worst:.3f}%")
    if args.maxdisp:
        lines.append(f"fb over the frames {min(fbs):.1f}..{max(fbs):.1f} px m; LiDAR pixels nearer than fb/{args.maxdisp}: "
                     f"{near[0]}, nearer than fb/{args.maxdisp - 1}: {near[1]} (of {len(rr)})")
    print("\n".join(lines))
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
