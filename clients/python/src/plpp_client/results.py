"""Typed results: numpy arrays for the depth maps and the cloud, dataclasses
for the per-range statistics, timings and model description."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from ._proto import plpp_pb2 as pb
from .errors import PlppError

import grpc


def _num(x: float) -> Optional[float]:
    # The server sends NaN for a statistic of an empty bin.
    return None if math.isnan(x) else x


@dataclass(frozen=True)
class Bin:
    """Errors of one range bin [lo, hi) in metres (predicted minus
    reference for `bias`); None where the bin had no pixels."""

    lo: float
    hi: float
    count: int
    mae: Optional[float]
    median: Optional[float]
    rmse: Optional[float]
    bias: Optional[float]
    rel: Optional[float]

    @classmethod
    def _from(cls, b) -> "Bin":
        return cls(
            lo=b.lo,
            hi=b.hi,
            count=int(b.count),
            mae=_num(b.mae),
            median=_num(b.median),
            rmse=_num(b.rmse),
            bias=_num(b.bias),
            rel=_num(b.rel),
        )

    @property
    def label(self) -> str:
        """"0-10", "10-20", ... as the server's metrics name the bins."""
        return f"{self.lo:g}-{self.hi:g}"


@dataclass(frozen=True)
class RangeStats:
    """Per-range bins (10 m wide by default) and all pixels pooled."""

    bins: Tuple[Bin, ...]
    all: Bin

    @classmethod
    def _from(cls, r) -> "RangeStats":
        return cls(bins=tuple(Bin._from(b) for b in r.bins), all=Bin._from(r.all))

    def by_range(self) -> Dict[str, Bin]:
        return {b.label: b for b in self.bins}


@dataclass(frozen=True)
class Statistics:
    """Which statistics the server computed depends on the inputs: stereo vs
    LiDAR with a LiDAR scan, the hold-out pair with `holdout_fraction`, the
    ground-truth pair with `ground_truth`."""

    stereo_vs_lidar: Optional[RangeStats] = None
    stereo_vs_holdout: Optional[RangeStats] = None
    corrected_vs_holdout: Optional[RangeStats] = None
    stereo_vs_ground_truth: Optional[RangeStats] = None
    corrected_vs_ground_truth: Optional[RangeStats] = None

    @classmethod
    def _from(cls, s) -> "Statistics":
        return cls(
            **{f.name: RangeStats._from(getattr(s, f.name)) if s.HasField(f.name) else None for f in fields(cls)}
        )


@dataclass(frozen=True)
class SelfCheckBin:
    """The self-check of one range bin [lo, hi) m, by the held-out points'
    LiDAR depth: the median absolute error of the stereo and of the
    correction that did not see those points, the relative `change`
    (negative: a gain) with its 90% interval, and the share of the bin's
    stereo pixels inside the landmarks' elevation band, and `pixel_change`
    (change * band_share: spread over the bin's pixels, the ones outside the
    band counted as unchanged; it ranks better than `change`). None below
    20 points (band_share: below 100 pixels). `harm`: the whole interval is
    above zero."""

    lo: float
    hi: float
    points: int
    stereo_median: Optional[float]
    corrected_median: Optional[float]
    change: Optional[float]
    change_low: Optional[float]
    change_high: Optional[float]
    band_share: Optional[float]
    pixel_change: Optional[float]
    harm: bool

    @classmethod
    def _from(cls, b) -> "SelfCheckBin":
        return cls(
            lo=b.lo,
            hi=b.hi,
            points=int(b.points),
            harm=bool(b.harm),
            **{
                f: _num(getattr(b, f))
                for f in (
                    "stereo_median",
                    "corrected_median",
                    "change",
                    "change_low",
                    "change_high",
                    "band_share",
                    "pixel_change",
                )
            },
        )

    @property
    def label(self) -> str:
        return f"{self.lo:g}-{self.hi:g}"


@dataclass(frozen=True)
class SelfCheck:
    """The correction's estimate of its own error, without ground truth:
    GDC run again with some landmarks held out (`hold_out`: "own_sweep" or
    "column_blocks") and scored at them. Advisory: it ranks ranges and
    frames only in part as the truth does, and its gains are optimistic."""

    hold_out: str
    bins: Tuple[SelfCheckBin, ...]

    @classmethod
    def _from(cls, c) -> "SelfCheck":
        return cls(hold_out=c.hold_out, bins=tuple(SelfCheckBin._from(b) for b in c.bins))

    def by_range(self) -> Dict[str, SelfCheckBin]:
        return {b.label: b for b in self.bins}

    @property
    def harmed(self) -> List[str]:
        """The ranges where the held-out points say the correction did harm."""
        return [b.label for b in self.bins if b.harm]


@dataclass(frozen=True)
class Timings:
    """Server-side time per stage (ms) and the model batch the request ran in."""

    decode_ms: float = 0.0
    queue_ms: float = 0.0
    model_ms: float = 0.0
    gdc_ms: float = 0.0
    encode_ms: float = 0.0
    total_ms: float = 0.0
    batch_size: int = 0
    self_check_ms: float = 0.0

    @classmethod
    def _from(cls, t) -> "Timings":
        return cls(**{f.name: getattr(t, f.name) for f in fields(cls)})


