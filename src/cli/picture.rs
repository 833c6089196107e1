use std::path::PathBuf;

use plpp::correction::landmarks::{landmarks, project};
use plpp::correction::sweeps::{merge, SweepSettings};
use plpp::depth::DepthMap;
use plpp::kitti::{read_object_calib, read_scan};
use plpp::kitti_sequence::Sequence;
use plpp::lidar::BeamFilter;
use plpp::picture::{Lidar, Scene};
use plpp::rgb::RgbImage;
use plpp::stats::RangeStats;

#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    /// Left image (PNG/JPEG).
    #[arg(long)]
    pub left: PathBuf,
    /// Depth before GDC (.npy or 16-bit .png).
    #[arg(long)]
    pub depth: PathBuf,
    /// Depth after GDC.
    #[arg(long)]
    pub corrected: PathBuf,
    /// `plpp eval-gdc --json` output: its pooled `before`/`after` tables
    /// (under `pooled`, or at the top in older reports) give the error bars.
    #[arg(long)]
    pub report: PathBuf,
    /// The frame's full LiDAR scan (.bin): the reference of the error
    /// panels and, through --beams, the landmarks of the bird's-eye view.
    #[arg(long, requires = "calib")]
    pub lidar: Option<PathBuf>,
    /// The frame's calibration (KITTI object format).
    #[arg(long, requires = "lidar")]
    pub calib: Option<PathBuf>,
    /// The landmarks GDC used, simulated from the scan as `plpp correct
    /// --beams` does: `4`, `2` or intervals; `all` for the whole scan.
    #[arg(long, default_value = "4")]
    pub beams: String,
    /// KITTI odometry sequence folder of the frame: its neighbouring
    /// sweeps' landmarks, as `plpp correct --sequence` uses them (default
    /// GDC sweep settings, gated against --depth), drawn in their own
    /// colour. Needs --frame and --lidar.
    #[arg(long, requires_all = ["frame", "lidar"])]
    pub sequence: Option<PathBuf>,
    /// The frame's number in --sequence.
    #[arg(long, requires = "sequence")]
    pub frame: Option<usize>,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
}

pub(super) fn run(a: Args) -> anyhow::Result<()> {
    let left = RgbImage::read(&a.left)?;
    let before = DepthMap::read(&a.depth)?;
    let after = DepthMap::read(&a.corrected)?;
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(&a.report)?)
        .map_err(|e| anyhow::anyhow!("{}: not JSON: {e}", a.report.display()))?;
    let pooled = match report.get("pooled") {
        Some(p) => p.clone(),
        None => report,
    };
    let table = |k: &str| -> anyhow::Result<RangeStats> {
        serde_json::from_value(pooled[k].clone()).map_err(|e| {
            anyhow::anyhow!(
                "{}: no '{k}' table (expected `plpp eval-gdc --json` output): {e}",
                a.report.display()
            )
        })
    };
    let (stats_before, stats_after) = (table("before")?, table("after")?);
    let size = (left.width, left.height);
    let lidar = match (&a.lidar, &a.calib) {
        (Some(scan), Some(calib)) => {
            let calib = read_object_calib(calib)?;
            let scan = read_scan(scan)?;
            let (beams, name) = match a.beams.as_str() {
                "all" => (None, "LiDAR scan".to_string()),
                b => {
                    let filter: BeamFilter =
                        b.parse().map_err(|e| anyhow::anyhow!("--beams {b}: {e}"))?;
                    let name = match b {
                        "4" | "2" => format!("{b} LiDAR beams"),
                        _ => "LiDAR beams".to_string(),
                    };
                    (Some(filter), name)
                }
            };
            let marks = landmarks(&scan, beams.as_ref(), &calib, size);
            let reference = project(&scan, &calib, size);
            let swept = match (&a.sequence, a.frame) {
                (Some(dir), Some(frame)) => Some(sweep_landmarks(
                    dir,
                    frame,
                    beams.as_ref(),
                    &marks,
                    &before,
                    &calib,
                )?),
                _ => None,
            };
            Some((calib, reference, marks, name, swept))
        }
        _ => None,
    };
    let scene = Scene {
        left: &left,
        before: &before,
        after: &after,
        stats_before: &stats_before,
        stats_after: &stats_after,
        lidar: lidar
            .as_ref()
            .map(|(calib, reference, landmarks, name, swept)| Lidar {
                calib,
                reference,
                landmarks,
                name,
                sweep_landmarks: swept.as_ref(),
            }),
    };
    let img = plpp::picture::render(&scene)?;
    img.save(&a.out)
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.out.display()))?;
    println!("picture -> {}", a.out.display());
    Ok(())
}

/// The landmarks the frame's other sweeps add to `own`: the merge of
/// `correction::sweeps` with the default settings, less the own ones.
fn sweep_landmarks(
    dir: &std::path::Path,
    frame: usize,
    beams: Option<&BeamFilter>,
    own: &DepthMap,
    stereo: &DepthMap,
    calib: &plpp::camera::Calibration,
) -> anyhow::Result<DepthMap> {
    let settings = SweepSettings::default();
    let sweeps = Sequence::open(dir)?.sweeps_around(frame, settings.window, beams)?;
    let (mut merged, _) = merge(own, stereo, calib, &sweeps, &settings);
    for (m, o) in merged.data.iter_mut().zip(&own.data) {
        if DepthMap::valid(*o) {
            *m = 0.0;
        }
    }
    Ok(merged)
}
