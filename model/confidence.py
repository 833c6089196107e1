#!/usr/bin/env python3
"""Model contract 2: the confidence of the soft-argmin, as outputs of the graph.

PSMNet's disparity is a soft-argmin: the mean of a distribution over the
disparity planes d = 0 .. P-1 (a softmax of the full-resolution cost, P = 126
for the default model). This rewrite adds three outputs computed from that
same distribution, leaving every existing node (and so `depth` and
`disparity`) untouched:

- `disparity_std`: its standard deviation (pixels at the input resolution),
  sqrt(max(E[d^2] - E[d]^2, 0)), E[d^2] from one more weighted sum of the
  same weights, as a MatMul of d^2 with them;
- `disparity_mode`: the soft-argmin within +-K planes (pixels) of the
  distribution's peak (argmax), renormalised over that window, so that a
  second peak (the background behind an edge) is not averaged in;
- `depth_mode`: `disparity_mode` through the graph's own depth conversion,
  `clamp(fb / max(d, eps), depth_min, depth_max)`.

With `--no-mode` only `disparity_std` is added (the mode's ArgMax and
gather are most of the outputs' cost, and the server does not use the mode
by default); the metadata then has no `mode_window`.

The window is gathered (GatherElements of 2K+1 planes around the argmax),
not masked, so it costs one ArgMax over the planes and a (2K+1)/P slice.

Both tails of the committed models are recognised: the 2D rewrite's
`sum(exp(c - max c) * d) / sum(exp(c - max c))` and the plain graph's
`sum(Softmax(c) * d)`. The planes' values d must be 0 .. P-1 (checked
numerically on the sample: the window's disparities are its plane indices).

  python model/confidence.py IN.onnx --out OUT.onnx [--window 4]
  python model/confidence.py IN.onnx --out OUT.onnx --no-mode        # disparity_std only
  python model/confidence.py IN.onnx --out OUT.onnx --debug-logits   # keeps `logits` as an output (tests)

The check runs ONNX Runtime fp32 before and after on a KITTI frame (or a
random pair) with the softmax's input exposed, recomputes the three outputs
in float64 with numpy from it, and writes nothing when `depth` or
`disparity` moved by more than --tol relative, or a new output is further
than --out-tol from numpy. Metadata: `plpp.contract` = 2, `outputs` (every
output, in order), `mode_window` (K), and the `graph` key notes the rewrite.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

CONTRACT = "2"
NEW_OUTPUTS = ("disparity_std", "disparity_mode", "depth_mode")
DEBUG_OUTPUT = "logits"
P = "/plpp/conf/"


def tag(window: int | None) -> str:
    if window is None:
        return "contract 2: disparity_std, from the soft-argmin's own distribution (model/confidence.py --no-mode)"
    return (f"contract 2: disparity_std, and disparity_mode / depth_mode = soft-argmin within +-{window} px "
            "of the argmax, from the soft-argmin's own distribution (model/confidence.py)")


@dataclass
class Tail:
    logits: str          # [N, P, H, W] input of the softmax
    weights: str         # exp(logits - max) or softmax(logits), [N, P, H, W]
    norm: str | None     # sum of the weights over the planes, or None where they are normalised
    dv: str              # the planes' disparities, broadcastable [1, P, 1, 1]
    weighted: str        # weights * dv
    fb: str              # fb reshaped for broadcasting against [N, H, W]
    eps: str             # the disparity clamp before the division
    depth_lo: str
    depth_hi: str


def _producers(g):
    return {o: n for n in g.node for o in n.output}


def _consumers(g, name):
    return [n for n in g.node if name in n.input]


def find_tail(g) -> Tail:
    """The soft-argmin producing `disparity` and the depth conversion after it."""
    prod = _producers(g)
    d = prod.get("disparity")
    if d is None:
        raise SystemExit("no node produces 'disparity': not a plpp model")

    def weighted_sum(n):
        """ReduceSum(Mul(w, dv)) -> (weights, dv, weighted)."""
        if n.op_type != "ReduceSum":
            return None
        mul = prod.get(n.input[0])
        if mul is None or mul.op_type != "Mul":
            return None
        for i in (0, 1):
            w = prod.get(mul.input[i])
            if w is not None and w.op_type in ("Exp", "Softmax"):
                return w, mul.input[1 - i], mul.output[0]
        return None

    norm = None
    if d.op_type == "Div":
        s1, s0 = prod.get(d.input[0]), prod.get(d.input[1])
        ws = weighted_sum(s1) if s1 is not None else None
        if ws is None or s0 is None or s0.op_type != "ReduceSum" or s0.input[0] != ws[0].output[0]:
            raise SystemExit("disparity = Div(...) but not sum(w * d) / sum(w): unknown tail")
        w, dv, weighted = ws
        if w.op_type != "Exp":
            raise SystemExit("sum(w * d) / sum(w) with w not an Exp: unknown tail")
        sub = prod.get(w.input[0])
        if sub is None or sub.op_type != "Sub" or prod.get(sub.input[1]) is None \
                or prod[sub.input[1]].op_type != "ReduceMax":
            raise SystemExit("exp(c - max c) expected before the soft-argmin")
        logits, norm = sub.input[0], s0.output[0]
    else:
        ws = weighted_sum(d)
        if ws is None or ws[0].op_type != "Softmax":
            raise SystemExit(f"disparity comes from {d.op_type} {d.name}: no soft-argmin to read "
                             "(a model without a distribution over disparities cannot have contract 2)")
        w, dv, weighted = ws
        axis = [a.i for a in w.attribute if a.name == "axis"]
        if axis != [1]:
            raise SystemExit(f"Softmax over axis {axis}, expected 1")
        logits = w.input[0]
    clip = [n for n in _consumers(g, "disparity") if n.op_type == "Clip"]
    if len(clip) != 1:
        raise SystemExit("expected one Clip(disparity, eps) before the depth conversion")
    div = [n for n in _consumers(g, clip[0].output[0]) if n.op_type == "Div"]
    if len(div) != 1 or div[0].input[1] != clip[0].output[0]:
        raise SystemExit("expected depth = fb / Clip(disparity, eps)")
    last = [n for n in _consumers(g, div[0].output[0]) if n.op_type == "Clip"]
    if len(last) != 1 or last[0].output[0] != "depth":
        raise SystemExit("expected depth = Clip(fb / ..., depth_min, depth_max)")
    return Tail(logits=logits, weights=w.output[0], norm=norm, dv=dv, weighted=weighted,
                fb=div[0].input[0], eps=clip[0].input[1], depth_lo=last[0].input[1], depth_hi=last[0].input[2])


class Builder:
    """Nodes and initialisers added under the /plpp/conf/ prefix."""

    def __init__(self):
        self.nodes, self.inits = [], []

    def node(self, op, inputs, name, out=None, **attrs):
        """One node; its output is `P + name`, or `out` (a graph output)."""
        out = out or P + name
        self.nodes.append(helper.make_node(op, inputs, [out], name=P + name.capitalize(), **attrs))
        return out

    def const(self, name, array):
        self.inits.append(numpy_helper.from_array(np.asarray(array), P + name))
        return P + name


def add_outputs(model: onnx.ModelProto, window: int, debug_logits: bool = False,
                with_mode: bool = True) -> onnx.ModelProto:
    """Adds `disparity_std` and, `with_mode`, `disparity_mode` and `depth_mode`."""
    g = model.graph
    if any(o.name in NEW_OUTPUTS for o in g.output):
        raise SystemExit("the model already has the contract-2 outputs")
    t = find_tail(g)
    b = Builder()
    add_std(b, t)
    if with_mode:
        add_mode(b, t, window)
    g.node.extend(b.nodes)
    g.initializer.extend(b.inits)
    depth_out = next(o for o in g.output if o.name == "depth")
    for name in new_outputs(with_mode):
        o = g.output.add()
        o.CopyFrom(depth_out)
        o.name = name
    set_metadata(model, window if with_mode else None)
    return expose_logits(model) if debug_logits else model


def new_outputs(with_mode: bool) -> tuple[str, ...]:
    return NEW_OUTPUTS if with_mode else NEW_OUTPUTS[:1]


def add_std(b: Builder, t: Tail):
    """disparity_std: E[d^2] from the same weights, minus the mean squared; the
    sum over planes as one MatMul [1, P] x [N, P, H*W] (it reads the weights
    once and writes no [N, P, H, W] product: measured 3x cheaper on ONNX
    Runtime than Mul + ReduceSum, free on OpenVINO, which runs it in f32)."""
    d2 = b.node("Reshape", [b.node("Mul", [t.dv, t.dv], "dv2"), b.const("row", np.array([1, -1], np.int64))], "d2")
    wflat = b.node("Reshape", [t.weights, b.const("flat", np.array([0, 0, -1], np.int64))], "wflat")
    s2 = b.node("Reshape", [b.node("MatMul", [d2, wflat], "s2flat"), b.node("Shape", ["disparity"], "dshape")], "s2")
    e2 = b.node("Div", [s2, t.norm], "e2") if t.norm else s2
    var = b.node("Sub", [e2, b.node("Mul", ["disparity", "disparity"], "mean2")], "var")
    b.node("Sqrt", [b.node("Relu", [var], "var0")], "std", out="disparity_std")


def add_mode(b: Builder, t: Tail, window: int):
    """disparity_mode: the weights of the 2K+1 planes around the argmax,
    renormalised; planes outside 0..P-1 (clipped indices) get weight 0; and
    depth_mode from it."""
    axes = b.const("axes", np.array([1], np.int64))
    peak = b.node("ArgMax", [t.logits], "peak", axis=1, keepdims=1)                  # [N, 1, H, W] int64
    offsets = b.const("offsets", np.arange(-window, window + 1, dtype=np.int64).reshape(1, -1, 1, 1))
    idx = b.node("Add", [peak, offsets], "idx")
    planes = b.node("Gather", [b.node("Shape", [t.logits], "shape"), b.const("one", np.array(1, np.int64))], "planes")
    last = b.node("Sub", [planes, b.const("one_i", np.array(1, np.int64))], "last")
    idxc = b.node("Clip", [idx, b.const("zero_i", np.array(0, np.int64)), last], "idxc")
    valid = b.node("Cast", [b.node("Equal", [idx, idxc], "inside")], "valid", to=TensorProto.FLOAT)
    win = b.node("Mul", [b.node("GatherElements", [t.weights, idxc], "gathered", axis=1), valid], "win")
    dw = b.node("Cast", [idxc], "dw", to=TensorProto.FLOAT)
    sw = b.node("ReduceSum", [win, axes], "sw", keepdims=0)
    swd = b.node("ReduceSum", [b.node("Mul", [win, dw], "windw"), axes], "swd", keepdims=0)
    b.node("Div", [swd, sw], "mode", out="disparity_mode")
    dm = b.node("Clip", ["disparity_mode", t.eps, ""], "dmc")
    b.node("Clip", [b.node("Div", [t.fb, dm], "fbd"), t.depth_lo, t.depth_hi], "depth_mode", out="depth_mode")


def expose_logits(model: onnx.ModelProto) -> onnx.ModelProto:
    """Adds the softmax's input [N, P, H, W] as the output `logits` (for checks and
    tests; the metadata's `outputs` lists the contract's outputs only)."""
    g = model.graph
    t = find_tail(g)
    g.output.append(helper.make_tensor_value_info(DEBUG_OUTPUT, TensorProto.FLOAT, ["N", "P", "H", "W"]))
    g.node.append(helper.make_node("Identity", [t.logits], [DEBUG_OUTPUT], name=P + "DebugLogits"))
    return model


def set_metadata(model: onnx.ModelProto, window: int | None):
    """Contract 2's keys; `window` None: no mode outputs, no `mode_window`."""
    props = {p.key: p.value for p in model.metadata_props}
    order = [p.key for p in model.metadata_props]
    props["plpp.contract"] = CONTRACT
    props["outputs"] = ",".join(o.name for o in model.graph.output)
    keys = ["outputs", "graph"]
    if window is not None:
        props["mode_window"] = str(window)
        keys.insert(1, "mode_window")
    props["graph"] = (props["graph"] + "; " if props.get("graph") else "") + tag(window)
    for k in keys:
        if k not in order:
            order.append(k)
    del model.metadata_props[:]
    for k in order:
        e = model.metadata_props.add()
        e.key, e.value = k, props[k]


