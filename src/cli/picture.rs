use std::path::PathBuf;

use plpp::depth::DepthMap;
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
    /// give the error bars.
    #[arg(long)]
    pub report: PathBuf,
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
    let table = |k: &str| -> anyhow::Result<RangeStats> {
        serde_json::from_value(report[k].clone()).map_err(|e| {
            anyhow::anyhow!(
                "{}: no '{k}' table (expected `plpp eval-gdc --json` output): {e}",
                a.report.display()
            )
        })
    };
    let img = plpp::picture::render(&left, &before, &after, &table("before")?, &table("after")?)?;
    img.save(&a.out)
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.out.display()))?;
    println!("picture -> {}", a.out.display());
    Ok(())
}
