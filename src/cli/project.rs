use std::path::PathBuf;

use plpp::kitti::{read_object_calib, read_scan};
use plpp::lidar::{project_to_depth, ProjectionOptions};
use plpp::rgb::RgbImage;

#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    #[arg(long)]
    pub lidar: PathBuf,
    #[arg(long)]
    pub calib: PathBuf,
    /// The left image (gives the size).
    #[arg(long)]
    pub image: PathBuf,
    /// Output depth map: .png (KITTI 16-bit) or .npy.
    #[arg(long)]
    pub out: PathBuf,
}

pub(super) fn run(a: Args) -> anyhow::Result<()> {
    let calib = read_object_calib(&a.calib)?;
    let scan = read_scan(&a.lidar)?;
    let img = RgbImage::read(&a.image)?;
    let depth = project_to_depth(
        &scan,
        &calib,
        img.width,
        img.height,
        ProjectionOptions::default(),
    );
    depth.write(&a.out)?;
    println!(
        "{} pixels with depth -> {}",
        depth.count_valid(),
        a.out.display()
    );
    Ok(())
}
