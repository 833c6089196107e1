"""Inputs and measures for ONNX parity checks (no torch needed): a real KITTI
pair or a random one at a given size, a CPU ONNX Runtime session, and the
relative error between two depth maps."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import kitti


def kitti_sample(root: Path, fid: str, H: int, W: int):
    """A real KITTI pair cut/padded to H x W (bottom-left crop, pad top/right)."""
    L = kitti.read_rgb(root / "image_2" / f"{fid}.png")
    R = kitti.read_rgb(root / "image_3" / f"{fid}.png")
    fu, b = kitti.focal_baseline(kitti.read_calib(root / "calib" / f"{fid}.txt"))
    h, w = L.shape[1:]
    L, R = L[:, max(0, h - H):, :W], R[:, max(0, h - H):, :W]
    L = kitti.pad_top_right(L, H, W)
    R = kitti.pad_top_right(R, H, W)
    return L[None], R[None], np.array([fu * b], np.float32)


def random_sample(H, W, seed=0):
    rng = np.random.default_rng(seed)
    L = rng.integers(0, 256, (1, 3, H, W), dtype=np.uint8)
    R = np.roll(L, -8, axis=3)
    return L, R, np.array([380.0], np.float32)


def ort_session(path, threads=2):
    import onnxruntime as ort
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def rel_err(a, b):
    return np.abs(a.astype(np.float64) - b) / np.maximum(np.abs(b.astype(np.float64)), 1e-12)
