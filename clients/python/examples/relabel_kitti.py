#!/usr/bin/env python3
"""Relabel a KITTI-layout folder through a plpp server, from Python.

    python relabel_kitti.py --server 127.0.0.1:50051 --kitti KITTI/object/training --out PL

Per frame: the depth after GDC with 4 beams simulated from the frame's scan
(depth/ID.npy, float32 metres) and the pseudo-LiDAR cloud a detector reads
(velodyne/ID.bin: float32 x, y, z, 1.0 in the LiDAR frame, points ahead of
the car and under 1 m high, the Pseudo-LiDAR convention that `plpp relabel`
follows). `plpp relabel --server` does the same with resuming, shards and
a summary; this shows the client. Needs `pip install ./clients/python[examples]`.
"""

import argparse
from pathlib import Path

import numpy as np
from tqdm import tqdm

from plpp_client import Client, Frame, kitti_ids

ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
ap.add_argument("--server", default="127.0.0.1:50051")
ap.add_argument("--kitti", required=True, help="folder with image_2/, image_3/, calib/, velodyne/")
ap.add_argument("--out", required=True)
ap.add_argument("--token", help="bearer token (the server's --auth-token-file)")
ap.add_argument("--window", type=int, help="frames in flight (default: the server's stream window)")
args = ap.parse_args()
out = Path(args.out)
(out / "depth").mkdir(parents=True, exist_ok=True)
(out / "velodyne").mkdir(exist_ok=True)

# The relabel itself: every frame over one stream, results in order.
ids = kitti_ids(args.kitti)
with Client(args.server, token=args.token) as client:
    frames = (Frame.from_kitti(args.kitti, i) for i in ids)
    for r in tqdm(client.stream(frames, window=args.window, simulate_beams=4, cloud=True, depth=False), total=len(ids)):
        np.save(out / "depth" / f"{r.tag}.npy", r.best_depth)
        keep = (r.cloud[:, 0] >= 0) & (r.cloud[:, 2] < 1.0)
        xyzr = np.hstack([r.cloud[keep], np.ones((keep.sum(), 1), np.float32)])
        xyzr.astype("<f4").tofile(out / "velodyne" / f"{r.tag}.bin")
print(f"{len(ids)} frames -> {out}")
