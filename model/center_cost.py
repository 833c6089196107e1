#!/usr/bin/env python3
"""Centre PSMNet's quarter-resolution cost before the upsampling: c - max_d(c).

The soft-argmin is softmax over the disparity planes of the upsampled cost.
The upsampling (bilinear in H, W, then linear along D as a MatMul) gives each
output a convex combination of inputs, so subtracting a per-pixel constant
m(h, w) from the quarter-resolution cost subtracts upsample(m), constant
along D, from every upsampled plane of an output pixel, and the softmax does
not change: the rewrite is exact in real arithmetic (in fp32 ONNX Runtime the
depth moves by about 1e-7 relative, checked below).

Why: under OpenVINO's bf16 the upsampled cost is stored in bf16, whose
spacing grows with magnitude. Uncentred, the planes near the peak (the ones
the softmax weighs) carry logits of several units and lose low bits; centred,
they sit near 0 where bf16 is fine. On the 40 public frames this took the
40-50 m bin's change against ONNX Runtime fp32 from +1.19% to +0.83%
(model/README.md, backend gate).

  python model/center_cost.py models/psmnet_kitti2015.onnx            # in place
  python model/center_cost.py IN.onnx --out OUT.onnx

Idempotent: a model whose `graph` metadata already says so is left alone.
The parity check runs ONNX Runtime fp32 on a KITTI frame (or a random pair)
before and after and writes nothing when the depth moves by more than --tol.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import onnx
from onnx import helper

TAG = "cost centred before the upsampling (c - max_d c; exact, for bf16: model/center_cost.py)"
UPSAMPLE_NODE = "/net/Resize"


def center(model: onnx.ModelProto) -> onnx.ModelProto:
    """Insert ReduceMax over axis 1 (the planes of the [N, D, H, W] cost) and a
    Sub in front of every user of the tensor that the upsampling reads."""
    g = model.graph
    resize = [n for n in g.node if n.name == UPSAMPLE_NODE]
    if len(resize) != 1:
        raise SystemExit(f"expected one node named {UPSAMPLE_NODE}, found {len(resize)}: not a PSMNet export")
    cut = resize[0].input[0]
    opset = max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx"))
    if opset >= 18:
        g.initializer.append(helper.make_tensor("/plpp/center_axes", onnx.TensorProto.INT64, [1], [1]))
        rmax = helper.make_node("ReduceMax", [cut, "/plpp/center_axes"], ["/plpp/cost_max"],
                                name="/plpp/CostMax", keepdims=1)
    else:
        rmax = helper.make_node("ReduceMax", [cut], ["/plpp/cost_max"], name="/plpp/CostMax",
                                axes=[1], keepdims=1)
    sub = helper.make_node("Sub", [cut, "/plpp/cost_max"], ["/plpp/cost_centred"], name="/plpp/CostCentre")
    users = [i for i, n in enumerate(g.node) if cut in n.input]
    for i in users:
        n = g.node[i]
        for j, x in enumerate(n.input):
            if x == cut:
                n.input[j] = "/plpp/cost_centred"
    pos = min(users)
    g.node.insert(pos, sub)
    g.node.insert(pos, rmax)
    meta = {p.key: p for p in model.metadata_props}
    if "graph" in meta:
        meta["graph"].value = meta["graph"].value + "; " + TAG
    else:
        e = model.metadata_props.add()
        e.key, e.value = "graph", TAG
    return model


def is_centred(model: onnx.ModelProto) -> bool:
    return any(p.key == "graph" and TAG in p.value for p in model.metadata_props)


def parity(before: Path, after: Path, kitti: Path, frame: str) -> np.ndarray:
    """Relative fp32 depth change from `before` to `after` on one input."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from plpp_models.parity import kitti_sample, ort_session, random_sample, rel_err

    if (kitti / "image_2" / f"{frame}.png").exists():
        # the server's size for KITTI frames: 384 x 1248 (model/README.md)
        left, right, fb = kitti_sample(kitti, frame, 384, 1248)
        print(f"parity on KITTI {kitti.name}/{frame} 1248x384", file=sys.stderr)
    else:
        left, right, fb = random_sample(256, 512, seed=1)
        print(f"parity on a random 512x256 pair (KITTI not found at {kitti})", file=sys.stderr)
    feeds = {"left": left, "right": right, "fb": fb}
    d0, d1 = (ort_session(p).run(["depth"], feeds)[0] for p in (before, after))
    return rel_err(d1, d0)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", type=Path)
    ap.add_argument("--out", type=Path, help="default: rewrite in place")
    ap.add_argument("--kitti", type=Path, default=Path(__file__).resolve().parents[2] / "shared/kitti/odometry")
    ap.add_argument("--frame", default="000000")
    ap.add_argument("--tol", type=float, default=1e-5, help="max relative depth change allowed (fp32)")
    args = ap.parse_args()
    out = args.out or args.model
    m = onnx.load(str(args.model))
    if is_centred(m):
        print(f"{args.model}: already centred; nothing to do", file=sys.stderr)
        if out != args.model:
            onnx.save(m, str(out))
        return
    m = center(m)
    onnx.checker.check_model(m)
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td) / "centred.onnx"
        onnx.save(m, str(tmp))
        e = parity(args.model, tmp, args.kitti, args.frame)
        ok = bool(np.isfinite(e).all() and e.max() <= args.tol)
        print(f"fp32 depth change: median {np.median(e):.3g} max {e.max():.3g} (tol {args.tol:g}) -> "
              f"{'OK' if ok else 'FAIL'}")
        if not ok:
            sys.exit(1)
        out.write_bytes(tmp.read_bytes())
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
