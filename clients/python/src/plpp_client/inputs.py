"""What a caller passes in (paths, bytes, numpy arrays), as request messages."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field as dc_field
from pathlib import Path
from typing import Any, Mapping, Optional, Union

import grpc
import numpy as np

from ._proto import plpp_pb2 as pb
from .errors import PlppError

PathLike = Union[str, "os.PathLike[str]"]
ImageInput = Union[bytes, PathLike, np.ndarray]
CalibInput = Union[str, "os.PathLike[str]", Mapping[str, Any]]
LidarInput = Union[bytes, PathLike, np.ndarray]
DepthInput = Union[bytes, PathLike, np.ndarray]


def _invalid(field: str, message: str) -> PlppError:
    return PlppError(grpc.StatusCode.INVALID_ARGUMENT, f"invalid {field}: {message}", field)


def _read(field: str, path: PathLike) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as e:
        raise _invalid(field, f"cannot read {path}: {e.strerror or e}") from e


def image(field: str, v: ImageInput) -> pb.Image:
    """PNG/JPEG bytes, a path to one, or an (H, W, 3) uint8 RGB array."""
    if isinstance(v, (bytes, bytearray, memoryview)):
        return pb.Image(encoded=bytes(v))
    if isinstance(v, np.ndarray):
        if v.ndim != 3 or v.shape[2] != 3 or v.dtype != np.uint8:
            raise _invalid(field, f"an image array must be (H, W, 3) uint8, got {v.shape} {v.dtype}")
        h, w, _ = v.shape
        return pb.Image(raw=pb.RawImage(width=w, height=h, rgb=np.ascontiguousarray(v).tobytes()))
    if isinstance(v, (str, os.PathLike)):
        return pb.Image(encoded=_read(field, v))
    raise _invalid(field, f"expected bytes, a path or an array, got {type(v).__name__}")


_STRUCTURED = ("fu", "fv", "cu", "cv", "bx", "by", "baseline", "velo_to_rect")


def calibration(field: str, v: CalibInput) -> pb.Calibration:
    """KITTI calibration text, a path to a KITTI calib file, or a mapping
    with fu, fv, cu, cv, bx, by, baseline and velo_to_rect (16 values)."""
    if isinstance(v, Mapping):
        unknown = set(v) - set(_STRUCTURED)
        if unknown:
            raise _invalid(field, f"unknown keys {sorted(unknown)} (expected {', '.join(_STRUCTURED)})")
        vals = dict(v)
        if "velo_to_rect" in vals:
            vals["velo_to_rect"] = [float(x) for x in np.asarray(vals["velo_to_rect"]).ravel()]
        return pb.Calibration(structured=pb.StructuredCalibration(**vals))
    if isinstance(v, str) and ("\n" in v or "P2:" in v):
        return pb.Calibration(kitti_text=v)
    if isinstance(v, (str, os.PathLike)):
        return pb.Calibration(kitti_text=_read(field, v).decode("utf-8", errors="replace"))
    raise _invalid(field, f"expected KITTI text, a path or a mapping, got {type(v).__name__}")


def points(field: str, v: LidarInput) -> bytes:
    """A KITTI scan: .bin bytes, a path to one, or an (N, 4) (x, y, z, r) or
    (N, 3) array in the LiDAR frame (reflectance 0 where not given)."""
    if isinstance(v, (bytes, bytearray, memoryview)):
        return bytes(v)
    if isinstance(v, np.ndarray):
        if v.ndim != 2 or v.shape[1] not in (3, 4):
            raise _invalid(field, f"a point array must be (N, 4) or (N, 3), got {v.shape}")
        a = np.asarray(v, dtype="<f4")
        if a.shape[1] == 3:
            a = np.hstack([a, np.zeros((a.shape[0], 1), dtype="<f4")])
        return np.ascontiguousarray(a).tobytes()
    if isinstance(v, (str, os.PathLike)):
        return _read(field, v)
    raise _invalid(field, f"expected bytes, a path or an array, got {type(v).__name__}")


def depth_map(field: str, v: DepthInput) -> pb.DepthMap:
    """An (H, W) array in metres (sent as float32), or .npy / KITTI PNG16
    bytes or a path to such a file (the server tells them apart)."""
    if isinstance(v, np.ndarray):
        if v.ndim != 2:
            raise _invalid(field, f"a depth array must be (H, W), got {v.shape}")
        h, w = v.shape
        return pb.DepthMap(
            width=w, height=h, format=pb.DEPTH_FORMAT_FLOAT32, data=np.ascontiguousarray(v, dtype="<f4").tobytes()
        )
    if isinstance(v, (bytes, bytearray, memoryview)):
        return pb.DepthMap(data=bytes(v))
    if isinstance(v, (str, os.PathLike)):
        return pb.DepthMap(data=_read(field, v))
    raise _invalid(field, f"expected an array, bytes or a path, got {type(v).__name__}")


@dataclass(frozen=True)
class Sweep:
    """Another sweep of the frame's LiDAR (nuScenes / OpenPCDet convention):
    its points in its own LiDAR frame (KITTI .bin bytes, a path or an (N, 4)
    array), the 4x4 rigid transform from its frame into the frame's LiDAR
    frame, and its time lag in seconds (frame time minus sweep time:
    positive in the past, negative in the future)."""

    points: LidarInput
    transform: Any
    time_lag: float

    def message(self, index: int) -> pb.Sweep:
        field = f"sweeps[{index}]"
        t = np.asarray(self.transform, dtype=np.float64)
        if t.shape not in ((4, 4), (16,)):
            raise _invalid(f"{field}.transform", f"expected a 4x4 matrix, got shape {t.shape}")
        return pb.Sweep(
            points=points(f"{field}.points", self.points),
            transform=[float(x) for x in t.ravel()],
            time_lag=float(self.time_lag),
        )


def sweep_messages(sweeps) -> list:
    """Sweeps as messages, in order."""
    return [s.message(i) for i, s in enumerate(sweeps or ())]


@dataclass(frozen=True)
class Options:
    """Request options (proto `Options`); every method also takes them as
    keyword arguments, e.g. `client.estimate(..., simulate_beams=4, cloud=True)`.

    gdc: run GDC when LiDAR is given (server default: yes); gdc_options: GDC
    settings (a dict or JSON text, plpp::gdc::GdcOptions); simulate_beams:
    keep 2 or 4 beams of a full scan; holdout_fraction/holdout_seed: LiDAR
    pixels kept out of GDC to measure it; depth/corrected_depth: return the
    maps; cloud: return the point cloud, in `cloud_frame` ("lidar" or
    "camera"), with colours (`cloud_colour`), `sparsify_width`, `max_points`,
    `max_depth` (m); self_check: with GDC and landmarks, estimate the
    correction's own error without ground truth (server default: yes;
    see `SelfCheck`)."""

    gdc: Optional[bool] = None
    gdc_options: Union[None, str, Mapping[str, Any]] = None
    simulate_beams: int = 0
    holdout_fraction: float = 0.0
    holdout_seed: int = 0
    depth: bool = True
    corrected_depth: bool = True
    cloud: bool = False
    cloud_frame: str = "lidar"
    cloud_colour: bool = False
    sparsify_width: int = 0
    max_points: int = 0
    max_depth: Optional[float] = None
    self_check: Optional[bool] = None

    def message(self) -> pb.Options:
        if self.cloud_frame not in ("lidar", "camera"):
            raise _invalid("options.outputs.cloud_frame", f"expected lidar or camera, got {self.cloud_frame!r}")
        gdc_json = self.gdc_options
        if gdc_json is not None and not isinstance(gdc_json, str):
            gdc_json = json.dumps(dict(gdc_json))
        out = pb.OutputOptions(
            depth=self.depth,
            corrected_depth=self.corrected_depth,
            points=self.cloud,
            depth_format=pb.DEPTH_FORMAT_FLOAT32,
            cloud_frame=pb.CLOUD_FRAME_CAMERA if self.cloud_frame == "camera" else pb.CLOUD_FRAME_LIDAR,
            cloud_colour=self.cloud_colour,
            sparsify_width=self.sparsify_width,
            max_points=self.max_points,
        )
        if self.max_depth is not None:
            out.max_depth = self.max_depth
        o = pb.Options(
            gdc_json=gdc_json or "",
            simulate_beams=self.simulate_beams,
            holdout_fraction=self.holdout_fraction,
            holdout_seed=self.holdout_seed,
            outputs=out,
        )
        if self.gdc is not None:
            o.gdc = self.gdc
        if self.self_check is not None:
            o.self_check = self.self_check
        return o


@dataclass(frozen=True)
class Frame:
    """One stereo frame: images, calibration, optionally a LiDAR scan and a
    ground-truth scan. Paths are read only when the frame is sent."""

    left: ImageInput
    right: ImageInput
    calib: CalibInput
    lidar: Optional[LidarInput] = None
    ground_truth: Optional[LidarInput] = None
    request_id: str = ""
    # Other sweeps of the LiDAR with their poses (a tuple of Sweep).
    sweeps: tuple = ()
    # Anything the caller wants back with the result (e.g. the frame id).
    tag: Any = dc_field(default=None, compare=False)

    @classmethod
    def from_kitti(cls, folder: PathLike, frame_id: str, lidar: bool = True, **kw) -> "Frame":
        """A frame of a KITTI-layout folder: image_2/ID.png, image_3/ID.png,
        calib/ID.txt and (with `lidar`, when present) velodyne/ID.bin."""
        d = Path(folder)
        scan = d / "velodyne" / f"{frame_id}.bin"
        return cls(
            left=d / "image_2" / f"{frame_id}.png",
            right=d / "image_3" / f"{frame_id}.png",
            calib=d / "calib" / f"{frame_id}.txt",
            lidar=scan if lidar and scan.is_file() else None,
            tag=frame_id,
            **kw,
        )

    def request(self, options: Options) -> pb.EstimateRequest:
        r = pb.EstimateRequest(
            request_id=self.request_id,
            left=image("left", self.left),
            right=image("right", self.right),
            calib=calibration("calib", self.calib),
            options=options.message(),
        )
        if self.lidar is not None:
            r.lidar.points = points("lidar", self.lidar)
        if self.ground_truth is not None:
            r.ground_truth_points = points("ground_truth_points", self.ground_truth)
        r.sweeps.extend(sweep_messages(self.sweeps))
        return r


def kitti_ids(folder: PathLike) -> list:
    """The frame ids of a KITTI-layout folder (image_2/*.png), sorted."""
    return sorted(p.stem for p in (Path(folder) / "image_2").glob("*.png"))
