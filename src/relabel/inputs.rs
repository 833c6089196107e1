//! A frame's inputs: the stereo pair, its calibration, the full scan (the
//! reference of the statistics, and the source of simulated beams) and the
//! sparse LiDAR that GDC uses as landmarks.

use std::path::PathBuf;
use std::time::Instant;

use super::failures::{FrameFailure, Stage};
use super::sequence::SequenceSource;
use crate::camera::Calibration;
use crate::error::Error;
use crate::kitti::{read_object_calib, read_scan, Dataset};
use crate::lidar::{BeamFilter, Scan};
use crate::rgb::RgbImage;
use crate::sweep::Sweep;

/// Where the landmarks come from.
#[derive(Clone, Debug, PartialEq)]
pub enum LidarSource {
    /// Simulated from the frame's full scan (`--beams`): it must exist.
    Beams(BeamFilter),
    /// The user's own sparse scans, `DIR/ID.bin` (`--lidar-dir`).
    Dir(PathBuf),
    /// No landmarks: the stereo depth is not corrected (`--no-lidar`).
    None,
}

impl LidarSource {
    /// How the source is named in the job's settings and statistics.
    pub fn describe(&self) -> String {
        match self {
            LidarSource::Beams(b) => {
                let bands: Vec<String> = b
                    .intervals
                    .iter()
                    .map(|(lo, hi)| format!("{lo}:{hi}"))
                    .collect();
                format!("beams {}", bands.join(","))
            }
            LidarSource::Dir(d) => format!("dir {}", d.display()),
            LidarSource::None => "none".into(),
        }
    }
}

/// A frame's LiDAR as read, carried unchanged to the GDC stage.
pub struct FrameLidar {
    /// The full scan, when the dataset has one for the frame.
    pub full: Option<Scan>,
    /// The landmarks' scan (`None` with `LidarSource::None`).
    pub sparse: Option<Scan>,
    /// The frame's other sweeps (an odometry sequence's neighbours).
    pub sweeps: Vec<Sweep>,
}

/// A frame read from disk.
pub struct Loaded {
    pub id: String,
    pub calib: Calibration,
    pub left: RgbImage,
    pub right: RgbImage,
    pub lidar: FrameLidar,
    pub read_ms: f64,
}

/// Reads frame `id`. A missing full scan is no error (test splits have
/// none: the frame then has no statistics) unless beams are to be
/// simulated from it. In an odometry sequence the calibration is the
/// sequence's and the frame's neighbouring sweeps come with it.
pub(crate) fn load(
    dataset: &Dataset,
    sequence: Option<&SequenceSource>,
    id: &str,
    lidar: &LidarSource,
) -> Result<Loaded, FrameFailure> {
    let t0 = Instant::now();
    let fail = |stage, e| FrameFailure::new(id, stage, e);
    let paths = dataset.frame(id);
    let calib = match sequence {
        Some(s) => s.calib().clone(),
        None => read_object_calib(&paths.calib).map_err(|e| fail(Stage::Calibration, e))?,
    };
    let left = RgbImage::read(&paths.left).map_err(|e| fail(Stage::Image, e))?;
    let right = RgbImage::read(&paths.right).map_err(|e| fail(Stage::Image, e))?;
    crate::rgb::check_pair(&left, &right).map_err(|e| fail(Stage::Image, e))?;
    let full = if paths.velodyne.is_file() {
        Some(read_scan(&paths.velodyne).map_err(|e| fail(Stage::Lidar, e))?)
    } else {
        None
    };
    let sparse = match lidar {
        LidarSource::Beams(beams) => match &full {
            Some(scan) => Some(beams.apply(scan)),
            None => {
                return Err(fail(
                    Stage::Lidar,
                    Error::invalid(
                        paths.velodyne.display().to_string(),
                        "missing: --beams simulates the sparse LiDAR from the full scan",
                    ),
                ))
            }
        },
        LidarSource::Dir(dir) => {
            let p = dir.join(format!("{id}.bin"));
            Some(read_scan(&p).map_err(|e| fail(Stage::Lidar, e))?)
        }
        LidarSource::None => None,
    };
    let sweeps = match sequence {
        Some(s) => s.sweeps(id, lidar).map_err(|e| fail(Stage::Lidar, e))?,
        None => Vec::new(),
    };
    Ok(Loaded {
        id: id.to_string(),
        calib,
        left,
        right,
        lidar: FrameLidar {
            full,
            sparse,
            sweeps,
        },
        read_ms: t0.elapsed().as_secs_f64() * 1e3,
    })
}
