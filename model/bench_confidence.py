#!/usr/bin/env python3
"""What contract 2's outputs cost: the soft-argmin tail of a contract-2 model
(from the softmax's input to the outputs) cut out twice with onnx.utils,
once with contract 1's outputs (depth, disparity) and once with all five,
run alternately in one process on ONNX Runtime (fp32) and OpenVINO (bf16,
the server's settings), on logits of the model's input size. The tails are
small, so many rounds fit where whole-model runs are too noisy on a shared
machine; the difference of the medians is the outputs' cost, to set against
the whole model's time (model/bench_ab.py, model/bench_ov.py).

  python model/bench_confidence.py models/psmnet_kitti2015.onnx --rounds 30
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from confidence import NEW_OUTPUTS, find_tail  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", type=Path)
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    import onnxruntime as ort
    import openvino as ov

    m = onnx.load(str(args.model))
    meta = {p.key: p.value for p in m.metadata_props}
    H, W = int(meta["input_height"]), int(meta["input_width"])
    logits = find_tail(m.graph).logits
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as td:
        tails = {}
        v1 = ["depth", "disparity"]
        for label, outs in (("v1", v1), ("std", [*v1, "disparity_std"]), ("peak", [*v1, "/plpp/conf/peak"]),
                            ("mode", [*v1, "disparity_mode"]), ("v2", [*v1, *NEW_OUTPUTS])):
            p = Path(td) / f"{label}.onnx"
            onnx.utils.extract_model(str(args.model), str(p), [logits, "fb"], outs)
            tails[label] = p
        planes = onnx.shape_inference.infer_shapes(m).graph
        n_planes = 126
        for vi in planes.value_info:
            if vi.name == logits and vi.type.tensor_type.shape.dim[1].HasField("dim_value"):
                n_planes = vi.type.tensor_type.shape.dim[1].dim_value
        feed = {logits: (rng.standard_normal((1, n_planes, H, W)) * 3).astype(np.float32),
                "fb": np.array([381.0], np.float32)}
        so = ort.SessionOptions()
        so.intra_op_num_threads = args.threads
        so.inter_op_num_threads = 1
        core = ov.Core()
        cfg = {"INFERENCE_PRECISION_HINT": "bf16", "INFERENCE_NUM_THREADS": str(args.threads), "NUM_STREAMS": "1"}
        runs = {}
        for label, p in tails.items():
            s = ort.InferenceSession(str(p), so, providers=["CPUExecutionProvider"])
            runs[f"ort {label}"] = lambda s=s: s.run(None, feed)
            model = core.read_model(str(p))
            model.reshape({logits: list(feed[logits].shape), "fb": [1]})
            req = core.compile_model(model, "CPU", cfg).create_infer_request()
            runs[f"openvino {label}"] = lambda req=req: req.infer(feed)
        for f in runs.values():
            f()
        times = {k: [] for k in runs}
        for _ in range(args.rounds):
            for k, f in runs.items():
                t0 = time.perf_counter()
                f()
                times[k].append(time.perf_counter() - t0)
    print(f"tail of {args.model.name}: logits [1, {n_planes}, {H}, {W}], {args.threads} threads, "
          f"{args.rounds} alternating rounds")
    med = {k: statistics.median(t) for k, t in times.items()}
    for k, t in times.items():
        print(f"  {k:14s} median {1e3 * med[k]:8.1f} ms (min {1e3 * min(t):7.1f}, max {1e3 * max(t):7.1f})")
    for b in ("ort", "openvino"):
        cost = {k: 1e3 * (med[f"{b} {k}"] - med[f"{b} v1"]) for k in ("std", "peak", "mode", "v2")}
        print(f"  {b}: cost a frame: disparity_std {cost['std']:+.1f} ms, the mode's ArgMax alone "
              f"{cost['peak']:+.1f} ms, disparity_mode {cost['mode']:+.1f} ms, all three {cost['v2']:+.1f} ms")


if __name__ == "__main__":
    main()
