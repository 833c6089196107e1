#!/usr/bin/env python3
"""ONNX Runtime latency of a plpp stereo model on CPU.

One warm-up run, then --runs timed runs of one real KITTI pair padded to
--height x --width (as the Rust server pads it); prints median / min latency,
the median process CPU time of a run, the 1-minute load average before and after
(other work on the machine inflates latency) and the process's peak RSS. Run one model per process (RSS is per process).

  python model/bench.py --model models/psmnet_kitti2015.onnx --threads 2 --runs 3
"""
from __future__ import annotations

import argparse
import json
import os
import resource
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
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--height", type=int, default=384)
    ap.add_argument("--width", type=int, default=1248)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--kitti", default=str(SHARED / "kitti" / "odometry"))
    ap.add_argument("--frame", default="000000")
    args = ap.parse_args()
    import onnxruntime as ort
    so = ort.SessionOptions()
    so.intra_op_num_threads = args.threads
    so.inter_op_num_threads = 1
    t0 = time.time()
    sess = ort.InferenceSession(args.model, so, providers=["CPUExecutionProvider"])
    t_load = time.time() - t0
    root = Path(args.kitti)
    if (root / "image_2" / f"{args.frame}.png").exists():
        L = kitti.read_rgb(root / "image_2" / f"{args.frame}.png")
        R = kitti.read_rgb(root / "image_3" / f"{args.frame}.png")
        fu, b = kitti.focal_baseline(kitti.read_calib(root / "calib" / f"{args.frame}.txt"))
        L = kitti.pad_top_right(L[:, -args.height:, :args.width], args.height, args.width)
        R = kitti.pad_top_right(R[:, -args.height:, :args.width], args.height, args.width)
        fb = fu * b
    else:
        rng = np.random.default_rng(0)
        L = rng.integers(0, 256, (3, args.height, args.width), dtype=np.uint8)
        R = np.roll(L, -8, axis=2)
        fb = 380.0
    feeds = {"left": np.repeat(L[None], args.batch, 0), "right": np.repeat(R[None], args.batch, 0),
             "fb": np.full(args.batch, fb, np.float32)}
    sess.run(None, feeds)
    ts, cpus = [], []
    load_before = os.getloadavg()[0]
    for _ in range(args.runs):
        t0, c0 = time.time(), time.process_time()
        sess.run(None, feeds)
        ts.append(time.time() - t0)
        cpus.append(time.process_time() - c0)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    res = dict(model=Path(args.model).name, size=f"{args.height}x{args.width}", batch=args.batch,
               threads=args.threads, ort=ort.__version__, load_s=round(t_load, 2),
               median_s=round(float(np.median(ts)), 3), min_s=round(min(ts), 3),
               runs=[round(t, 3) for t in ts], cpu_s_median=round(float(np.median(cpus)), 2),
               loadavg1_before=round(load_before, 2), loadavg1_after=round(os.getloadavg()[0], 2),
               peak_rss_mib=round(rss))
    print(json.dumps(res))


if __name__ == "__main__":
    main()
