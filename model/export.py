#!/usr/bin/env python3
"""Export a plpp stereo model to ONNX with the plpp model contract.

Contract (checked by the Rust server at load; see model/README.md):
  inputs  left, right  uint8   [N,3,H,W]  RGB, padded by the caller (top, right)
          fb           float32 [N]        focal length (px) x baseline (m) at the input resolution
  outputs depth        float32 [N,H,W]    metres, clamp(fb / max(disp, 1e-3), depth_min, depth_max)
          disparity    float32 [N,H,W]    pixels
  metadata_props: plpp.contract, name, version, kind, input_height, input_width,
  size_multiple, dynamic_shape, padding, depth_min, depth_max, weights, license

The export FAILS (exit code 1, no file written) when ONNX Runtime and PyTorch
disagree on a real KITTI crop by more than --tol relative depth error.

Examples:
  python model/export.py --kind psmnet --out models/psmnet_kitti2015.onnx
  python model/export.py --kind tiny --out models/tiny_random.onnx
  python model/export.py --kind sdn --checkpoint ckpt.pt --out /tmp/sdn.onnx
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plpp_models import psmnet, tiny, weights  # noqa: E402
from plpp_models.parity import kitti_sample, ort_session, random_sample, rel_err  # noqa: E402

DEPTH_MIN = 1.0
DEPTH_MAX = 400.0
PAD_DESC = "top,right;value=124,116,104"
GRAPH_CONV2D = ("conv2d: 3x3x3 stride-1 Conv3d as three dilated Conv2d on a D-interleaved layout, "
                "BN folded, soft-argmin as sum(exp*d)/sum(exp) (model/plpp_models/psmnet_conv2d.py)")
KITTI_FB = 381.0  # fu * baseline of the 40 odometry frames: 380.3 .. 382.7 px m
DEFAULT_KITTI = Path(__file__).resolve().parents[2] / "shared" / "kitti" / "odometry"


def build(args):
    if args.kind == "psmnet":
        if args.maxdisp % 16 or not 16 <= args.maxdisp <= 192:
            raise SystemExit("--maxdisp must be a multiple of 16 in 16..192 (maxdisp/4 planes through two stride-2 levels)")
        net = psmnet.PSMNet(args.maxdisp, tail=args.tail, disp_grid=args.disp_grid)
        weights.load_psmnet(net)
        meta = dict(name="psmnet-kitti2015" + ("" if args.tail == "full" else "-" + args.tail),
                    kind="psmnet", weights=weights.PROVENANCE, license=weights.LICENSE)
    elif args.kind == "sdn":
        from plpp_models import sdn
        net = sdn.SDN(tail=args.tail)
        if args.checkpoint:
            ck = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
            net.load_state_dict(ck["model"] if "model" in ck else ck, strict=True)
            prov = f"SDN fine-tuned from PSMNet KITTI 2015 weights; checkpoint {Path(args.checkpoint).name}"
        else:
            weights.load_psmnet(net.psm)
            prov = "SDN initialised from " + weights.PROVENANCE + " (not trained)"
        meta = dict(name="sdn-kitti", kind="sdn", weights=prov, license=weights.LICENSE)
    elif args.kind == "tiny":
        net = tiny.TinyStereo(192, seed=0)
        meta = dict(name="tiny-random", kind="psmnet",
                    weights="random (torch seed 0), for tests only; not a stereo model",
                    license="MIT")
    else:
        raise SystemExit(f"unknown kind {args.kind}")
    if getattr(args, "conv2d", False):
        if args.kind != "psmnet" or args.tail != "full" or args.subpixel_deconv:
            raise SystemExit("--conv2d is implemented for --kind psmnet --tail full without --subpixel-deconv")
        from plpp_models import psmnet_conv2d
        net = psmnet_conv2d.PSMNetConv2d(net.eval()).eval()
        meta["graph"] = GRAPH_CONV2D
    if args.kind == "psmnet" and args.maxdisp != 192:
        # the soft-argmin runs over disparities 0..P-1, so the nearest depth the network
        # can output is fb / (P - 1); the constant clamp (depth_min) stays a true lower bound
        nq = args.maxdisp // 4
        if args.disp_grid == "192":
            top = psmnet.disparity_grid_matrix(nq).shape[0] - 1
            how = f"disparity axis upsampled on the official maxdisp-192 grid (quarter plane k = disparity k*191/47) to 0..{top}"
        else:
            top = args.maxdisp - 1
            how = f"trilinear to {args.maxdisp} planes"
        md = (f"maxdisp {args.maxdisp} ({nq} quarter-resolution planes, {how}): disparity <= {top} px, so depth >= "
              f"fb/{top} ({KITTI_FB / top:.2f} m at KITTI fb {KITTI_FB:.0f} px m); nearer surfaces read as about that depth")
        meta["graph"] = meta["graph"] + "; " + md if "graph" in meta else md
    if args.subpixel_deconv:
        net.eval()
        psmnet.use_subpixel_deconvs(net)
        meta["name"] += "-spdc"
    model = psmnet.StereoDepth(net, DEPTH_MIN, DEPTH_MAX).eval()
    meta["depth_min"], meta["depth_max"] = DEPTH_MIN, DEPTH_MAX
    if args.kind == "sdn":
        # SDN regresses over depth planes 1..80 m: that is its range
        meta["depth_min"], meta["depth_max"] = 1.0, 80.0
        model = net.contract_wrapper(1.0, 80.0).eval()
    return model, meta


def to_fp16_initializers(model_proto):
    """Store float32 initialisers (>= 16 elements) as float16 + a Cast to float32."""
    import onnx
    from onnx import helper, numpy_helper
    g = model_proto.graph
    new_inits, casts = [], []
    for init in g.initializer:
        arr = numpy_helper.to_array(init)
        if arr.dtype == np.float32 and arr.size >= 16:
            h16 = numpy_helper.from_array(arr.astype(np.float16), init.name + "__fp16")
            new_inits.append(h16)
            casts.append(helper.make_node("Cast", [h16.name], [init.name], to=onnx.TensorProto.FLOAT,
                                          name=init.name + "__cast"))
        else:
            new_inits.append(init)
    del g.initializer[:]
    g.initializer.extend(new_inits)
    nodes = list(g.node)
    del g.node[:]
    g.node.extend(casts + nodes)
    return model_proto


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kind", choices=["psmnet", "sdn", "tiny"], default="psmnet")
    ap.add_argument("--out", required=True)
    ap.add_argument("--tail", choices=["full", "quarter", "q192"], default="full")
    ap.add_argument("--subpixel-deconv", action="store_true",
                    help="rewrite ConvTranspose3d+BN as Conv3d + pixel shuffle (exact; quantisable)")
    ap.add_argument("--conv2d", action="store_true",
                    help="PSMNet only: run the 3D convolutions as 2D convolutions (exact; faster in ONNX Runtime)")
    ap.add_argument("--maxdisp", type=int, default=192,
                    help="PSMNet only: disparity range in pixels (multiple of 16; 192 = the official value). "
                         "The 3D part runs over maxdisp/4 planes; nearest depth fb/(maxdisp-1)")
    ap.add_argument("--disp-grid", choices=["192", "own"], default="192",
                    help="with --maxdisp < 192: '192' keeps the official model's quarter -> full disparity "
                         "mapping (fewer output planes); 'own' upsamples trilinearly to maxdisp planes")
    ap.add_argument("--checkpoint", help="SDN checkpoint (train_sdn.py)")
    ap.add_argument("--height", type=int, default=384)
    ap.add_argument("--width", type=int, default=1248)
    ap.add_argument("--static", action="store_true", help="fixed N=1, HxW instead of dynamic axes")
    ap.add_argument("--fp16-weights", action="store_true",
                    help="store weights as float16 (+Cast); kept only if parity still holds")
    ap.add_argument("--opset", type=int, default=17)
    ap.add_argument("--kitti", default=str(DEFAULT_KITTI), help="KITTI folder for the parity check")
    ap.add_argument("--parity-frame", default="000000")
    ap.add_argument("--parity-size", default="256x512", help="HxW of the parity crop (dynamic models)")
    ap.add_argument("--tol", type=float, default=1e-3, help="max relative depth error ORT vs torch")
    ap.add_argument("--version", default="1")
    args = ap.parse_args()
    torch.set_num_threads(2)

    model, meta = build(args)
    H, W = args.height, args.width
    dynamic = not args.static
    ex = random_sample(64 * 4, 64 * 4) if dynamic else random_sample(H, W)
    ex_t = tuple(torch.from_numpy(a) for a in ex)

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td) / "model.onnx"
        dyn = None
        if dynamic:
            dyn = {"left": {0: "N", 2: "H", 3: "W"}, "right": {0: "N", 2: "H", 3: "W"}, "fb": {0: "N"},
                   "depth": {0: "N", 1: "H", 2: "W"}, "disparity": {0: "N", 1: "H", 2: "W"}}
        t0 = time.time()
        with torch.no_grad():
            torch.onnx.export(model, ex_t, str(tmp), input_names=["left", "right", "fb"],
                              output_names=["depth", "disparity"], dynamic_axes=dyn,
                              opset_version=args.opset, do_constant_folding=True, dynamo=False)
        print(f"exported in {time.time() - t0:.1f}s", file=sys.stderr)

        import onnx
        mp = onnx.load(str(tmp))
        md = {
            "plpp.contract": "1",
            "name": meta["name"],
            "version": args.version,
            "kind": meta["kind"],
            "input_height": str(H),
            "input_width": str(W),
            "size_multiple": "16",
            "dynamic_shape": "true" if dynamic else "false",
            "padding": PAD_DESC,
            "depth_min": repr(meta["depth_min"]),
            "depth_max": repr(meta["depth_max"]),
            "weights": meta["weights"],
            "license": meta["license"],
        }
        if "graph" in meta:
            md["graph"] = meta["graph"]
        if dynamic:
            md["min_height"] = "256"
            md["min_width"] = "256"
        del mp.metadata_props[:]
        for k, v in md.items():
            e = mp.metadata_props.add()
            e.key, e.value = k, v
        mp.producer_name = "plpp model/export.py"
        if getattr(args, "conv2d", False):
            # exact; keeps OpenVINO's bf16 within the accuracy gate (model/center_cost.py)
            from center_cost import center
            mp = center(mp)
        onnx.checker.check_model(mp)

        # parity check on a real KITTI crop (random pattern if no KITTI data)
        if dynamic:
            ph, pw = (int(x) for x in args.parity_size.split("x"))
        else:
            ph, pw = H, W
        kroot = Path(args.kitti)
        if (kroot / "image_2" / f"{args.parity_frame}.png").exists():
            sample = kitti_sample(kroot, args.parity_frame, ph, pw)
            src = f"KITTI {kroot.name}/{args.parity_frame} {ph}x{pw}"
        else:
            sample = random_sample(ph, pw, seed=1)
            src = f"random pattern {ph}x{pw} (KITTI not found at {kroot})"
        with torch.no_grad():
            t0 = time.time()
            ref_depth, ref_disp = (t.numpy() for t in model(*(torch.from_numpy(a) for a in sample)))
            t_torch = time.time() - t0

        variants = [("fp32", mp)]
        if args.fp16_weights:
            mp16 = onnx.ModelProto()
            mp16.CopyFrom(mp)
            variants.insert(0, ("fp16-weights", to_fp16_initializers(mp16)))
        chosen = None
        for label, cand in variants:
            p = Path(td) / f"{label}.onnx"
            onnx.save(cand, str(p))
            sess = ort_session(p)
            t0 = time.time()
            depth, disp = sess.run(["depth", "disparity"], {"left": sample[0], "right": sample[1], "fb": sample[2]})
            t_ort = time.time() - t0
            e = rel_err(depth, ref_depth)
            ok = np.isfinite(depth).all() and float(e.max()) <= args.tol
            print(f"parity [{label}] on {src}: depth rel err median {np.median(e):.3g} max {e.max():.3g}; "
                  f"disparity abs err max {np.abs(disp - ref_disp).max():.3g} px; "
                  f"torch {t_torch:.2f}s ort {t_ort:.2f}s -> {'OK' if ok else 'FAIL'}")
            if ok:
                chosen = p
                break
        if chosen is None:
            print(f"parity check FAILED (tol {args.tol}); nothing written", file=sys.stderr)
            sys.exit(1)
        os.replace(chosen, out) if Path(td).stat().st_dev == out.parent.stat().st_dev else out.write_bytes(chosen.read_bytes())
    h = weights.sha256_file(out)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB) sha256 {h}")


if __name__ == "__main__":
    main()
