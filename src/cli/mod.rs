//! The command line: each subcommand is a thin call into the library.

mod correct;
mod eval_cloud_filter;
mod eval_gdc;
mod picture;
mod project;
mod relabel;
mod sample;
mod sparsify;
mod stats;

use clap::{Parser, Subcommand};

/// Pseudo-LiDAR++: stereo depth, sparse-LiDAR depth correction (GDC) and
/// per-range error statistics.
#[derive(Parser, Debug)]
#[command(name = "plpp", version, about)]
pub(crate) struct Cli {
    /// Log as JSON lines instead of text.
    #[arg(long, global = true, env = "PLPP_LOG_JSON")]
    pub log_json: bool,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub(crate) enum Command {
    /// Keep the points of a 64-beam scan in a few beams' elevation bands.
    Sparsify(sparsify::Args),
    /// Project a LiDAR scan into the left image as a 16-bit depth PNG.
    Project(project::Args),
    /// Per-range error table of a depth map against a LiDAR scan.
    Stats(stats::Args),
    /// Correct a depth map with sparse LiDAR (GDC).
    Correct(correct::Args),
    /// The GDC evaluation protocol over a KITTI folder and depth maps.
    EvalGdc(eval_gdc::Args),
    /// What each cloud filter removes and the error of the kept points,
    /// by range, over a KITTI folder and depth maps.
    EvalCloudFilter(eval_cloud_filter::Args),
    /// A PNG of a run: left image, depth before and after GDC (keyed in
    /// metres), error bars; with --lidar and --calib also the signed error
    /// at the scan's pixels and a bird's-eye view with the landmark beams.
    Picture(picture::Args),
    /// Write a synthetic KITTI-layout frame with known depth.
    Sample(sample::Args),
    /// Stereo pair -> depth map (.png or .npy) with the stereo model.
    Estimate(plpp::stereo::cli::EstimateArgs),
    /// Run the gRPC + REST inference service until SIGTERM/SIGINT.
    Serve(plpp::server::Config),
    /// A KITTI-layout dataset in, pseudo-LiDAR out (exit 3: some frames failed).
    Relabel(relabel::Args),
}

/// Runs the parsed command; the exit code of a success (`relabel` exits 3
/// when some frames failed).
pub(crate) fn run(cli: Cli) -> anyhow::Result<std::process::ExitCode> {
    let done = match cli.command {
        Command::Relabel(a) => return relabel::run(a),
        Command::Sparsify(a) => sparsify::run(a),
        Command::Project(a) => project::run(a),
        Command::Stats(a) => stats::run(a),
        Command::Correct(a) => correct::run(a),
        Command::EvalGdc(a) => eval_gdc::run(a),
        Command::EvalCloudFilter(a) => eval_cloud_filter::run(a),
        Command::Picture(a) => picture::run(a),
        Command::Sample(a) => sample::run(a),
        Command::Estimate(a) => Ok(a.run()?),
        Command::Serve(c) => Ok(tokio::runtime::Runtime::new()?.block_on(plpp::server::serve(c))?),
    };
    done.map(|()| std::process::ExitCode::SUCCESS)
}

/// One frame's files, shared by `correct` and `stats`.
#[derive(clap::Args, Debug, Clone)]
pub(crate) struct FrameFiles {
    /// Depth map: .npy (float32 m) or KITTI 16-bit .png.
    #[arg(long)]
    pub depth: std::path::PathBuf,
    /// LiDAR scan (.bin): the landmarks for `correct`, the reference for
    /// `stats`.
    #[arg(long)]
    pub lidar: std::path::PathBuf,
    /// KITTI object-format calibration (.txt).
    #[arg(long)]
    pub calib: std::path::PathBuf,
}

/// GDC flags shared by `correct` and `eval-gdc`.
#[derive(clap::Args, Debug, Clone)]
pub(crate) struct GdcFlags {
    /// `diffuse` (default, well-posed) or `paper` (eq. 11 with early-stopped CG).
    #[arg(long, default_value = "diffuse")]
    pub mode: String,
    /// JSON object overriding any GDC option, e.g. '{"voxel":0.1,"band":null}'.
    #[arg(long)]
    pub gdc_options: Option<String>,
    /// Worker threads for GDC (results do not depend on it).
    #[arg(long)]
    pub threads: Option<usize>,
}

impl GdcFlags {
    pub(crate) fn options(&self) -> anyhow::Result<plpp::gdc::GdcOptions> {
        let mode: plpp::gdc::Mode =
            serde_json::from_value(serde_json::Value::String(self.mode.clone())).map_err(|_| {
                anyhow::anyhow!("--mode {:?}: expected diffuse or paper", self.mode)
            })?;
        let base = match mode {
            plpp::gdc::Mode::Paper => plpp::gdc::GdcOptions::paper(),
            plpp::gdc::Mode::Diffuse => plpp::gdc::GdcOptions::default(),
        };
        let over = match &self.gdc_options {
            None => serde_json::Map::new(),
            Some(text) => {
                let over: serde_json::Value = serde_json::from_str(text)
                    .map_err(|e| anyhow::anyhow!("--gdc-options is not JSON: {e}"))?;
                let serde_json::Value::Object(over) = over else {
                    anyhow::bail!("--gdc-options must be a JSON object");
                };
                over
            }
        };
        base.overridden(over)
            .map_err(|e| anyhow::anyhow!("--gdc-options: {e}"))
    }

