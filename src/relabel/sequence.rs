//! A KITTI odometry sequence folder as a relabel dataset (`image_2/`,
//! `image_3/`, `velodyne/`, `calib.txt`, `poses.txt`, `times.txt`, frames
//! named by their number): one calibration for every frame, and each
//! frame's neighbouring sweeps, past and future, moved in with the poses.
//! A frame's sweeps are read from the sequence's scans, not from other
//! frames' outputs, so a shard gets its frames' neighbours whichever shard
//! relabels them.

use std::path::Path;

use super::inputs::LidarSource;
use crate::camera::Calibration;
use crate::error::{Error, Result};
use crate::kitti::parse_odometry_calib;
use crate::kitti_sequence::Sequence;
use crate::sweep::Sweep;

/// An odometry sequence's poses and calibration.
pub(crate) struct SequenceSource {
    sequence: Sequence,
    calib: Calibration,
    /// Frames on each side whose sweeps a frame uses (0: none).
    window: usize,
}

impl SequenceSource {
    /// The sequence at `root` when it is one (it has `poses.txt` and
    /// `calib.txt`); `None` for the object layout (`calib/ID.txt`).
    pub(crate) fn open(root: &Path, window: usize) -> Result<Option<SequenceSource>> {
        if !(root.join("poses.txt").is_file() && root.join("calib.txt").is_file()) {
            return Ok(None);
        }
        let sequence = Sequence::open(root)?;
        let path = root.join("calib.txt");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let calib = parse_odometry_calib(&path.display().to_string(), &text)?;
        Ok(Some(SequenceSource {
            sequence,
            calib,
            window,
        }))
    }

    pub(crate) fn calib(&self) -> &Calibration {
        &self.calib
    }

    /// What `relabel.json` records of the source.
    pub(crate) fn describe(&self) -> String {
        format!(
            "odometry sequence, {} poses, window {}",
            self.sequence.poses.len(),
            self.window
        )
    }

    /// Frame `id`'s other sweeps as `lidar` gives its landmarks: the
    /// sequence's scans with the simulated beams, or the caller's own
    /// sparse scans; none without LiDAR.
    pub(crate) fn sweeps(&self, id: &str, lidar: &LidarSource) -> Result<Vec<Sweep>> {
        let i: usize = id.parse().map_err(|_| {
            Error::invalid(
                "frame",
                format!("{id:?}: a sequence's frames are named by their number (000123)"),
            )
        })?;
        if self.window == 0 {
            return Ok(Vec::new());
        }
        match lidar {
            LidarSource::Beams(b) => self.sequence.sweeps_around(i, self.window, Some(b)),
            LidarSource::Dir(dir) => self.sequence.sweeps_in(dir, i, self.window, None),
            LidarSource::None => Ok(Vec::new()),
        }
    }
}
