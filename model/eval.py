#!/usr/bin/env python3
"""Evaluate an ONNX stereo model (plpp contract) against projected LiDAR on KITTI.

Folder layout (KITTI object style): image_2/, image_3/, calib/, velodyne/.
Each frame is padded as the Rust server does (uint8, top and right, pad colour
from the model's `padding` metadata) to the model's input_height x input_width
(or, with --size-multiple, to the next multiple of 16), run with ONNX Runtime,
cropped back. LiDAR: points x>0, p_rect = R0_rect Tr_velo_to_cam [x y z 1],
pixel = P2 p_rect, u, v = np.round, z > 0.1 inside the image, nearest wins.
Only pixels with LiDAR depth and predicted depth > 0 are evaluated.
Bins by LiDAR depth: 0-10, ..., 70-80 m, plus an all row (0-80 m).

  python model/eval.py --model models/psmnet_kitti2015.onnx --kitti ../shared/kitti/odometry \
      --out model/results/psmnet_odometry40.txt
"""
from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plpp_models import kitti  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"
EDGES = list(range(0, 81, 10))


def parse_pad(meta):
    p = meta.get("padding", "top,right;value=0,0,0")
    where, _, val = p.partition(";value=")
    if where != "top,right":
        raise SystemExit(f"unsupported padding {p!r}")
    return tuple(int(x) for x in val.split(","))


def table(pred_all, ref_all) -> str:
    lines = [f"{'range_m':>8} {'count':>9} {'mean_abs':>9} {'median_abs':>10} {'rmse':>8} {'bias':>8} {'mean_rel':>9}"]

    def row(name, p, r):
        if len(r) == 0:
            return f"{name:>8} {0:>9} {'-':>9} {'-':>10} {'-':>8} {'-':>8} {'-':>9}"
        e = p - r
        a = np.abs(e)
        return (f"{name:>8} {len(r):>9d} {a.mean():>9.3f} {np.median(a):>10.3f} {np.sqrt((e * e).mean()):>8.3f} "
                f"{e.mean():>8.3f} {(a / r).mean():>9.4f}")
    for lo, hi in zip(EDGES[:-1], EDGES[1:]):
        m = (ref_all >= lo) & (ref_all < hi)
        lines.append(row(f"{lo}-{hi}", pred_all[m], ref_all[m]))
    m = (ref_all >= EDGES[0]) & (ref_all < EDGES[-1])
    lines.append(row("all", pred_all[m], ref_all[m]))
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", help="ONNX model to run (or --pred-dir)")
    ap.add_argument("--pred-dir", help="evaluate depth maps saved by --save-dir instead of running a model")
    ap.add_argument("--kitti", default=str(SHARED / "kitti" / "odometry"))
    ap.add_argument("--ids", nargs="*", help="frame ids (default: all in image_2)")
    ap.add_argument("--limit", type=int, default=0, help="evaluate only the first N frames")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--size-multiple", action="store_true",
                    help="pad to the next multiple of size_multiple instead of input_height x input_width")
    ap.add_argument("--save-dir", help="save predicted depth maps (<id>.npy, float32, metres, image size)")
    ap.add_argument("--compare-dir", help="also report the relative depth difference to maps saved there (<id>.npy)")
    ap.add_argument("--out", help="also write the table (and the command) to this file")
    args = ap.parse_args()

    import onnxruntime as ort
    if args.pred_dir:
        sess, meta = None, {"input_height": "384", "input_width": "1248", "dynamic_shape": "true",
                            "name": f"maps from {args.pred_dir}"}
    else:
        so = ort.SessionOptions()
        so.intra_op_num_threads = args.threads
        so.inter_op_num_threads = 1
        sess = ort.InferenceSession(args.model, so, providers=["CPUExecutionProvider"])
        meta = sess.get_modelmeta().custom_metadata_map
    pad = parse_pad(meta)
    H0, W0 = int(meta["input_height"]), int(meta["input_width"])
    mult = int(meta.get("size_multiple", "16"))
    dynamic = meta.get("dynamic_shape") == "true"
    root = Path(args.kitti)
    ids = args.ids or kitti.frame_ids(root)
    if args.limit:
        ids = ids[:args.limit]
    if args.save_dir:
        Path(args.save_dir).mkdir(parents=True, exist_ok=True)
    preds, refs, times, cmp = [], [], [], []
    for i, fid in enumerate(ids):
        L = kitti.read_rgb(root / "image_2" / f"{fid}.png")
        R = kitti.read_rgb(root / "image_3" / f"{fid}.png")
        cal = kitti.read_calib(root / "calib" / f"{fid}.txt")
        fu, b = kitti.focal_baseline(cal)
        h, w = L.shape[1:]
        if args.size_multiple and dynamic:
            H, W = max(kitti.round_up(h, mult), 256), max(kitti.round_up(w, mult), 256)
        else:
            H, W = max(H0, kitti.round_up(h, mult)), max(W0, kitti.round_up(w, mult))
            if not dynamic and (H, W) != (H0, W0):
                raise SystemExit(f"{fid}: image {w}x{h} larger than the fixed model input {W0}x{H0}")
        Lp = kitti.pad_top_right(L, H, W, pad)[None]
        Rp = kitti.pad_top_right(R, H, W, pad)[None]
        t0 = time.time()
        if sess is None:
            depth = np.load(Path(args.pred_dir) / f"{fid}.npy")
        else:
            depth, = sess.run(["depth"], {"left": Lp, "right": Rp, "fb": np.array([fu * b], np.float32)})
            depth = np.ascontiguousarray(kitti.crop_top_right(depth[0], h, w))
        times.append(time.time() - t0)
        if args.save_dir:
            np.save(Path(args.save_dir) / f"{fid}.npy", depth.astype(np.float32))
        if args.compare_dir:
            other = np.load(Path(args.compare_dir) / f"{fid}.npy")
            cmp.append(np.abs(depth.astype(np.float64) - other) / np.maximum(other, 1e-6))
        lid = kitti.lidar_depth_map(kitti.read_velodyne(root / "velodyne" / f"{fid}.bin"), cal, h, w)
        m = (lid > 0) & (depth > 0)
        preds.append(depth[m].astype(np.float64))
        refs.append(lid[m].astype(np.float64))
        print(f"[{i + 1}/{len(ids)}] {fid} {w}x{h} pad->{W}x{H} {times[-1]:.1f}s px {m.sum()}", file=sys.stderr, flush=True)
    t = table(np.concatenate(preds), np.concatenate(refs))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    head = (f"model {args.model or args.pred_dir} ({meta.get('name')}), {len(ids)} frames of {root}, ORT {ort.__version__}, "
            f"{args.threads} threads\nerrors in metres (bias = pred - LiDAR, mean_rel = mean |err|/LiDAR); "
            f"LiDAR bins by LiDAR depth\nrun time per frame: median {np.median(times):.2f}s; peak RSS {rss:.0f} MiB\n")
    if cmp:
        c = np.concatenate([x.reshape(-1) for x in cmp])
        head += (f"relative depth difference to {args.compare_dir} (all pixels): median {np.median(c):.3g}, "
                 f"p99 {np.quantile(c, 0.99):.3g}, max {c.max():.3g}\n")
    print(head + t)
    if args.out:
        cmd = "python " + " ".join(sys.argv)
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(f"# command: {cmd}\n" + head + t + "\n")


if __name__ == "__main__":
    main()