    /// Runs `f` on a pool of `--threads` threads (the global pool without
    /// the flag).
    pub(crate) fn run<T: Send>(&self, f: impl FnOnce() -> T + Send) -> anyhow::Result<T> {
        match self.threads {
            None => Ok(f()),
            Some(0) => anyhow::bail!("--threads must be at least 1"),
            Some(t) => Ok(rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()?
                .install(f)),
        }
    }
}

/// Where `eval-gdc` and `eval-cloud-filter` read their frames.
#[derive(clap::Args, Debug, Clone)]
pub(crate) struct FrameFlags {
    /// KITTI folder in the object layout (calib/, velodyne/).
    #[arg(long)]
    pub kitti: std::path::PathBuf,
    /// Folder of stereo depth maps `<id>.npy` / `<id>.png`.
    #[arg(long)]
    pub depth_dir: std::path::PathBuf,
    /// Folder of the network's disparity spread maps `<id>.npy` (px; a
    /// model of contract 2 gives them).
    #[arg(long)]
    pub std_dir: Option<std::path::PathBuf>,
    /// KITTI odometry `sequences/` folder: each frame `SSFFFF` takes the
    /// other sweeps of `SS/velodyne` within the window as landmarks, moved
    /// with `SS/poses.txt` (`--beams` applies to every sweep).
    #[arg(long)]
    pub sweeps: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub window: WindowFlag,
}

impl FrameFlags {
    /// Every frame of `--depth-dir`, `beams` its landmarks, with its other
    /// sweeps within the window of `opts` when `--sweeps` is given.
    pub(crate) fn load(
        &self,
        beams: &plpp::lidar::BeamFilter,
        opts: &plpp::gdc::GdcOptions,
    ) -> anyhow::Result<Vec<plpp::protocol::EvalFrame>> {
        let sweeps = self
            .sweeps
            .as_deref()
            .map(|sequences| plpp::protocol::SweepSource {
                sequences,
                window: opts.sweep_window(),
            });
        Ok(plpp::protocol::load_frames(&plpp::protocol::Source {
            kitti: &self.kitti,
            depth_dir: &self.depth_dir,
            std_dir: self.std_dir.as_deref(),
            beams,
            sweeps,
        })?)
    }
}

/// How many other sweeps a frame uses on each side.
#[derive(clap::Args, Debug, Clone)]
pub(crate) struct WindowFlag {
    /// Other sweeps used on each side of the frame (sets the GDC option
    /// `sweeps.window`; default: that option's default).
    #[arg(long)]
    pub window: Option<usize>,
}

impl WindowFlag {
    /// `opts` with `--window` applied.
    pub(crate) fn apply(&self, mut opts: plpp::gdc::GdcOptions) -> plpp::gdc::GdcOptions {
        if let Some(k) = self.window {
            let s = opts.sweeps.get_or_insert_with(Default::default);
            s.window = k;
        }
        opts
    }
}
