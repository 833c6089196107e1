use std::path::PathBuf;

use plpp::gdc::eval::evaluate;
use plpp::lidar::BeamFilter;

use super::GdcFlags;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// KITTI folder in the object layout (calib/, velodyne/).
    #[arg(long)]
    pub kitti: PathBuf,
    /// Folder of stereo depth maps `<id>.npy` / `<id>.png`.
    #[arg(long)]
    pub depth_dir: PathBuf,
    /// Landmark beams: `4`, `2` or intervals.
    #[arg(long, default_value = "4")]
    pub beams: String,
    /// Print JSON (pooled tables and per-frame diagnostics).
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub gdc: GdcFlags,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let opts = a.gdc.options()?;
    let beams: BeamFilter = a.beams.parse()?;
    let report = a
        .gdc
        .run(|| evaluate(&a.kitti, &a.depth_dir, &beams, &opts))??;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("options: {}", serde_json::to_string(&opts)?);
        print!("{report}");
    }
    Ok(())
}
