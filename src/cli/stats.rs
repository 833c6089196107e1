use plpp::depth::DepthMap;
use plpp::kitti::{read_object_calib, read_scan};
use plpp::lidar::{project_to_depth, ProjectionOptions};
use plpp::stats::{range_stats, DEFAULT_EDGES};

#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    #[command(flatten)]
    pub files: super::FrameFiles,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub(super) fn run(a: Args) -> anyhow::Result<()> {
    let depth = DepthMap::read(&a.files.depth)?;
    let calib = read_object_calib(&a.files.calib)?;
    let scan = read_scan(&a.files.lidar)?;
    let reference = project_to_depth(
        &scan,
        &calib,
        depth.width,
        depth.height,
        ProjectionOptions::default(),
    );
    let s = range_stats(&depth, &reference, None, &DEFAULT_EDGES)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        print!("{s}");
    }
    Ok(())
}
