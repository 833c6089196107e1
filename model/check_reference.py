#!/usr/bin/env python3
"""Compare an ONNX model's depth with the reference maps in shared/reference/psmnet_depth.

Each frame is padded exactly as the Rust server must do it (see model/README.md):
uint8 RGB, rows added at the top and columns on the right up to --height x --width,
pad colour --pad (default 124,116,104); the output is cropped back (top rows and
right columns removed). fb = fu * baseline from P2/P3.

  python model/check_reference.py --model models/psmnet_kitti2015.onnx --ids 000000 040004 090008
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plpp_models import kitti  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True)
    ap.add_argument("--kitti", default=str(SHARED / "kitti" / "odometry"))
    ap.add_argument("--ref", default=str(SHARED / "reference" / "psmnet_depth"))
    ap.add_argument("--ids", nargs="*", default=["000000", "040004", "090008"])
    ap.add_argument("--height", type=int, default=384)
    ap.add_argument("--width", type=int, default=1248)
    ap.add_argument("--pad", default="124,116,104")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    import onnxruntime as ort
    so = ort.SessionOptions()
    so.intra_op_num_threads = args.threads
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(args.model, so, providers=["CPUExecutionProvider"])
    pad = tuple(int(x) for x in args.pad.split(","))
    root = Path(args.kitti)
    allrel = []
    for fid in args.ids:
        L = kitti.read_rgb(root / "image_2" / f"{fid}.png")
        R = kitti.read_rgb(root / "image_3" / f"{fid}.png")
        fu, b = kitti.focal_baseline(kitti.read_calib(root / "calib" / f"{fid}.txt"))
        h, w = L.shape[1:]
        Lp = kitti.pad_top_right(L, args.height, args.width, pad)[None]
        Rp = kitti.pad_top_right(R, args.height, args.width, pad)[None]
        t0 = time.time()
        depth, = sess.run(["depth"], {"left": Lp, "right": Rp, "fb": np.array([fu * b], np.float32)})
        dt = time.time() - t0
        depth = kitti.crop_top_right(depth[0], h, w)
        ref = np.load(Path(args.ref) / f"{fid}.npy")
        m = ref > 0
        rel = np.abs(depth[m].astype(np.float64) - ref[m]) / ref[m]
        allrel.append(rel)
        print(f"{fid} {w}x{h}: rel diff median {np.median(rel):.3g} p99 {np.quantile(rel, 0.99):.3g} "
              f"max {rel.max():.3g} (>1%: {(rel > 0.01).mean() * 100:.3f}% of px) run {dt:.1f}s", flush=True)
    rel = np.concatenate(allrel)
    print(f"all: rel diff median {np.median(rel):.3g} p99 {np.quantile(rel, 0.99):.3g} max {rel.max():.3g} "
          f"(>1%: {(rel > 0.01).mean() * 100:.3f}% of px)")


if __name__ == "__main__":
    main()
