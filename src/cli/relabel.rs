//! `plpp relabel`: the flags, resolved into `plpp::relabel::Settings`.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::CommandFactory;
use tracing::info;

use plpp::api::client::{read_token_file, ClientSettings};
use plpp::relabel::frames::Selection;
use plpp::relabel::progress::ProgressSettings;
use plpp::relabel::pseudo_lidar::CloudSettings;
use plpp::relabel::remote::{Remote, RemoteSettings};
use plpp::relabel::{LidarSource, ModelStage, Output, OutputSet, Pipelining, Settings, Shard};
use plpp::stereo::{resolve_model_path, BackendFlags};

use super::{GdcFlags, WindowFlag};

/// Exit code when some frames failed (the others were written).
pub(super) const EXIT_FRAMES_FAILED: u8 = 3;

/// The tree, resuming and the exit codes, after the flags in `--help`.
const AFTER_HELP: &str = "\
Output tree under --out: velodyne/ID.bin (pseudo-LiDAR, LiDAR frame, float32
x,y,z,r), velodyne_64/ID.bin, depth/ID.png (16-bit, depth x 256) and ID.npy,
stereo_depth/ID.npy (before GDC), stats/ID.json and ID.samples.bin,
summary.json/.csv/.svg (with stats: pooled over every frame of the job),
failures.jsonl, relabel.json (the settings); timings/ID.json holds the
timings, the only files whose bytes differ between runs.

Resumable: a rerun skips frames whose outputs all exist (--overwrite redoes
them); a job killed at any moment and rerun gives the same bytes as one
uninterrupted run.

Exit codes: 0 every frame written; 3 some frames failed (listed in
failures.jsonl, the others written); 2 a usage error; 1 any other error
(dataset or model not found, the folder made with other settings).";

