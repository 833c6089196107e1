//! The files a job writes per frame, in a KITTI-like tree under `--out`:
//!
//! | output | files | what |
//! | --- | --- | --- |
//! | `velodyne` | `velodyne/ID.bin` | pseudo-LiDAR, LiDAR frame, float32 x, y, z, r |
//! | `velodyne_64` | `velodyne_64/ID.bin` | the same cloud sparsified to 64 lines |
//! | `depth_png` | `depth/ID.png` | corrected depth, KITTI 16-bit (depth x 256) |
//! | `depth_npy` | `depth/ID.npy` | corrected depth, float32 metres |
//! | `stereo_npy` | `stereo_depth/ID.npy` | the model's depth before GDC, float32 |
//! | `stats` | `stats/ID.json`, `stats/ID.samples.bin` | per-range statistics; the evaluated pixels |
//!
//! A frame is complete when every file of every requested output exists
//! (each is written whole or not at all, see [`super::atomic`]).
//! `timings/ID.json` is written beside them but is not an output: it is
//! the only per-frame file whose bytes differ between runs.

use std::path::{Path, PathBuf};

use serde::Serialize;

/// One kind of output.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, clap::ValueEnum)]
pub enum Output {
    #[value(name = "velodyne")]
    #[serde(rename = "velodyne")]
    Velodyne,
    #[value(name = "velodyne_64")]
    #[serde(rename = "velodyne_64")]
    Velodyne64,
    #[value(name = "depth_png")]
    #[serde(rename = "depth_png")]
    DepthPng,
    #[value(name = "depth_npy")]
    #[serde(rename = "depth_npy")]
    DepthNpy,
    #[value(name = "stereo_npy")]
    #[serde(rename = "stereo_npy")]
    StereoNpy,
    #[value(name = "stats")]
    #[serde(rename = "stats")]
    Stats,
}

/// The default `--outputs`.
pub const DEFAULT_OUTPUTS: [Output; 3] = [Output::Velodyne, Output::DepthPng, Output::Stats];

impl Output {
    /// The files of frame `id`, relative to the output folder.
    pub fn files(self, id: &str) -> Vec<PathBuf> {
        let p = |dir: &str, ext: &str| Path::new(dir).join(format!("{id}.{ext}"));
        match self {
            Output::Velodyne => vec![p("velodyne", "bin")],
            Output::Velodyne64 => vec![p("velodyne_64", "bin")],
            Output::DepthPng => vec![p("depth", "png")],
            Output::DepthNpy => vec![p("depth", "npy")],
            Output::StereoNpy => vec![p("stereo_depth", "npy")],
            Output::Stats => vec![p("stats", "json"), p("stats", "samples.bin")],
        }
    }
}

/// The requested outputs, sorted and unique.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct OutputSet(Vec<Output>);

impl OutputSet {
    pub fn new(outputs: &[Output]) -> OutputSet {
        let mut v = outputs.to_vec();
        v.sort();
        v.dedup();
        OutputSet(v)
    }

    pub fn has(&self, o: Output) -> bool {
        self.0.contains(&o)
    }

    pub fn iter(&self) -> impl Iterator<Item = Output> + '_ {
        self.0.iter().copied()
    }

    /// Every file of frame `id` under `out`.
    pub fn files(&self, out: &Path, id: &str) -> Vec<PathBuf> {
        self.0
            .iter()
            .flat_map(|o| o.files(id))
            .map(|f| out.join(f))
            .collect()
    }

    /// The folders the outputs go into.
    pub fn folders(&self, out: &Path) -> Vec<PathBuf> {
        let mut dirs: Vec<PathBuf> = self
            .files(out, "x")
            .iter()
            .filter_map(|f| f.parent().map(Path::to_path_buf))
            .chain(std::iter::once(out.join(TIMINGS_DIR)))
            .collect();
        dirs.sort();
        dirs.dedup();
        dirs
    }

    /// Whether every file of frame `id` exists.
    pub fn complete(&self, out: &Path, id: &str) -> bool {
        self.files(out, id).iter().all(|f| f.is_file())
    }
}

/// Where the per-frame timings go (not an output: see the module doc).
pub const TIMINGS_DIR: &str = "timings";

/// The timings file of frame `id`.
pub fn timings_file(out: &Path, id: &str) -> PathBuf {
    out.join(TIMINGS_DIR).join(format!("{id}.json"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn complete_means_every_file_of_every_output() {
        let dir = tempfile::tempdir().unwrap();
        let set = OutputSet::new(&[Output::Stats, Output::Velodyne, Output::Stats]);
        assert_eq!(
            set.iter().collect::<Vec<_>>(),
            vec![Output::Velodyne, Output::Stats]
        );
        for d in set.folders(dir.path()) {
            std::fs::create_dir_all(d).unwrap();
        }
        assert!(!set.complete(dir.path(), "7"));
        std::fs::write(dir.path().join("velodyne/7.bin"), b"").unwrap();
        std::fs::write(dir.path().join("stats/7.json"), b"").unwrap();
        assert!(!set.complete(dir.path(), "7"));
        std::fs::write(dir.path().join("stats/7.samples.bin"), b"").unwrap();
        assert!(set.complete(dir.path(), "7"));
    }
}
