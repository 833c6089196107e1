use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    /// Output folder (KITTI object layout, frame 000000).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 1242)]
    pub width: usize,
    #[arg(long, default_value_t = 375)]
    pub height: usize,
}

pub(super) fn run(a: Args) -> anyhow::Result<()> {
    let truth = plpp::synthetic::write_sample(&a.out, a.width, a.height)?;
    let truth = plpp::depth::DepthMap::from_vec(a.width, a.height, truth)?;
    truth.write(&a.out.join("depth_truth.npy"))?;
    println!(
        "synthetic frame 000000 (true depth in depth_truth.npy) -> {}",
        a.out.display()
    );
    Ok(())
}
