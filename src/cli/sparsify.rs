use std::path::PathBuf;

use plpp::kitti::{read_scan, write_scan};
use plpp::lidar::BeamFilter;

#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    /// Input KITTI .bin scan.
    pub input: PathBuf,
    /// `4`, `2`, or elevation intervals in degrees `lo:hi,lo:hi`.
    #[arg(long, default_value = "4")]
    pub beams: String,
    #[arg(long)]
    pub out: PathBuf,
}

pub(super) fn run(a: Args) -> anyhow::Result<()> {
    let filter: BeamFilter = a.beams.parse()?;
    let scan = read_scan(&a.input)?;
    let kept = filter.apply(&scan);
    write_scan(&a.out, &kept.points)?;
    println!(
        "{} of {} points kept ({} non-finite dropped) -> {}",
        kept.points.len(),
        scan.points.len(),
        scan.dropped_non_finite,
        a.out.display()
    );
    Ok(())
}
