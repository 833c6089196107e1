#!/usr/bin/env python3
"""Fine-tune SDN (model/plpp_models/sdn.py) on KITTI stereo + LiDAR depth targets.

Data: a KITTI object-layout folder (image_2/, image_3/, velodyne/, calib/).
Targets: the LiDAR scan projected into the left image (nearest wins; see
plpp_models/kitti.py), depth in (0, --max-depth]. Random crops --crop (HxW),
batch --batch, smooth-L1 on depth over the three hourglass outputs with
weights 0.5/0.7/1.0, Adam. Initialised from the PSMNet KITTI 2015 weights
(or --resume). By default the 2D feature extractor is frozen with its batch
norms in eval mode (--train-features to train it too). CPU or CUDA.

Held-out frames (--holdout, default: ids ending in "08") are never trained
on; every --val-every steps and at the end the median / mean absolute depth
error on their bottom-centre crops is printed.

--time-budget S stops after S seconds of training (the cosine schedule then
follows the larger of the step and the time fraction), for a machine lent
for a fixed time. The folder may be one written by model/pack_training.py
(depth/<id>.npz instead of velodyne/). --weights-out also writes the model's
weights alone (no optimiser state: a third of the checkpoint's size).

  python model/train_sdn.py --kitti ../shared/kitti/odometry --steps 200 --out /tmp/sdn_ckpt
  python model/export.py --kind sdn --checkpoint /tmp/sdn_ckpt/sdn_last.pt --out /tmp/sdn.onnx
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plpp_models import kitti, psmnet, sdn, weights  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"
MEAN = np.array(psmnet.IMAGENET_MEAN, np.float32).reshape(3, 1, 1)
STD = np.array(psmnet.IMAGENET_STD, np.float32).reshape(3, 1, 1)


class Frames:
    def __init__(self, root: Path, ids, max_depth: float):
        self.items = []
        for fid in ids:
            L = kitti.read_rgb(root / "image_2" / f"{fid}.png")
            R = kitti.read_rgb(root / "image_3" / f"{fid}.png")
            cal = kitti.read_calib(root / "calib" / f"{fid}.txt")
            fu, b = kitti.focal_baseline(cal)
            h, w = L.shape[1:]
            packed = root / "depth" / f"{fid}.npz"        # model/pack_training.py
            if packed.exists():
                z = kitti.read_depth_points(packed)
                if z.shape != (h, w):
                    raise ValueError(f"{packed}: depth {z.shape} for a {h}x{w} image")
            else:
                z = kitti.lidar_depth_map(kitti.read_velodyne(root / "velodyne" / f"{fid}.bin"), cal, h, w)
            z[z > max_depth] = 0
            self.items.append((fid, ((L / 255.0 - MEAN) / STD).astype(np.float32),
                               ((R / 255.0 - MEAN) / STD).astype(np.float32), z, fu * b))

    def crop(self, i, ch, cw, rng=None):
        fid, L, R, z, fb = self.items[i]
        h, w = z.shape
        if rng is None:                      # bottom-centre crop (validation)
            y0, x0 = h - ch, (w - cw) // 2
        else:
            y0, x0 = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
        return (L[:, y0:y0 + ch, x0:x0 + cw], R[:, y0:y0 + ch, x0:x0 + cw], z[y0:y0 + ch, x0:x0 + cw], fb)


def batch(frames, idx, ch, cw, rng, device):
    parts = [frames.crop(i, ch, cw, rng) for i in idx]
    L = torch.from_numpy(np.stack([p[0] for p in parts])).to(device)
    R = torch.from_numpy(np.stack([p[1] for p in parts])).to(device)
    z = torch.from_numpy(np.stack([p[2] for p in parts])).to(device)
    fb = torch.tensor([p[3] for p in parts], dtype=torch.float32, device=device)
    return L, R, z, fb


def validate(model, frames, ch, cw, device):
    model.eval()
    errs = []
    with torch.no_grad():
        for i in range(len(frames.items)):
            L, R, z, fb = batch(frames, [i], ch, cw, None, device)
            pred = model(L, R, fb)
            m = z > 0
            errs.append((pred[m] - z[m]).abs().cpu().numpy())
    e = np.concatenate(errs)
    return float(np.median(e)), float(e.mean()), int(e.size)


def set_train_mode(model, train_features):
    model.train()
    if not train_features:
        model.psm.feature_extraction.eval()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kitti", default=str(SHARED / "kitti" / "odometry"))
    ap.add_argument("--holdout", nargs="*", help="frame ids never trained on (default: ids ending in 08)")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--crop", default="256x512")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--lr-schedule", choices=["constant", "cosine"], default="constant",
                    help="cosine: from --lr down to --lr-min over this run's --steps")
    ap.add_argument("--lr-min", type=float, default=5e-5)
    ap.add_argument("--max-depth", type=float, default=80.0)
    ap.add_argument("--train-features", action="store_true")
    ap.add_argument("--val-every", type=int, default=50)
    ap.add_argument("--save-every", type=int, default=50)
    ap.add_argument("--out", default="sdn_ckpt")
    ap.add_argument("--resume")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-budget", type=float, help="stop after this many seconds of training")
    ap.add_argument("--weights-out", help="also save the model's state_dict alone here at the end")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    ch, cw = (int(x) for x in args.crop.split("x"))
    root = Path(args.kitti)
    ids = kitti.frame_ids(root)
    hold = set(args.holdout) if args.holdout is not None else {i for i in ids if i.endswith("08")}
    train_ids = [i for i in ids if i not in hold]
    val_ids = [i for i in ids if i in hold]
    print(f"train {len(train_ids)} frames, held out {len(val_ids)}: {' '.join(val_ids)}", flush=True)
    tr, va = Frames(root, train_ids, args.max_depth), Frames(root, val_ids, args.max_depth)

    model = sdn.SDN()
    step0 = 0
    if args.resume:
        ck = torch.load(args.resume, map_location="cpu", weights_only=False)
        model.load_state_dict(ck["model"], strict=True)
        step0 = ck.get("step", 0)
    else:
        weights.load_psmnet(model.psm)
    model.to(device)
    if not args.train_features:
        for p in model.psm.feature_extraction.parameters():
            p.requires_grad_(False)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=args.lr, betas=(0.9, 0.999))
    if args.resume and "opt" in ck:
        opt.load_state_dict(ck["opt"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = open(out / "log.jsonl", "a")

    def save(step, name):
        torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "step": step, "args": vars(args),
                    "holdout": val_ids}, out / name)

    if not args.resume:
        med, mean, n = validate(model, va, ch, cw, device)
        print(f"step {step0}: held-out median abs err {med:.3f} m, mean {mean:.3f} m ({n} px)", flush=True)
        log.write(json.dumps({"step": step0, "val_median": med, "val_mean": mean}) + "\n")
    set_train_mode(model, args.train_features)
    t0 = time.time()
    last = step0
    for step in range(step0 + 1, step0 + args.steps + 1):
        elapsed = time.time() - t0
        if args.time_budget is not None and elapsed >= args.time_budget:
            print(f"time budget of {args.time_budget:.0f} s reached after {step - 1 - step0} steps", flush=True)
            break
        last = step
        if args.lr_schedule == "cosine":
            frac = (step - step0 - 1) / max(args.steps - 1, 1)
            if args.time_budget is not None:
                frac = min(1.0, max(frac, elapsed / args.time_budget))
            lr = args.lr_min + 0.5 * (args.lr - args.lr_min) * (1.0 + math.cos(math.pi * frac))
            for g in opt.param_groups:
                g["lr"] = lr
        idx = rng.integers(0, len(tr.items), args.batch)
        L, R, z, fb = batch(tr, idx, ch, cw, rng, device)
        m = z > 0
        o1, o2, o3 = model(L, R, fb)
        loss = (0.5 * F.smooth_l1_loss(o1[m], z[m]) + 0.7 * F.smooth_l1_loss(o2[m], z[m])
                + F.smooth_l1_loss(o3[m], z[m]))
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 10 == 0:
            dt = (time.time() - t0) / (step - step0)
            print(f"step {step} loss {loss.item():.3f} ({dt:.1f} s/step)", flush=True)
            log.write(json.dumps({"step": step, "loss": loss.item(), "s_per_step": dt}) + "\n")
            log.flush()
        if step % args.save_every == 0:
            save(step, "sdn_last.pt")
        if step % args.val_every == 0:
            med, mean, n = validate(model, va, ch, cw, device)
            print(f"step {step}: held-out median abs err {med:.3f} m, mean {mean:.3f} m ({n} px)", flush=True)
            log.write(json.dumps({"step": step, "val_median": med, "val_mean": mean}) + "\n")
            set_train_mode(model, args.train_features)
    if last % args.val_every != 0:
        med, mean, n = validate(model, va, ch, cw, device)
        print(f"step {last}: held-out median abs err {med:.3f} m, mean {mean:.3f} m ({n} px)", flush=True)
        log.write(json.dumps({"step": last, "val_median": med, "val_mean": mean}) + "\n")
    log.flush()
    save(last, "sdn_last.pt")
    print(f"saved {out / 'sdn_last.pt'} (step {last})")
    if args.weights_out:
        torch.save({"model": model.state_dict(), "step": last, "holdout": val_ids}, args.weights_out)
        print(f"saved {args.weights_out}")


if __name__ == "__main__":
    main()
