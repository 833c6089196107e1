use std::path::PathBuf;

use plpp::correction::{correct_frame, self_check, FrameMaps, OnGdcError};
use plpp::depth::DepthMap;
use plpp::kitti::{read_object_calib, read_scan};
use plpp::kitti_sequence::Sequence;
use plpp::lidar::{project_to_depth, BeamFilter, ProjectionOptions};

use super::{GdcFlags, WindowFlag};

#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    #[command(flatten)]
    pub files: super::FrameFiles,
    /// Simulate a sparse LiDAR from a full scan first: `4`, `2` or
    /// intervals (applied to every sweep).
    #[arg(long)]
    pub beams: Option<String>,
    /// The network's disparity spread map (.npy, px), for the GDC option
    /// `confidence`.
    #[arg(long)]
    pub disparity_std: Option<PathBuf>,
    /// KITTI odometry sequence folder (`velodyne/`, `poses.txt`,
    /// `times.txt`, `calib.txt`): the frame's neighbouring sweeps become
    /// landmarks too. Needs --frame.
    #[arg(long, requires = "frame")]
    pub sequence: Option<PathBuf>,
    /// The frame's number in --sequence.
    #[arg(long, requires = "sequence")]
    pub frame: Option<usize>,
    #[command(flatten)]
    pub window: WindowFlag,
    /// Also estimate the correction's error without ground truth (one more
    /// GDC run with some landmarks held out; the service's
    /// `options.self_check`): a table on stdout, and `self_check` in the
    /// report on stderr.
    #[arg(long)]
    pub self_check: bool,
    /// Corrected depth: .png or .npy.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub gdc: GdcFlags,
}

pub(super) fn run(a: Args) -> anyhow::Result<()> {
    let opts = a.window.apply(a.gdc.options()?);
    let depth = DepthMap::read(&a.files.depth)?;
    let calib = read_object_calib(&a.files.calib)?;
    let beams = a
        .beams
        .as_deref()
        .map(str::parse::<BeamFilter>)
        .transpose()?;
    let mut scan = read_scan(&a.files.lidar)?;
    if let Some(b) = &beams {
        scan = b.apply(&scan);
    }
    let sparse = project_to_depth(
        &scan,
        &calib,
        depth.width,
        depth.height,
        ProjectionOptions::default(),
    );
    let disparity_std = a.disparity_std.as_deref().map(DepthMap::read).transpose()?;
    let sweeps = match (&a.sequence, a.frame) {
        (Some(dir), Some(frame)) => {
            Sequence::open(dir)?.sweeps_around(frame, opts.sweep_window(), beams.as_ref())?
        }
        _ => Vec::new(),
    };
    let maps = FrameMaps::new(&depth, &calib)
        .with_landmarks(Some(&sparse))
        .with_disparity_std(disparity_std.as_ref())
        .with_sweeps(&sweeps);
    let out = a
        .gdc
        .run(|| correct_frame(maps, &opts, OnGdcError::Fail, &|| false))??;
    let corrected = out.best(&depth);
    corrected.write(&a.out)?;
    let check = match (a.self_check, &out.corrected) {
        (true, Some(_)) => self_check::self_check(maps, &opts, &|| false)?.0,
        _ => None,
    };
    let report = serde_json::json!({
        "diagnostics": out.diagnostics,
        "rig": out.rig,
        "sweeps": out.sweeps,
        "self_check": check,
        "warnings": out.warnings.iter().map(|w| w.to_string()).collect::<Vec<_>>(),
    });
    eprintln!("{}", serde_json::to_string_pretty(&report)?);
    if let Some(c) = &check {
        println!("self-check (no ground truth; advisory): median absolute error (m) at the held-out LiDAR points");
        print!("{c}");
    }
    println!("corrected depth -> {}", a.out.display());
    Ok(())
}
