//! The GDC evaluation protocol of `../shared/reference/README.md` over a
//! dataset (`plpp eval-gdc`): stereo depth maps from a folder, 4-beam
//! landmarks from each frame's scan, each frame corrected and evaluated
//! by [`crate::correction`], errors pooled over frames per range bin,
//! before and after correction; [`cv`] chooses GDC settings among
//! [`candidates`] by cross-validation over sequences, each frame's
//! sequence from [`frames_csv`].

pub mod candidates;
pub mod cloud_filter;
pub mod cv;
pub mod frames_csv;
pub mod self_check;
pub mod self_check_plot;
pub mod sequences;
pub(crate) mod split;

use std::fmt;
use std::path::Path;

use serde::Serialize;

use crate::correction::sweeps::SweepLandmarks;
use crate::correction::{self, landmarks, OnGdcError, Samples};
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::gdc::{Diagnostics, GdcOptions};
use crate::kitti::{read_object_calib, read_scan, Dataset};
use crate::kitti_sequence::Sequence;
use crate::lidar::BeamFilter;
use crate::stats::{RangeStats, StatsAccumulator};
use crate::sweep::Sweep;
use split::{SplitAccumulator, SplitReport};

/// One frame's figures.
#[derive(Clone, Debug, Serialize)]
pub struct FrameResult {
    pub id: String,
    pub evaluated_pixels: usize,
    /// `None` when GDC did not run (the frame has no landmark).
    pub diagnostics: Option<Diagnostics>,
    /// What the other sweeps added, when the frame had some.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sweeps: Option<SweepLandmarks>,
}

/// Pooled before/after statistics over all frames.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    pub before: RangeStats,
    pub after: RangeStats,
    /// The same pixels inside, above and below the beams' band, and on
    /// moving objects (frames with labels); `None` where a caller pools
    /// samples without their groups.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub split: Option<SplitReport>,
    pub frames: Vec<FrameResult>,
}

/// The depth maps (`.npy`, `.png`) of a folder, sorted by name.
pub fn depth_maps(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut files: Vec<_> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| matches!(crate::depth::extension(p).as_str(), "npy" | "png"))
        .collect();
    files.sort();
    Ok(files)
}

/// One frame prepared for the protocol: its stereo map, landmarks, the
/// full-scan reference and the evaluated pixels.
pub struct EvalFrame {
    pub id: String,
    pub stereo: DepthMap,
    pub calib: crate::camera::Calibration,
    /// The sparse (landmark) LiDAR depth.
    pub sparse: DepthMap,
    /// The full scan's depth: the reference.
    pub full: DepthMap,
    /// The evaluated pixels ([`correction::evaluation_mask`]).
    pub mask: Vec<bool>,
    /// The network's disparity spread (px), when a folder of them is given.
    pub disparity_std: Option<DepthMap>,
    /// The frame's other sweeps, when a sequences folder is given.
    pub sweeps: Vec<Sweep>,
    /// Per evaluated pixel, its group ([`split::groups`]).
    pub groups: Vec<u8>,
    /// Whether the frame had moving-object labels.
    pub labelled: bool,
}

/// Where a frame's other sweeps come from: `sequences/SS/` folders and
/// how many frames on each side to read.
#[derive(Clone, Copy, Debug)]
pub struct SweepSource<'a> {
    pub sequences: &'a Path,
    pub window: usize,
}

impl EvalFrame {
    /// Reads `depth_path` (`<id>.npy` or `.png`), the frame `<id>` of
    /// `dataset` and, with `std_dir`, its disparity spread `<id>.npy` there.
    pub fn load(
        dataset: &Dataset,
        depth_path: &Path,
        std_dir: Option<&Path>,
        beams: &BeamFilter,
        sweeps: Option<SweepSource<'_>>,
    ) -> Result<EvalFrame> {
        let id = depth_path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_string();
        let f = dataset.frame(&id);
        let stereo = DepthMap::read(depth_path)?;
        let calib = read_object_calib(&f.calib)?;
        let scan = read_scan(&f.velodyne)?;
        let size = (stereo.width, stereo.height);
        let full = landmarks::project(&scan, &calib, size);
        let sparse = landmarks::landmarks(&scan, Some(beams), &calib, size);
        let mask = correction::evaluation_mask(&stereo, Some(&sparse), &full);
        let labels_path = dataset.root.join("labels").join(format!("{id}.label"));
        let moving = split::moving_pixels(&labels_path, &scan, &calib, size)?;
        let groups = split::groups(&mask, &full, &calib, beams, moving.as_deref());
        let sweeps = match sweeps {
            Some(src) => {
                let csv = std::fs::read_to_string(dataset.root.join("frames.csv")).ok();
                let (seq, frame) = frames_csv::sequence_frame(&id, csv.as_deref())?;
                Sequence::open(&src.sequences.join(&seq))?.sweeps_around(
                    frame,
                    src.window,
                    Some(beams),
                )?
            }
            None => Vec::new(),
        };
        let disparity_std = match std_dir {
            Some(dir) => {
                let m = DepthMap::read(&dir.join(format!("{id}.npy")))?;
                m.expect_size_of(&stereo, "std-dir", &format!("{id}: spread map"))?;
                Some(m)
            }
            None => None,
        };
        Ok(EvalFrame {
            id,
            stereo,
            calib,
            sparse,
            full,
            mask,
            disparity_std,
            sweeps,
            groups,
            labelled: moving.is_some(),
        })
    }

