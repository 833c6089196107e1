#!/usr/bin/env python3
"""A tiny random-weight model of contract 2, for the Rust tests (not a stereo model).

Built with the `onnx` package alone (no torch), with PSMNet's tail: a cost
over D = 8 quarter-resolution planes (one 3x3 convolution with random weights,
numpy seed 0, of the 4x4-averaged left and right images), bilinearly
upsampled to the input size (align_corners), interpolated along disparity on
the official model's grid to P = 29 planes (one MatMul, as
model/plpp_models/psmnet.py's disparity_grid_matrix), then the 2D rewrite's
soft-argmin sum(exp(c - max c) * d) / sum(exp(c - max c)) and the contract's
depth conversion. model/confidence.py then adds the contract-2 outputs, and
the softmax's input stays an output (`logits`, [N, P, H, W]) so that a test
can recompute every output from it independently.

  python model/tiny_v2.py --out models/tiny_v2.onnx
  python model/tiny_v2.py --no-mode --out models/tiny_v2_std.onnx   # disparity_std only
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

sys.path.insert(0, str(Path(__file__).resolve().parent))
from confidence import add_outputs  # noqa: E402

D = 8            # quarter-resolution planes
OFFICIAL = 192   # the official maxdisp whose quarter -> full grid the tail keeps
WINDOW = 4
META = {
    "plpp.contract": "1",
    "name": "tiny-v2",
    "version": "1",
    "kind": "psmnet",
    "input_height": "384",
    "input_width": "1248",
    "size_multiple": "16",
    "dynamic_shape": "true",
    "padding": "top,right;value=124,116,104",
    "depth_min": "1.0",
    "depth_max": "400.0",
    "weights": "random (numpy seed 0), for tests only; not a stereo model",
    "license": "MIT",
    "min_height": "256",
    "min_width": "256",
}


def grid_matrix(nplanes: int) -> np.ndarray:
    """[n_out, nplanes]: linear interpolation at quarter coordinate d * 47 / 191."""
    q = OFFICIAL // 4
    ratio = (q - 1) / (OFFICIAL - 1)
    n_out = int(((nplanes - 1) * (OFFICIAL - 1)) // (q - 1)) + 1
    pos = np.arange(n_out) * ratio
    i0 = np.minimum(np.floor(pos).astype(int), nplanes - 1)
    f = pos - i0
    m = np.zeros((n_out, nplanes))
    m[np.arange(n_out), i0] += 1 - f
    m[np.arange(n_out), np.minimum(i0 + 1, nplanes - 1)] += f
    return m.astype(np.float32)


def build() -> onnx.ModelProto:
    rng = np.random.default_rng(0)
    grid = grid_matrix(D)
    inits = [
        numpy_helper.from_array(np.float32(1 / 255), "inv255"),
        numpy_helper.from_array(np.float32(0.5), "half"),
        numpy_helper.from_array((rng.standard_normal((D, 6, 3, 3)) * 2.0).astype(np.float32), "conv_w"),
        numpy_helper.from_array((rng.standard_normal(D) * 0.5).astype(np.float32), "conv_b"),
        numpy_helper.from_array(grid, "grid"),
        numpy_helper.from_array(np.array([2, 3], np.int64), "hw_idx"),
        numpy_helper.from_array(np.array([0, 1], np.int64), "nc_idx"),
        numpy_helper.from_array(np.array([0], np.int64), "zero"),
        numpy_helper.from_array(np.array([1], np.int64), "axes1"),
        numpy_helper.from_array(np.array([D, -1], np.int64), "flat_tail"),
        numpy_helper.from_array(np.arange(grid.shape[0], dtype=np.float32).reshape(1, -1, 1, 1), "dv"),
        numpy_helper.from_array(np.array([-1, 1, 1], np.int64), "fb_shape"),
        numpy_helper.from_array(np.float32(1e-3), "eps"),
        numpy_helper.from_array(np.float32(float(META["depth_min"])), "dmin"),
        numpy_helper.from_array(np.float32(float(META["depth_max"])), "dmax"),
    ]
    n = helper.make_node
    nodes = [
        n("Cast", ["left"], ["lf"], to=TensorProto.FLOAT),
        n("Cast", ["right"], ["rf"], to=TensorProto.FLOAT),
        n("Concat", ["lf", "rf"], ["lr"], axis=1),
        n("Mul", ["lr", "inv255"], ["x01"]),
        n("Sub", ["x01", "half"], ["x"]),
        n("AveragePool", ["x"], ["xq"], kernel_shape=[4, 4], strides=[4, 4]),
        n("Conv", ["xq", "conv_w", "conv_b"], ["cost"], pads=[1, 1, 1, 1]),           # [N, D, H/4, W/4]
        # bilinear to the input's H, W (align_corners), as PSMNet's tail
        n("Shape", ["left"], ["in_shape"]),
        n("Gather", ["in_shape", "hw_idx"], ["hw"]),
        n("Shape", ["cost"], ["cost_shape"]),
        n("Gather", ["cost_shape", "nc_idx"], ["nc"]),
        n("Concat", ["nc", "hw"], ["sizes"], axis=0),
        n("Resize", ["cost", "", "", "sizes"], ["up"], mode="linear",
          coordinate_transformation_mode="align_corners"),                            # [N, D, H, W]
        # along disparity: [P, D] x [N, D, H*W]
        n("Gather", ["in_shape", "zero"], ["batch"]),
        n("Concat", ["batch", "flat_tail"], ["flat_shape"], axis=0),
        n("Reshape", ["up", "flat_shape"], ["upf"]),
        n("MatMul", ["grid", "upf"], ["cf"]),                                          # [N, P, H*W]
        n("Shape", ["up"], ["up_shape"]),
        n("Gather", ["up_shape", "hw_idx"], ["up_hw"]),
        n("Shape", ["cf"], ["cf_shape"]),
        n("Gather", ["cf_shape", "nc_idx"], ["np_"]),
        n("Concat", ["np_", "up_hw"], ["c_shape"], axis=0),
        n("Reshape", ["cf", "c_shape"], ["c"]),                                        # [N, P, H, W]
        # soft-argmin, as the 2D rewrite computes it
        n("ReduceMax", ["c"], ["cmax"], axes=[1], keepdims=1),
        n("Sub", ["c", "cmax"], ["cc"]),
        n("Exp", ["cc"], ["e"]),
        n("Mul", ["e", "dv"], ["ed"]),
        n("ReduceSum", ["ed", "axes1"], ["s1"], keepdims=0),
        n("ReduceSum", ["e", "axes1"], ["s0"], keepdims=0),
        n("Div", ["s1", "s0"], ["disparity"]),
        n("Reshape", ["fb", "fb_shape"], ["fbr"]),
        n("Clip", ["disparity", "eps", ""], ["dclip"]),
        n("Div", ["fbr", "dclip"], ["dd"]),
        n("Clip", ["dd", "dmin", "dmax"], ["depth"]),
    ]
    img = ["N", 3, "H", "W"]
    graph = helper.make_graph(
        nodes, "tiny_v2",
        [helper.make_tensor_value_info("left", TensorProto.UINT8, img),
         helper.make_tensor_value_info("right", TensorProto.UINT8, img),
         helper.make_tensor_value_info("fb", TensorProto.FLOAT, ["N"])],
        [helper.make_tensor_value_info("depth", TensorProto.FLOAT, ["N", "H", "W"]),
         helper.make_tensor_value_info("disparity", TensorProto.FLOAT, ["N", "H", "W"])],
        inits)
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="plpp model/tiny_v2.py")
    m.ir_version = 8
    for k, v in META.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    return m


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("models/tiny_v2.onnx"))
    ap.add_argument("--no-mode", action="store_true", help="disparity_std only (models/tiny_v2_std.onnx)")
    args = ap.parse_args()
    m = add_outputs(build(), WINDOW, debug_logits=True, with_mode=not args.no_mode)
    onnx.checker.check_model(m, full_check=True)
    onnx.save(m, str(args.out))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
