"""examples/relabel_kitti.py against a live server, on the committed frame."""

import subprocess
import sys
from pathlib import Path

import numpy as np

from conftest import FRAME_ID, KITTI

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "relabel_kitti.py"


def test_the_example_relabels_a_folder(server, tmp_path):
    out = tmp_path / "pl"
    r = subprocess.run(
        [sys.executable, str(EXAMPLE), "--server", server.grpc, "--kitti", str(KITTI), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "1 frames ->" in r.stdout
    assert "1/1" in r.stderr  # the progress bar
    depth = np.load(out / "depth" / f"{FRAME_ID}.npy")
    assert depth.shape == (370, 1226) and depth.dtype == np.float32
    cloud = np.fromfile(out / "velodyne" / f"{FRAME_ID}.bin", dtype="<f4").reshape(-1, 4)
    assert len(cloud) > 10_000
    assert (cloud[:, 0] >= 0).all() and (cloud[:, 2] < 1.0).all() and (cloud[:, 3] == 1.0).all()
