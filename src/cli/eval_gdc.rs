use std::path::PathBuf;

use plpp::gdc::GdcOptions;
use plpp::kitti::Dataset;
use plpp::lidar::BeamFilter;
use plpp::protocol::cv;
use plpp::protocol::{evaluate, EvalFrame};

use super::GdcFlags;

#[derive(clap::Args, Debug)]
pub(crate) struct Args {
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
    /// Choose among candidate settings by leave-one-sequence-out
    /// cross-validation and print the held-out table beside the published
    /// code's (`paper` mode). Sequences come from `<kitti>/frames.csv`
    /// (`id,sequence,...`) when it exists, else from the ids' first two
    /// characters.
    #[arg(long)]
    pub cv_by_sequence: bool,
    /// With --cv-by-sequence: a JSON array of `{"name": ..., "options":
    /// {...}}`, each `options` overriding the defaults (as --gdc-options
    /// does); default: the built-in grid around the default settings.
    #[arg(long, requires = "cv_by_sequence")]
    pub candidates: Option<PathBuf>,
    #[command(flatten)]
    pub gdc: GdcFlags,
}

pub(super) fn run(a: Args) -> anyhow::Result<()> {
    if a.cv_by_sequence {
        return cross_validate(a);
    }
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

fn cross_validate(a: Args) -> anyhow::Result<()> {
    let beams: BeamFilter = a.beams.parse()?;
    let base = a.gdc.options()?;
    let candidates = match &a.candidates {
        None => cv::default_candidates(&base),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| anyhow::anyhow!("--candidates {}: {e}", path.display()))?;
            cv::parse_candidates(&base, &text)
                .map_err(|e| anyhow::anyhow!("--candidates {}: {e}", path.display()))?
        }
    };
    let dataset = Dataset::new(&a.kitti);
    let frames = plpp::protocol::frame_files(&a.depth_dir)?
        .iter()
        .map(|p| EvalFrame::load(&dataset, p, &beams))
        .collect::<Result<Vec<_>, _>>()?;
    let ids: Vec<String> = frames.iter().map(|f| f.id.clone()).collect();
    let csv = std::fs::read_to_string(a.kitti.join("frames.csv")).ok();
    let sequence = cv::sequences_of(&ids, csv.as_deref())?;
    let paper = cv::Candidate {
        name: "paper".into(),
        options: GdcOptions::paper(),
    };
    let report = a
        .gdc
        .run(|| cv::cross_validate(&frames, &sequence, &candidates, Some(&paper)))??;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{} candidates, {} frames", candidates.len(), frames.len());
        print!("{report}");
    }
    Ok(())
}