def reference(logits: np.ndarray, window: int):
    """float64 mean, std and windowed mode of softmax(logits) over axis 1."""
    c = logits.astype(np.float64)
    e = np.exp(c - c.max(1, keepdims=True))
    p = e / e.sum(1, keepdims=True)
    d = np.arange(c.shape[1], dtype=np.float64).reshape(1, -1, 1, 1)
    mean = (p * d).sum(1)
    std = np.sqrt((p * (d - mean[:, None]) ** 2).sum(1))
    a = c.argmax(1)[:, None]
    inwin = np.abs(d - a) <= window
    mode = (p * d * inwin).sum(1) / (p * inwin).sum(1)
    return mean, std, mode


def check(before: Path, after_debug: Path, window: int, feeds: dict):
    """Per output: the largest difference, against the unmodified model (depth,
    disparity: relative) and against numpy from the logits (new: absolute px)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from plpp_models.parity import ort_session, rel_err

    d0, disp0 = ort_session(before).run(["depth", "disparity"], feeds)
    meta = {p.key: p.value for p in onnx.load(str(before), load_external_data=False).metadata_props}
    after_outputs = {o.name for o in onnx.load(str(after_debug), load_external_data=False).graph.output}
    with_mode = "disparity_mode" in after_outputs
    names = ["depth", "disparity", *new_outputs(with_mode), DEBUG_OUTPUT]
    out = dict(zip(names, ort_session(after_debug).run(names, feeds)))
    mean, std, mode = reference(out[DEBUG_OUTPUT], window)
    del out[DEBUG_OUTPUT]
    errs = {
        "depth (rel, vs before)": rel_err(out["depth"], d0).max(),
        "disparity (rel, vs before)": rel_err(out["disparity"], disp0).max(),
        "disparity (px, vs numpy mean)": np.abs(out["disparity"] - mean).max(),
        "disparity_std (px, vs numpy)": np.abs(out["disparity_std"] - std).max(),
        "disparity_std (px, vs numpy, median)": np.median(np.abs(out["disparity_std"] - std)),
    }
    if with_mode:
        fb = feeds["fb"].reshape(-1, 1, 1).astype(np.float64)
        depth_mode = np.clip(fb / np.maximum(mode, 1e-3), float(meta["depth_min"]), float(meta["depth_max"]))
        errs["disparity_mode (px, vs numpy)"] = np.abs(out["disparity_mode"] - mode).max()
        errs["depth_mode (rel, vs numpy)"] = rel_err(out["depth_mode"], depth_mode).max()
    return errs, out


def sample_feeds(kitti: Path, frame: str, size=(384, 1248)):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from plpp_models.parity import kitti_sample, random_sample

    if (kitti / "image_2" / f"{frame}.png").exists():
        left, right, fb = kitti_sample(kitti, frame, *size)
        print(f"check on KITTI {kitti.name}/{frame} {size[1]}x{size[0]}", file=sys.stderr)
    else:
        left, right, fb = random_sample(256, 512, seed=1)
        print(f"check on a random 512x256 pair (KITTI not found at {kitti})", file=sys.stderr)
    return {"left": left, "right": right, "fb": fb}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--window", type=int, default=4, help="K: the mode's window is the argmax +-K planes (px)")
    ap.add_argument("--debug-logits", action="store_true", help="keep the softmax's input as output 'logits'")
    ap.add_argument("--no-mode", action="store_true",
                    help="disparity_std only: no disparity_mode / depth_mode (and no mode_window key)")
    ap.add_argument("--kitti", type=Path, default=Path(__file__).resolve().parents[2] / "shared/kitti/odometry")
    ap.add_argument("--frame", default="000000")
    ap.add_argument("--tol", type=float, default=1e-6, help="max relative change of depth and disparity")
    ap.add_argument("--out-tol", type=float, default=1e-2, help="max abs difference (px) of the new outputs to numpy")
    ap.add_argument("--no-check", action="store_true")
    args = ap.parse_args()
    v2 = add_outputs(onnx.load(str(args.model)), args.window, args.debug_logits, with_mode=not args.no_mode)
    onnx.checker.check_model(v2)
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td) / "v2.onnx"
        onnx.save(v2, str(tmp))
        if not args.no_check:
            dbg = Path(td) / "v2_debug.onnx"
            onnx.save(v2 if args.debug_logits else expose_logits(onnx.load(str(tmp))), str(dbg))
            errs, _ = check(args.model, dbg, args.window, sample_feeds(args.kitti, args.frame))
            ok = True
            for k, v in errs.items():
                limit = args.tol if "vs before" in k else args.out_tol
                bad = not (np.isfinite(v) and v <= limit)
                ok &= not bad
                print(f"  {k:40s} {v:.3g} (limit {limit:g}){'  FAIL' if bad else ''}")
            if not ok:
                print("check failed: nothing written", file=sys.stderr)
                sys.exit(1)
        args.out.write_bytes(tmp.read_bytes())
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
