#!/usr/bin/env python3
"""Pack what SDN fine-tuning needs into small folders for a machine without network.

`model/train_sdn.py` reads a KITTI folder (stereo pairs, 64-beam scans,
calibration) and the PSMNet KITTI 2015 checkpoint. A GPU machine that
cannot fetch anything and takes files in limited transfers needs the same
data, smaller. This writes, under --out:

  part-1/, part-2/, ...    each at most --part-mb MB (files are never split):
    image_2/ image_3/ calib/   the frames, PNG and calibration copied unchanged
    depth/<id>.npz             the scan projected into the left image
                               (kitti.lidar_depth_map, nearest point wins),
                               stored losslessly as the pixels that have a
                               point: v, u (uint16), z (float32), shape
    weights/psmnet_pretrained_model_KITTI2015.tar (in part-1)
  pack.json                train and held-out ids, crop, sizes, sha256 of
                           every file (also in each part)

Training frames are stored whole (train_sdn.py takes random crops);
held-out frames only as the bottom-centre --crop that train_sdn.py
validates on, so the validation figures are the same as from the full
folder. `model/gpu/sdn.sh` merges the parts and trains.

  python model/pack_training.py --out /tmp/sdn_pack
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plpp_models import kitti, weights  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"


def depth_points(dm: np.ndarray) -> dict:
    v, u = np.nonzero(dm)
    return {"v": v.astype(np.uint16), "u": u.astype(np.uint16), "z": dm[v, u].astype(np.float32),
            "shape": np.array(dm.shape, np.int64)}


def frame_files(root: Path, fid: str, crop, tmp: Path) -> list[tuple[str, Path]]:
    """(relative path in the pack, file to copy) for one frame."""
    cal = kitti.read_calib(root / "calib" / f"{fid}.txt")
    L = Image.open(root / "image_2" / f"{fid}.png")
    w, h = L.size
    dm = kitti.lidar_depth_map(kitti.read_velodyne(root / "velodyne" / f"{fid}.bin"), cal, h, w)
    out = [(f"calib/{fid}.txt", root / "calib" / f"{fid}.txt")]
    if crop is None:
        out += [(f"image_2/{fid}.png", root / "image_2" / f"{fid}.png"),
                (f"image_3/{fid}.png", root / "image_3" / f"{fid}.png")]
    else:
        ch, cw = crop
        y0, x0 = h - ch, (w - cw) // 2          # train_sdn.py's validation crop
        for cam in ("image_2", "image_3"):
            img = Image.open(root / cam / f"{fid}.png").convert("RGB").crop((x0, y0, x0 + cw, y0 + ch))
            p = tmp / cam / f"{fid}.png"
            p.parent.mkdir(parents=True, exist_ok=True)
            img.save(p, optimize=True)
            out.append((f"{cam}/{fid}.png", p))
        dm = dm[y0:y0 + ch, x0:x0 + cw]
    p = tmp / "depth" / f"{fid}.npz"
    p.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(p, **depth_points(dm))
    back = kitti.read_depth_points(p)
    if not np.array_equal(back, dm):
        raise RuntimeError(f"{fid}: packed depth does not round-trip")
    out.append((f"depth/{fid}.npz", p))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kitti", default=str(SHARED / "kitti" / "odometry"))
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--holdout", nargs="*", help="frame ids never trained on (default: ids ending in 08)")
    ap.add_argument("--train", nargs="*", help="training frame ids (default: all the others)")
    ap.add_argument("--crop", default="256x512", help="HxW of the held-out validation crop")
    ap.add_argument("--part-mb", type=float, default=55.0, help="largest part, MB (10^6 bytes)")
    args = ap.parse_args()
    root = Path(args.kitti)
    ids = kitti.frame_ids(root)
    hold = list(args.holdout) if args.holdout is not None else [i for i in ids if i.endswith("08")]
    train = list(args.train) if args.train is not None else [i for i in ids if i not in hold]
    missing = [i for i in hold + train if i not in ids]
    if missing:
        sys.exit(f"not in {root}: {' '.join(missing)}")
    crop = tuple(int(x) for x in args.crop.split("x"))
    if args.out.exists():
        shutil.rmtree(args.out)
    tmp = args.out / ".tmp"
    tmp.mkdir(parents=True)

    ckpt = weights.fetch_psmnet_kitti2015()
    groups = [[("weights/" + ckpt.name, ckpt)]]
    groups += [frame_files(root, fid, None, tmp) for fid in train]
    groups += [frame_files(root, fid, crop, tmp) for fid in hold]

    limit = args.part_mb * 1e6
    parts, size = [[]], 0
    for g in groups:                      # a frame's files stay in one part
        gsize = sum(p.stat().st_size for _, p in g)
        if gsize > limit:
            sys.exit(f"{g[0][0]} alone is {gsize / 1e6:.1f} MB, over --part-mb")
        if size + gsize > limit:
            parts.append([])
            size = 0
        parts[-1] += g
        size += gsize
    files = {}
    for n, part in enumerate(parts, 1):
        for rel, src in part:
            dst = args.out / f"part-{n}" / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
            files[f"part-{n}/{rel}"] = weights.sha256_file(dst)
    shutil.rmtree(tmp)
    sizes = [sum(f.stat().st_size for f in (args.out / f"part-{n}").rglob("*") if f.is_file())
             for n in range(1, len(parts) + 1)]
    manifest = {"source": str(root), "train": train, "holdout": hold, "crop": args.crop,
                "part_bytes": sizes, "files": files}
    text = json.dumps(manifest, indent=1) + "\n"
    (args.out / "pack.json").write_text(text)
    for n in range(1, len(parts) + 1):     # each part says what the whole pack holds
        (args.out / f"part-{n}" / "pack.json").write_text(text)
    print(f"{len(train)} training frames, {len(hold)} held out; "
          + ", ".join(f"part-{n} {s / 1e6:.1f} MB" for n, s in enumerate(sizes, 1)))


if __name__ == "__main__":
    main()
