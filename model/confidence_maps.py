#!/usr/bin/env python3
"""Run a contract-2 model (ONNX Runtime fp32) over a KITTI folder and save, per
frame and cropped to the image, the maps of the three disparity estimates:

  OUT/mean/<id>.npy   depth from the soft-argmin (the `depth` output), metres
  OUT/mode/<id>.npy   depth from the mode-centred disparity (`depth_mode`), metres
  OUT/std/<id>.npy    `disparity_std`, pixels at the input resolution

With --windows K..., the mode-centred depth for other windows too
(OUT/mode_k<K>/<id>.npy), computed with numpy from the softmax's input (the
graph's `logits`, exposed by model/confidence.py's expose_logits), and the
graph's own outputs are compared with numpy's (printed per frame), so the
window can be chosen by measurement without a model per window.

Frames are padded as the server pads them (top and right, the model's pad
colour, to input_height x input_width). The maps are what `plpp eval-gdc
--depth-dir OUT/mean` (or mode, or mode_k<K>) reads.

  python model/confidence_maps.py --model models/psmnet_kitti2015.onnx --out /tmp/maps --windows 2 4 8
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from confidence import DEBUG_OUTPUT, NEW_OUTPUTS, expose_logits, reference  # noqa: E402
from plpp_models import kitti  # noqa: E402
from plpp_models.parity import ort_session  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"


def window_modes(logits: np.ndarray, windows) -> dict[int, np.ndarray]:
    """Mode-centred disparity [H, W] for each window K, float64 (logits [P, H, W])."""
    c = logits.astype(np.float64)
    e = np.exp(c - c.max(0, keepdims=True))
    peak = c.argmax(0)
    out = {}
    for k in windows:
        idx = peak[None] + np.arange(-k, k + 1).reshape(-1, 1, 1)
        inside = (idx >= 0) & (idx < c.shape[0])
        w = np.take_along_axis(e, np.clip(idx, 0, c.shape[0] - 1), 0) * inside
        out[k] = (w * idx).sum(0) / w.sum(0)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=Path("models/psmnet_kitti2015.onnx"))
    ap.add_argument("--kitti", type=Path, default=SHARED / "kitti" / "odometry")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--ids", nargs="*", help="default: every frame of --kitti")
    ap.add_argument("--windows", type=int, nargs="*", default=[])
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    m = onnx.load(str(args.model))
    meta = {p.key: p.value for p in m.metadata_props}
    if meta.get("plpp.contract") != "2":
        raise SystemExit(f"{args.model}: plpp.contract {meta.get('plpp.contract')!r}, not 2 (model/confidence.py)")
    H, W = int(meta["input_height"]), int(meta["input_width"])
    K = int(meta["mode_window"])
    dmin, dmax = float(meta["depth_min"]), float(meta["depth_max"])
    ids = args.ids or sorted(p.stem for p in (args.kitti / "image_2").glob("*.png"))
    names = ["depth", *NEW_OUTPUTS] + ([DEBUG_OUTPUT] if args.windows else [])
    with tempfile.TemporaryDirectory() as td:
        path = args.model
        if args.windows:
            path = Path(td) / "debug.onnx"
            onnx.save(expose_logits(m), str(path))
        sess = ort_session(path, args.threads)
    dirs = {"mean": "depth", "mode": "depth_mode", "std": "disparity_std"}
    for d in [*dirs, *(f"mode_k{k}" for k in args.windows)]:
        (args.out / d).mkdir(parents=True, exist_ok=True)
    for fid in ids:
        left = kitti.read_rgb(args.kitti / "image_2" / f"{fid}.png")
        right = kitti.read_rgb(args.kitti / "image_3" / f"{fid}.png")
        fu, b = kitti.focal_baseline(kitti.read_calib(args.kitti / "calib" / f"{fid}.txt"))
        h, w = left.shape[1:]
        Hp, Wp = max(H, kitti.round_up(h, 16)), max(W, kitti.round_up(w, 16))
        feeds = {"left": kitti.pad_top_right(left, Hp, Wp)[None], "right": kitti.pad_top_right(right, Hp, Wp)[None],
                 "fb": np.array([fu * b], np.float32)}
        t0 = time.perf_counter()
        out = dict(zip(names, sess.run(names, feeds)))
        t_run = time.perf_counter() - t0
        for d, name in dirs.items():
            np.save(args.out / d / f"{fid}.npy", np.ascontiguousarray(kitti.crop_top_right(out[name][0], h, w)))
        line = f"{fid}: run {t_run:.2f} s"
        if args.windows:
            logits = out[DEBUG_OUTPUT][0]
            _, std, mode = reference(logits[None], K)
            line += (f", graph vs numpy: std max {np.abs(out['disparity_std'][0] - std[0]).max():.2e} px, "
                     f"mode max {np.abs(out['disparity_mode'][0] - mode[0]).max():.2e} px")
            for k, dk in window_modes(logits, args.windows).items():
                depth = np.clip(fu * b / np.maximum(dk, 1e-3), dmin, dmax).astype(np.float32)
                np.save(args.out / f"mode_k{k}" / f"{fid}.npy", np.ascontiguousarray(kitti.crop_top_right(depth, h, w)))
        print(line, flush=True)


if __name__ == "__main__":
    main()
