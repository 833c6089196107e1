use std::path::PathBuf;

use plpp::depth::DepthMap;
use plpp::gdc::correct;
use plpp::kitti::{read_object_calib, read_scan};
use plpp::lidar::{project_to_depth, BeamFilter, ProjectionOptions};

use super::GdcFlags;

#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    /// Stereo (or any) depth map: .npy or KITTI 16-bit .png.
    #[arg(long)]
    pub depth: PathBuf,
    /// LiDAR scan (.bin) giving the landmarks.
    #[arg(long)]
    pub lidar: PathBuf,
    #[arg(long)]
    pub calib: PathBuf,
    /// Simulate a sparse LiDAR from a full scan first: `4`, `2` or intervals.
    #[arg(long)]
    pub beams: Option<String>,
    /// Corrected depth: .png or .npy.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub gdc: GdcFlags,
}

pub(super) fn run(a: Args) -> anyhow::Result<()> {
    let opts = a.gdc.options()?;
    let depth = DepthMap::read(&a.depth)?;
    let calib = read_object_calib(&a.calib)?;
    let mut scan = read_scan(&a.lidar)?;
    if let Some(b) = &a.beams {
        scan = b.parse::<BeamFilter>()?.apply(&scan);
    }
    let sparse = project_to_depth(
        &scan,
        &calib,
        depth.width,
        depth.height,
        ProjectionOptions::default(),
    );
    let out = a.gdc.run(|| correct(&depth, &calib, &sparse, &opts))??;
    out.depth.write(&a.out)?;
    eprintln!("{}", serde_json::to_string_pretty(&out.diagnostics)?);
    println!("corrected depth -> {}", a.out.display());
    Ok(())
}