    /// The frame's maps, as every front end passes them to
    /// [`correction::correct_frame`].
    pub fn maps(&self) -> correction::FrameMaps<'_> {
        correction::FrameMaps::new(&self.stereo, &self.calib)
            .with_landmarks(Some(&self.sparse))
            .with_disparity_std(self.disparity_std.as_ref())
            .with_sweeps(&self.sweeps)
    }

    pub fn evaluated_pixels(&self) -> usize {
        self.mask.iter().filter(|m| **m).count()
    }

    /// The frame corrected with `opts` (any GDC failure fails the frame).
    pub fn correct(&self, opts: &GdcOptions) -> Result<correction::FrameCorrection> {
        correction::correct_frame(self.maps(), opts, OnGdcError::Fail, &|| false)
    }

    /// The evaluated pixels' depths before and after `c`, and the
    /// reference's.
    pub fn samples(&self, c: &correction::FrameCorrection) -> Result<Samples> {
        Samples::of(
            &self.stereo,
            c.best(&self.stereo),
            Some(&self.sparse),
            &self.full,
        )
    }
}

/// The depth maps of `depth_dir`, an error when there are none.
pub fn frame_files(depth_dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let files = depth_maps(depth_dir)?;
    if files.is_empty() {
        return Err(Error::invalid(
            "depth-dir",
            format!("{}: no .npy or .png depth maps", depth_dir.display()),
        ));
    }
    Ok(files)
}

/// Where a protocol run's frames come from.
#[derive(Clone, Copy, Debug)]
pub struct Source<'a> {
    /// KITTI folder (object layout: calib/, velodyne/).
    pub kitti: &'a Path,
    /// Stereo depth maps `<id>.npy` / `<id>.png`.
    pub depth_dir: &'a Path,
    /// The network's disparity spread `<id>.npy`, optional.
    pub std_dir: Option<&'a Path>,
    pub beams: &'a BeamFilter,
    /// The frames' other sweeps, when given.
    pub sweeps: Option<SweepSource<'a>>,
}

/// Every frame of `src.depth_dir` with its frame in `src.kitti`.
pub fn load_frames(src: &Source<'_>) -> Result<Vec<EvalFrame>> {
    let dataset = Dataset::new(src.kitti);
    frame_files(src.depth_dir)?
        .iter()
        .map(|p| EvalFrame::load(&dataset, p, src.std_dir, src.beams, src.sweeps))
        .collect()
}

/// Runs the protocol with `opts` over `frames`.
pub fn evaluate(frames: &[EvalFrame], opts: &GdcOptions) -> Result<EvalReport> {
    let mut before = StatsAccumulator::with_default_edges();
    let mut after = StatsAccumulator::with_default_edges();
    let mut split = SplitAccumulator::default();
    let mut results = Vec::new();
    for f in frames {
        let c = f.correct(opts)?;
        let samples = f.samples(&c)?;
        samples.add_to(&mut before, &mut after);
        split.add(&samples.rows, &f.groups, f.labelled);
        results.push(FrameResult {
            evaluated_pixels: f.evaluated_pixels(),
            id: f.id.clone(),
            diagnostics: c.diagnostics,
            sweeps: c.sweeps,
        });
    }
    Ok(EvalReport {
        before: before.finish(),
        after: after.finish(),
        split: Some(split.finish()),
        frames: results,
    })
}

impl fmt::Display for EvalReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{:>8} {:>8} {:>9} {:>9} {:>8} {:>9} {:>9}",
            "range", "pixels", "med_bef", "med_aft", "change", "mean_bef", "mean_aft"
        )?;
        let rows = self
            .before
            .bins
            .iter()
            .zip(&self.after.bins)
            .chain(std::iter::once((&self.before.all, &self.after.all)));
        for (b, a) in rows {
            let label = if b.lo == self.before.all.lo && b.hi == self.before.all.hi {
                "all".to_string()
            } else {
                format!("{}-{}", b.lo, b.hi)
            };
            let g = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.3}"));
            let change = match (b.median, a.median) {
                (Some(x), Some(y)) if x > 0.0 => format!("{:+.1}%", 100.0 * (y - x) / x),
                _ => "-".into(),
            };
            writeln!(
                f,
                "{:>8} {:>8} {:>9} {:>9} {:>8} {:>9} {:>9}",
                label,
                b.count,
                g(b.median),
                g(a.median),
                change,
                g(b.mae),
                g(a.mae)
            )?;
        }
        if let Some(s) = &self.split {
            write!(f, "{s}")?;
        }
        let mut t: Vec<f64> = self
            .frames
            .iter()
            .filter_map(|r| r.diagnostics.as_ref().map(|d| d.ms_total))
            .collect();
        t.sort_by(f64::total_cmp);
        if !t.is_empty() {
            writeln!(
                f,
                "frames {}  GDC time per frame: median {:.1} ms, max {:.1} ms",
                t.len(),
                t[t.len() / 2],
                t[t.len() - 1]
            )?;
        }
        Ok(())
    }
}
