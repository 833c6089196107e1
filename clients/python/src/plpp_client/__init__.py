"""Python client for the plpp service (Pseudo-LiDAR++ over gRPC).

    from plpp_client import Client
    with Client("127.0.0.1:50051") as c:
        r = c.estimate("left.png", "right.png", "calib.txt", lidar="scan.bin", simulate_beams=4)
        print(r.depth.shape, r.stats.corrected_vs_ground_truth)

See clients/python/README.md.
"""

from .client import DEFAULT_TIMEOUT_S, Client, RetryEvent
from .errors import PlppError
from .inputs import Frame, Options, Sweep, kitti_ids
from .results import (
    Bin,
    CorrectResult,
    EstimateResult,
    ModelInfo,
    RangeStats,
    SelfCheck,
    SelfCheckBin,
    Statistics,
    Timings,
)
from .retry import NO_RETRY, RetryPolicy

__all__ = [
    "Bin",
    "Client",
    "CorrectResult",
    "DEFAULT_TIMEOUT_S",
    "EstimateResult",
    "Frame",
    "ModelInfo",
    "NO_RETRY",
    "Options",
    "PlppError",
    "RangeStats",
    "RetryEvent",
    "RetryPolicy",
    "SelfCheck",
    "SelfCheckBin",
    "Statistics",
    "Sweep",
    "Timings",
    "kitti_ids",
]

__version__ = "0.1.0"
