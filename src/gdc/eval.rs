//! The GDC evaluation protocol of `../shared/reference/README.md`: stereo
//! depth maps from a folder, 4-beam landmarks from each frame's scan,
//! evaluation on the full scan's pixels that are not landmarks, errors
//! pooled over frames per range bin, before and after correction.

use std::fmt;
use std::path::Path;

use serde::Serialize;

use super::{correct, GdcOptions};
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::kitti::{read_object_calib, read_scan, Dataset};
use crate::lidar::{project_to_depth, BeamFilter, ProjectionOptions};
use crate::stats::{RangeStats, StatsAccumulator};

/// One frame's figures.
#[derive(Clone, Debug, Serialize)]
pub struct FrameResult {
    pub id: String,
    pub evaluated_pixels: usize,
    pub diagnostics: super::Diagnostics,
}

/// Pooled before/after statistics over all frames.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    pub before: RangeStats,
    pub after: RangeStats,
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

/// Whether pixel `i` is evaluated under the protocol: a full-scan depth,
/// no landmark, a positive stereo depth (all maps one size).
pub fn evaluated(i: usize, stereo: &DepthMap, sparse: &DepthMap, full: &DepthMap) -> bool {
    full.data[i] > 0.0 && sparse.data[i] == 0.0 && stereo.data[i] > 0.0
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
    /// Pixels with a full-scan depth, no landmark and a stereo depth.
    pub mask: Vec<bool>,
}

impl EvalFrame {
    /// Reads `depth_path` (`<id>.npy` or `.png`) and the frame `<id>` of
    /// `dataset`.
    pub fn load(dataset: &Dataset, depth_path: &Path, beams: &BeamFilter) -> Result<EvalFrame> {
        let id = depth_path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_string();
        let f = dataset.frame(&id);
        let stereo = DepthMap::read(depth_path)?;
        let calib = read_object_calib(&f.calib)?;
        let scan = read_scan(&f.velodyne)?;
        let (w, h) = (stereo.width, stereo.height);
        let po = ProjectionOptions::default();
        let full = project_to_depth(&scan, &calib, w, h, po);
        let sparse = project_to_depth(&beams.apply(&scan), &calib, w, h, po);
        let mask: Vec<bool> = (0..w * h)
            .map(|i| evaluated(i, &stereo, &sparse, &full))
            .collect();
        Ok(EvalFrame {
            id,
            stereo,
            calib,
            sparse,
            full,
            mask,
        })
    }

    pub fn evaluated_pixels(&self) -> usize {
        self.mask.iter().filter(|m| **m).count()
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

/// Runs the protocol over every `<id>.npy` (or `.png`) in `depth_dir` that
/// has a frame in `kitti`.
pub fn evaluate(
    kitti: &Path,
    depth_dir: &Path,
    beams: &BeamFilter,
    opts: &GdcOptions,
) -> Result<EvalReport> {
    let dataset = Dataset::new(kitti);
    let mut before = StatsAccumulator::with_default_edges();
    let mut after = StatsAccumulator::with_default_edges();
    let mut frames = Vec::new();
    for path in frame_files(depth_dir)? {
        let f = EvalFrame::load(&dataset, &path, beams)?;
        let out = correct(&f.stereo, &f.calib, &f.sparse, opts)?;
        before.add_maps(&f.stereo, &f.full, Some(&f.mask))?;
        after.add_maps(&out.depth, &f.full, Some(&f.mask))?;
        frames.push(FrameResult {
            evaluated_pixels: f.evaluated_pixels(),
            id: f.id,
            diagnostics: out.diagnostics,
        });
    }
    Ok(EvalReport {
        before: before.finish(),
        after: after.finish(),
        frames,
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
        let mut t: Vec<f64> = self.frames.iter().map(|r| r.diagnostics.ms_total).collect();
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
