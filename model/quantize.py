#!/usr/bin/env python3
"""int8 static QDQ quantisation of a plpp stereo ONNX model (ONNX Runtime tools).

quant_pre_process (shape inference + graph optimisation, folds batch norms),
then quantize_static, QDQ format, per-channel int8 weights, uint8 activations,
MinMax calibration on --calib-frames real KITTI crops (--calib-size, padded as
the server pads). Metadata is copied from the input model; `name` gets a suffix
and `quantization` describes the settings.

  python model/quantize.py --model /tmp/psmnet_qtail.onnx --out /tmp/psmnet_qtail_int8.onnx --ops all
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plpp_models import kitti  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"
CALIB_IDS = ["010002", "040006", "060002", "080006"]  # odometry frames not in the reference set


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--ops", default="all", help="'all', or a comma list of op types, e.g. Conv,ConvTranspose")
    ap.add_argument("--exclude-tail", action="store_true",
                    help="keep the nodes after the last 3D convolution (softmax/regression/resize) in fp32")
    ap.add_argument("--name-contains", default="",
                    help="quantise only nodes (of --ops types) whose name contains this, e.g. feature_extraction")
    ap.add_argument("--kitti", default=str(SHARED / "kitti" / "odometry"))
    ap.add_argument("--calib-frames", nargs="*", default=CALIB_IDS)
    ap.add_argument("--calib-size", default="256x512")
    args = ap.parse_args()
    import onnx
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                          quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    ch, cw = (int(x) for x in args.calib_size.split("x"))
    root = Path(args.kitti)
    samples = []
    for fid in args.calib_frames:
        L = kitti.read_rgb(root / "image_2" / f"{fid}.png")
        R = kitti.read_rgb(root / "image_3" / f"{fid}.png")
        fu, b = kitti.focal_baseline(kitti.read_calib(root / "calib" / f"{fid}.txt"))
        h, w = L.shape[1:]
        x0 = (w - cw) // 2
        samples.append({"left": kitti.pad_top_right(L[:, -ch:, x0:x0 + cw], ch, cw)[None],
                        "right": kitti.pad_top_right(R[:, -ch:, x0:x0 + cw], ch, cw)[None],
                        "fb": np.array([fu * b], np.float32)})

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.it = iter(samples)

        def get_next(self):
            return next(self.it, None)

    src = onnx.load(args.model)
    meta = {p.key: p.value for p in src.metadata_props}
    with tempfile.TemporaryDirectory() as td:
        pre = Path(td) / "pre.onnx"
        quant_pre_process(args.model, str(pre), skip_symbolic_shape=True)
        pm = onnx.load(str(pre))
        op_types = None
        if args.ops != "all":
            op_types = args.ops.split(",")
        exclude = []
        if args.exclude_tail:
            nodes = list(pm.graph.node)
            last = max(i for i, n in enumerate(nodes) if n.op_type == "Conv" and len(n.input) and True)
            exclude = [n.name for n in nodes[last + 1:]]
        nodes = None
        if args.name_contains:
            nodes = [n.name for n in pm.graph.node if args.name_contains in n.name
                     and (op_types is None or n.op_type in op_types)]
            print(f"quantising {len(nodes)} nodes containing {args.name_contains!r}", file=sys.stderr)
        quantize_static(str(pre), args.out, Reader(), quant_format=QuantFormat.QDQ, op_types_to_quantize=op_types,
                        nodes_to_quantize=nodes, per_channel=True, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        calibrate_method=CalibrationMethod.MinMax, nodes_to_exclude=exclude)
    q = onnx.load(args.out)
    del q.metadata_props[:]
    meta["name"] = meta.get("name", "model") + "-int8"
    meta["quantization"] = (f"int8 static QDQ, per-channel s8 weights, u8 activations, ops={args.ops}"
                            f"{', tail fp32' if args.exclude_tail else ''}"
                            f"{', nodes containing ' + args.name_contains if args.name_contains else ''}, MinMax calibration on "
                            f"{len(samples)} KITTI crops {ch}x{cw} ({','.join(args.calib_frames)})")
    for k, v in meta.items():
        e = q.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(q, args.out)
    print(f"wrote {args.out} ({Path(args.out).stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