/// Relabel a KITTI-layout dataset: stereo depth -> sparse LiDAR -> GDC ->
/// pseudo-LiDAR, depth maps and statistics under --out.
#[derive(clap::Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub(crate) struct Args {
    /// Dataset folder in the KITTI object layout (image_2/, image_3/,
    /// calib/, velodyne/ for simulated beams and statistics), or a KITTI
    /// odometry sequence folder (image_2/, image_3/, velodyne/, calib.txt,
    /// poses.txt, times.txt): each frame then also takes landmarks from
    /// its neighbours' sweeps, past and future (--window).
    #[arg(long)]
    pub kitti: PathBuf,
    #[command(flatten)]
    pub window: WindowFlag,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Split file: one frame id a line (e.g. val.txt) [default: every image of image_2/].
    #[arg(long, conflicts_with = "ids")]
    pub split: Option<PathBuf>,
    /// Frame ids, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub ids: Option<Vec<String>>,
    /// Landmarks simulated from each frame's full scan: `4`, `2` or
    /// elevation intervals `lo:hi,...` in degrees.
    #[arg(long, default_value = "4", conflicts_with_all = ["lidar_dir", "no_lidar"])]
    pub beams: String,
    /// Landmarks from your own sparse scans, DIR/ID.bin (KITTI .bin).
    #[arg(long, conflicts_with = "no_lidar")]
    pub lidar_dir: Option<PathBuf>,
    /// No landmarks: the model's depth, uncorrected.
    #[arg(long)]
    pub no_lidar: bool,
    /// ONNX model with the plpp contract [default: models/psmnet_kitti2015.onnx of this checkout].
    #[arg(long, env = "PLPP_MODEL")]
    pub model: Option<PathBuf>,
    #[command(flatten)]
    pub stereo: BackendFlags,
    /// GDC mode: `diffuse` (default) or `paper`.
    #[arg(long, default_value = "diffuse")]
    pub gdc_mode: String,
    /// JSON object overriding any GDC option, e.g. '{"voxel":0.1}'.
    #[arg(long)]
    pub gdc_options: Option<String>,
    /// Outputs, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "velodyne,depth_png,stats"
    )]
    pub outputs: Vec<Output>,
    /// Pseudo-LiDAR range (m).
    #[arg(long, default_value_t = 80.0)]
    pub max_depth: f32,
    /// Pseudo-LiDAR points at or above this height in the LiDAR frame (m) are dropped.
    #[arg(long, default_value_t = 1.0)]
    pub height_cap: f32,
    /// Drop pseudo-LiDAR points at the ends of the model's depth range
    /// (where its output is clamped).
    #[arg(long)]
    pub drop_model_range: bool,
    /// Drop tails: points at depth discontinuities, or, with a model of
    /// contract 2, points whose disparity spread exceeds --max-disparity-std.
    #[arg(long)]
    pub drop_tails: bool,
    /// Disparity step (px) to a neighbour that makes a discontinuity.
    #[arg(long, default_value_t = plpp::cloud_filter::DEFAULT_TAIL_JUMP)]
    pub tail_disparity_jump: f32,
    /// Largest disparity spread (px) kept by --drop-tails.
    #[arg(long, default_value_t = plpp::cloud_filter::DEFAULT_MAX_STD)]
    pub max_disparity_std: f32,
    /// Columns of velodyne_64's angular map (64 rows over the camera's 90 degrees).
    #[arg(long, default_value_t = 512)]
    pub sparsify_width: usize,
    /// Redo frames whose outputs exist.
    #[arg(long)]
    pub overwrite: bool,
    /// Leave out the self-check (one more GDC run a frame with landmarks
    /// held out): `stats/ID.json` and `summary.json` then carry none.
    #[arg(long)]
    pub no_self_check: bool,
    /// This job's shard: frame i of the sorted list goes to shard i % count.
    #[arg(long, env = "JOB_COMPLETION_INDEX", requires = "shard_count")]
    pub shard_index: Option<usize>,
    /// Number of shards.
    #[arg(long, env = "PLPP_SHARD_COUNT")]
    pub shard_count: Option<usize>,
    /// Run the stages one frame at a time instead of overlapping them
    /// (same outputs; for comparison).
    #[arg(long)]
    pub no_pipeline: bool,
    /// Without a terminal: a progress line every this many frames.
    #[arg(long, default_value_t = 10)]
    pub log_every: usize,
    /// Run the model on these `plpp serve` instances (gRPC, host:port,
    /// comma-separated) instead of in this process: round robin, retries on
    /// RESOURCE_EXHAUSTED after its retry-after, the next server on
    /// UNAVAILABLE. GDC and writing stay here; the servers must run the
    /// same model, with batches of one for bit-identical depth.
    #[arg(long, value_delimiter = ',', env = "PLPP_RELABEL_SERVERS")]
    pub server: Option<Vec<String>>,
    /// With --server: the CA certificate (PEM) that `https://` servers'
    /// certificates chain to [default: the system's CA certificates].
    #[arg(long, env = "PLPP_SERVER_CA", requires = "server")]
    pub server_ca: Option<PathBuf>,
    /// With --server: a file holding the bearer token the servers expect,
    /// in the servers' format (one a line, `#` comments; the first is sent),
    /// so the server's own token file serves.
    #[arg(long, env = "PLPP_SERVER_TOKEN_FILE", requires = "server")]
    pub server_token_file: Option<PathBuf>,
    /// With --server: calls in flight per server.
    #[arg(long, default_value_t = 2, requires = "server")]
    pub server_in_flight: usize,
    /// With --server: seconds a frame may take, retries included.
    #[arg(long, default_value_t = 600.0, requires = "server")]
    pub frame_deadline_s: f64,
    /// Only pool the statistics on disk into summary.* (no model): after
    /// the shards of a job, unsharded, for the whole split.
    #[arg(long)]
    pub summary_only: bool,
}

/// A usage error: clap's message and exit code 2.
fn usage(msg: impl std::fmt::Display) -> ! {
    super::Cli::command()
        .error(clap::error::ErrorKind::ArgumentConflict, msg)
        .exit()
}

