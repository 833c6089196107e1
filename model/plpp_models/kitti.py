"""KITTI helpers: calibration, images, LiDAR projection, padding convention."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

# Pad value (uint8 RGB) the caller uses for the padded area; see model/README.md.
# It is the ImageNet mean colour rounded: after normalisation inside the graph it
# becomes (0.0056, -0.0050, 0.0084), i.e. almost the zero padding of PSMNet's
# KITTI script.
PAD_RGB = (124, 116, 104)


def read_calib(path) -> dict:
    out = {}
    for line in Path(path).read_text().splitlines():
        if ":" not in line:
            continue
        k, v = line.split(":", 1)
        vals = [float(x) for x in v.split()]
        if not vals:
            continue
        out[k.strip()] = np.array(vals, dtype=np.float64)
    cal = {"P2": out["P2"].reshape(3, 4), "P3": out["P3"].reshape(3, 4)}
    r0 = out.get("R0_rect", np.eye(3).reshape(-1))
    cal["R0_rect"] = r0.reshape(3, 3)
    tr = out.get("Tr_velo_to_cam", out.get("Tr_velo_cam"))
    cal["Tr_velo_to_cam"] = tr.reshape(3, 4) if tr is not None else None
    return cal


def focal_baseline(cal) -> tuple[float, float]:
    P2, P3 = cal["P2"], cal["P3"]
    fu = P2[0, 0]
    baseline = (P3[0, 3] - P2[0, 3]) / (-fu)
    return float(fu), float(baseline)


def read_rgb(path) -> np.ndarray:
    """uint8 [3,H,W] RGB."""
    return np.ascontiguousarray(np.asarray(Image.open(path).convert("RGB")).transpose(2, 0, 1))


def pad_top_right(img: np.ndarray, H: int, W: int, value=PAD_RGB) -> np.ndarray:
    """Pad uint8 [3,h,w] to [3,H,W]: rows added at the top, columns on the right."""
    c, h, w = img.shape
    out = np.empty((c, H, W), dtype=img.dtype)
    out[:] = np.asarray(value, dtype=img.dtype).reshape(c, 1, 1)
    out[:, H - h:, :w] = img
    return out


def crop_top_right(a: np.ndarray, h: int, w: int) -> np.ndarray:
    """Inverse of pad_top_right for [..., H, W] arrays."""
    H = a.shape[-2]
    return a[..., H - h:, :w]


def round_up(x: int, m: int) -> int:
    return (x + m - 1) // m * m


def read_velodyne(path) -> np.ndarray:
    return np.fromfile(str(path), dtype=np.float32).reshape(-1, 4)


def lidar_depth_map(points: np.ndarray, cal: dict, h: int, w: int) -> np.ndarray:
    """Project a velodyne scan into the left image: depth map [h,w], 0 = none.

    points x>0; p_rect = R0_rect Tr_velo_to_cam [x y z 1]; pixel = P2 p_rect,
    u, v = np.round; keep z > 0.1 inside the image; nearest point wins a pixel.
    """
    pts = points[points[:, 0] > 0, :3].astype(np.float64)
    hom = np.concatenate([pts, np.ones((len(pts), 1))], 1)
    cam = cal["R0_rect"] @ (cal["Tr_velo_to_cam"] @ hom.T)          # [3, n]
    cam_h = np.concatenate([cam, np.ones((1, cam.shape[1]))], 0)
    pix = cal["P2"] @ cam_h
    z = pix[2]
    keep = cam[2] > 0.1
    u = np.round(pix[0, keep] / z[keep]).astype(np.int64)
    v = np.round(pix[1, keep] / z[keep]).astype(np.int64)
    d = cam[2, keep]
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    u, v, d = u[inside], v[inside], d[inside]
    order = np.argsort(-d)          # far first, so the nearest is written last
    dm = np.zeros((h, w), dtype=np.float32)
    dm[v[order], u[order]] = d[order]
    return dm


def read_depth_points(path) -> np.ndarray:
    """A depth map stored by model/pack_training.py: the pixels that have a point."""
    with np.load(path) as f:
        dm = np.zeros(tuple(int(x) for x in f["shape"]), dtype=np.float32)
        dm[f["v"].astype(np.int64), f["u"].astype(np.int64)] = f["z"]
    return dm


def frame_ids(root) -> list[str]:
    return sorted(p.stem for p in (Path(root) / "image_2").glob("*.png"))