@dataclass(frozen=True)
class ModelInfo:
    """GetModelInfo: the model, the runtime that runs it, batching and limits."""

    name: str
    version: str
    kind: str
    input_height: int
    input_width: int
    size_multiple: int
    dynamic_shape: bool
    depth_min: float
    depth_max: float
    weights: str
    license: str
    max_batch_size: int
    max_queue_delay_ms: int
    queue_capacity: int
    gdc_workers: int
    stream_window: int
    max_message_bytes: int
    backend: str
    device: str
    precision: str
    gdc_queue_capacity: int
    model_file: str
    backend_reason: str

    @classmethod
    def _from(cls, m) -> "ModelInfo":
        return cls(**{f.name: getattr(m, f.name) for f in fields(cls)})


def depth_array(d, what: str) -> Optional[np.ndarray]:
    """A response DepthMap (FLOAT32, as the client asks) as an (H, W) float32 array."""
    if d is None or not d.data:
        return None
    if d.format != pb.DEPTH_FORMAT_FLOAT32:
        raise PlppError(grpc.StatusCode.INTERNAL, f"{what}: expected a float32 map, got format {d.format}", what)
    a = np.frombuffer(d.data, dtype="<f4")
    if a.size != d.width * d.height:
        raise PlppError(
            grpc.StatusCode.INTERNAL, f"{what}: {a.size} values for {d.width}x{d.height}", what
        )
    return a.reshape(d.height, d.width).astype(np.float32, copy=False)


def cloud_arrays(p) -> Tuple[Optional[np.ndarray], Optional[np.ndarray], str]:
    """A PointCloud as (N, 3) float32 xyz, (N, 3) uint8 rgb (or None), frame."""
    if p is None or p.count == 0 and not p.xyz:
        return None, None, ""
    frame = "camera" if p.frame == pb.CLOUD_FRAME_CAMERA else "lidar"
    xyz = np.frombuffer(p.xyz, dtype="<f4")
    if xyz.size != 3 * p.count:
        raise PlppError(grpc.StatusCode.INTERNAL, f"points: {xyz.size} floats for {p.count} points", "points")
    rgb = None
    if p.rgb:
        rgb = np.frombuffer(p.rgb, dtype=np.uint8).reshape(p.count, 3)
    return xyz.reshape(p.count, 3), rgb, frame


def _diagnostics(text: str) -> Optional[dict]:
    return json.loads(text) if text else None


@dataclass
class CorrectResult:
    """The answer to `Client.correct`: the GDC-corrected depth (H, W) float32
    metres, the cloud (N, 3) float32 when asked for, statistics, timings."""

    request_id: str
    corrected_depth: Optional[np.ndarray]
    cloud: Optional[np.ndarray]
    cloud_rgb: Optional[np.ndarray]
    cloud_frame: str
    stats: Statistics
    timings: Timings
    warnings: List[str]
    gdc_diagnostics: Optional[dict]
    # with GDC, landmarks and the self_check option (the default)
    self_check: Optional[SelfCheck]

    @classmethod
    def _from(cls, r) -> "CorrectResult":
        cloud, rgb, frame = cloud_arrays(r.points if r.HasField("points") else None)
        return cls(
            request_id=r.request_id,
            corrected_depth=depth_array(r.corrected_depth if r.HasField("corrected_depth") else None, "corrected_depth"),
            cloud=cloud,
            cloud_rgb=rgb,
            cloud_frame=frame,
            stats=Statistics._from(r.stats),
            timings=Timings._from(r.timings),
            warnings=list(r.warnings),
            gdc_diagnostics=_diagnostics(r.gdc_diagnostics_json),
            self_check=SelfCheck._from(r.self_check) if r.HasField("self_check") else None,
        )


@dataclass
class EstimateResult(CorrectResult):
    """The answer to `Client.estimate` (and each item of `Client.stream`):
    the stereo depth and, when GDC ran, the corrected depth, both (H, W)
    float32 metres; the cloud (N, 3) float32 (x, y, z in `cloud_frame`) and
    its colours (N, 3) uint8 when asked for; statistics; timings."""

    depth: Optional[np.ndarray] = None
    model_name: str = ""
    model_version: str = ""
    # Client.stream: the frame's `tag` (e.g. its id).
    tag: Any = None

    @classmethod
    def _from(cls, r) -> "EstimateResult":
        base = CorrectResult._from(r)
        return cls(
            **{f.name: getattr(base, f.name) for f in fields(CorrectResult)},
            depth=depth_array(r.depth if r.HasField("depth") else None, "depth"),
            model_name=r.model_name,
            model_version=r.model_version,
        )

    @property
    def best_depth(self) -> Optional[np.ndarray]:
        """The corrected depth when GDC ran, else the stereo depth."""
        return self.corrected_depth if self.corrected_depth is not None else self.depth
