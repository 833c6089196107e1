#!/usr/bin/env python3
"""OpenVINO A/B: several (model, CPU option) set-ups compiled in one process,
run alternately on one real KITTI frame padded as the server pads, median
seconds per run; each set-up's depth compared with the first one's.

  python model/bench_ov.py --rounds 4 \\
      2d=models/psmnet_kitti2015.onnx 3d=models/psmnet_kitti2015_conv3d.onnx \\
      3d-pinned=models/psmnet_kitti2015_conv3d.onnx,ENABLE_CPU_PINNING=YES
  python model/bench_ov.py --profile 3d=models/psmnet_kitti2015_conv3d.onnx   # time by layer type

A set-up is LABEL=MODEL[,KEY=VALUE...]: OpenVINO CPU properties added to
the defaults the server uses (bf16, 2 threads, 1 stream).
"""
from __future__ import annotations

import argparse
import collections
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plpp_models.parity import kitti_sample  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("setups", nargs="+", metavar="LABEL=MODEL[,KEY=VALUE...]")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--kitti", default=str(SHARED / "kitti" / "odometry"))
    ap.add_argument("--frame", default="000000")
    ap.add_argument("--size", default="384x1248")
    ap.add_argument("--precision", default="bf16")
    ap.add_argument("--threads", default="2")
    ap.add_argument("--profile", action="store_true", help="print each set-up's time by layer type")
    args = ap.parse_args()
    import openvino as ov

    h, w = (int(x) for x in args.size.split("x"))
    left, right, fb = kitti_sample(Path(args.kitti), args.frame, h, w)
    feed = {"left": left, "right": right, "fb": fb}
    core = ov.Core()
    runs = []
    for spec in args.setups:
        label, _, rest = spec.partition("=")
        model_path, *opts = rest.split(",")
        cfg = {"INFERENCE_PRECISION_HINT": args.precision, "INFERENCE_NUM_THREADS": args.threads,
               "NUM_STREAMS": "1"}
        cfg.update(o.split("=", 1) for o in opts)
        if args.profile:
            cfg["PERF_COUNT"] = "YES"
        model = core.read_model(model_path)
        model.reshape({"left": list(left.shape), "right": list(right.shape), "fb": list(fb.shape)})
        t0 = time.perf_counter()
        compiled = core.compile_model(model, "CPU", cfg)
        compile_s = time.perf_counter() - t0
        req = compiled.create_infer_request()
        req.infer(feed)  # warm-up
        runs.append({"label": label, "req": req, "times": [], "compile": compile_s})
    for _ in range(args.rounds):
        for r in runs:
            t0 = time.perf_counter()
            r["req"].infer(feed)
            r["times"].append(time.perf_counter() - t0)
            r["depth"] = np.array(r["req"].get_tensor("depth").data, copy=True)
    base = runs[0]["depth"]
    valid = base > 0
    print(f"frame {args.frame} {h}x{w}, {args.precision}, {args.threads} threads, {args.rounds} rounds after a warm-up")
    for r in runs:
        rel = np.abs(r["depth"] - base)[valid] / base[valid]
        t = r["times"]
        print(f"{r['label']:24s} median {statistics.median(t):.3f} s (min {min(t):.3f}, max {max(t):.3f}), "
              f"compile {r['compile']:.2f} s, depth vs {runs[0]['label']}: median rel {np.median(rel):.2e}")
    if args.profile:
        for r in runs:
            by = collections.Counter()
            for p in r["req"].get_profiling_info():
                by[f"{p.node_type} ({p.exec_type})"] += p.real_time.total_seconds()
            total = sum(by.values())
            print(f"\n{r['label']}: last run by layer type, {total:.3f} s")
            for k, v in by.most_common(12):
                print(f"  {v:7.3f} s {100 * v / total:5.1f}%  {k}")


if __name__ == "__main__":
    main()
