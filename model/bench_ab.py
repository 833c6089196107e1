#!/usr/bin/env python3
"""Interleaved A/B latency of several plpp ONNX models in ONE process (CPU).

All models run the same real KITTI pair (padded to --height x --width as the
server pads it); after one warm-up run each, --rounds rounds run every model
once in turn, so load from other work on the machine hits all of them alike.
Prints, per model, the median / min wall time and median process CPU time of a
run, the 1-minute load average after each round, and the depth difference of
each model to the first one. Peak RSS is per process: use model/bench.py for it.

  python model/bench_ab.py --rounds 3 models/psmnet_kitti2015.onnx /tmp/psmnet_conv2d.onnx
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plpp_models import kitti  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="+")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--height", type=int, default=384)
    ap.add_argument("--width", type=int, default=1248)
    ap.add_argument("--kitti", default=str(SHARED / "kitti" / "odometry"))
    ap.add_argument("--frame", default="000000")
    ap.add_argument("--all-outputs", action="store_true",
                    help="fetch every output (as the server does for a contract-2 model), not depth alone")
    args = ap.parse_args()
    import onnxruntime as ort
    root = Path(args.kitti)
    L = kitti.read_rgb(root / "image_2" / f"{args.frame}.png")
    R = kitti.read_rgb(root / "image_3" / f"{args.frame}.png")
    fu, b = kitti.focal_baseline(kitti.read_calib(root / "calib" / f"{args.frame}.txt"))
    H, W = args.height, args.width
    feeds = {"left": kitti.pad_top_right(L[:, -H:, :W], H, W)[None],
             "right": kitti.pad_top_right(R[:, -H:, :W], H, W)[None], "fb": np.array([fu * b], np.float32)}
    so = ort.SessionOptions()
    so.intra_op_num_threads = args.threads
    so.inter_op_num_threads = 1
    sessions = [ort.InferenceSession(m, so, providers=["CPUExecutionProvider"]) for m in args.models]
    outs = [s.run(["depth"], feeds)[0] for s in sessions]
    for m, o in zip(args.models[1:], outs[1:]):
        e = np.abs(o.astype(np.float64) - outs[0]) / outs[0]
        print(f"{Path(m).name} vs {Path(args.models[0]).name}: depth rel diff median {np.median(e):.3g} "
              f"p99 {np.quantile(e, 0.99):.3g} max {e.max():.3g}")
    T = [[] for _ in sessions]
    C = [[] for _ in sessions]
    loads = [os.getloadavg()[0]]
    fetch = None if args.all_outputs else ["depth"]
    for r in range(args.rounds):
        for i, s in enumerate(sessions):
            t0, c0 = time.time(), time.process_time()
            s.run(fetch, feeds)
            T[i].append(time.time() - t0)
            C[i].append(time.process_time() - c0)
        loads.append(os.getloadavg()[0])
        print(f"round {r}: {[round(t[-1], 2) for t in T]} load1 {loads[-1]:.2f}", flush=True)
    print(f"ORT {ort.__version__}, {'every output' if args.all_outputs else 'depth only'}, {args.threads} threads, {H}x{W}, frame {args.frame}, load1 {min(loads):.2f}-{max(loads):.2f}")
    for m, t, c in zip(args.models, T, C):
        print(f"{Path(m).name:36s} median {np.median(t):6.2f} s  min {min(t):6.2f} s  cpu median {np.median(c):6.2f} s  "
              f"runs {[round(x, 2) for x in t]}  x{np.median(T[0]) / np.median(t):.2f} vs first")


if __name__ == "__main__":
    main()