impl Args {
    fn settings(&self) -> Settings {
        let selection = match (&self.split, &self.ids) {
            (Some(p), _) => Selection::Split(p.clone()),
            (None, Some(ids)) => Selection::Ids(ids.clone()),
            (None, None) => Selection::All,
        };
        let shard = match (self.shard_index, self.shard_count) {
            (None, None) => Shard::ALL,
            (index, Some(count)) => {
                Shard::new(index.unwrap_or(0), count).unwrap_or_else(|e| usage(e))
            }
            (Some(_), None) => {
                usage("--shard-index (JOB_COMPLETION_INDEX) needs --shard-count (PLPP_SHARD_COUNT)")
            }
        };
        let lidar = if self.no_lidar {
            LidarSource::None
        } else if let Some(d) = &self.lidar_dir {
            LidarSource::Dir(d.clone())
        } else {
            LidarSource::Beams(
                self.beams
                    .parse()
                    .unwrap_or_else(|e| usage(format!("--beams: {e}"))),
            )
        };
        if !matches!(self.gdc_mode.as_str(), "diffuse" | "paper") {
            usage(format!(
                "--gdc-mode {:?}: expected diffuse or paper",
                self.gdc_mode
            ));
        }
        let gdc = GdcFlags {
            mode: self.gdc_mode.clone(),
            gdc_options: self.gdc_options.clone(),
            threads: None,
        }
        .options()
        .unwrap_or_else(|e| usage(format!("{e:#}")));
        let gdc = self.window.apply(gdc);
        let cloud = CloudSettings {
            max_depth: self.max_depth,
            height_cap: self.height_cap,
            sparsify_width: self.sparsify_width,
            filter: plpp::cloud_filter::CloudFilter {
                max_height: None,
                model_range: self.drop_model_range,
                tails: self.drop_tails,
                tail_disparity_jump: self.tail_disparity_jump,
                max_disparity_std: self.max_disparity_std,
            },
        };
        if let Err(e) = cloud.validate() {
            usage(e);
        }
        Settings {
            kitti: self.kitti.clone(),
            out: self.out.clone(),
            selection,
            shard,
            lidar,
            gdc,
            outputs: OutputSet::new(&self.outputs),
            cloud,
            overwrite: self.overwrite,
            self_check: !self.no_self_check,
            pipelining: if self.no_pipeline {
                Pipelining::Sequential
            } else {
                Pipelining::Pipelined
            },
            progress: ProgressSettings {
                bar: std::io::stderr().is_terminal(),
                log_every: self.log_every,
            },
        }
    }
}

pub(super) fn run(a: Args) -> anyhow::Result<ExitCode> {
    let s = a.settings();
    if a.summary_only {
        let summary = plpp::relabel::summarize(&s)?;
        println!("{}", summary.table());
        return Ok(ExitCode::SUCCESS);
    }
    let report = match &a.server {
        Some(servers) => {
            if !(a.frame_deadline_s.is_finite() && a.frame_deadline_s > 0.0) {
                usage("--frame-deadline-s must be a positive number of seconds");
            }
            let remote = Remote::connect(RemoteSettings {
                servers: servers.clone(),
                in_flight_per_server: a.server_in_flight,
                deadline: Duration::from_secs_f64(a.frame_deadline_s),
                max_backoff: Duration::from_secs(10),
                client: ClientSettings {
                    tls_ca: a.server_ca.clone(),
                    token: a
                        .server_token_file
                        .as_deref()
                        .map(read_token_file)
                        .transpose()?,
                    ..ClientSettings::default()
                },
            })?;
            plpp::relabel::run(&s, ModelStage::Remote(&remote))?
        }
        None => {
            let model_path = resolve_model_path(a.model.clone());
            let mut model = a.stereo.load(&model_path)?;
            info!(model = %model.info().name, backend = %model.backend().backend, "model loaded");
            plpp::relabel::run(&s, ModelStage::Local(model.as_mut()))?
        }
    };
    if let Some(summary) = &report.summary {
        println!("{}", summary.table());
    }
    info!(
        frames = report.frames,
        done = report.done,
        failed = report.failed,
        skipped = report.skipped,
        wall_s = format!("{:.2}", report.wall.as_secs_f64()),
        frames_per_s = format!("{:.3}", report.frames_per_s()),
        "relabel finished: {} done, {} failed, {} skipped in {:.1} s ({:.3} frames/s)",
        report.done,
        report.failed,
        report.skipped,
        report.wall.as_secs_f64(),
        report.frames_per_s()
    );
    Ok(if report.failed > 0 {
        ExitCode::from(EXIT_FRAMES_FAILED)
    } else {
        ExitCode::SUCCESS
    })
}
