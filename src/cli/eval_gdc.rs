use std::path::PathBuf;

use plpp::gdc::GdcOptions;
use plpp::lidar::BeamFilter;
use plpp::protocol::candidates::{self, Candidate};
use plpp::protocol::sequences::{predictions, SequenceTable};
use plpp::protocol::{cv, evaluate, frames_csv, EvalFrame};

use super::GdcFlags;

#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    /// With --std-dir, for the GDC option `confidence`.
    #[command(flatten)]
    pub frames: super::FrameFlags,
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
    /// Instead of the tables: how well landmarks held out of GDC predict
    /// the correction's change of error, against the full scan's truth
    /// (rank correlations per range, pooled changes per sequence).
    #[arg(long, conflicts_with = "cv_by_sequence")]
    pub self_check: bool,
    /// With --self-check: held-out points a frame's bin needs to count.
    #[arg(long, default_value = "20", requires = "self_check")]
    pub min_points: usize,
    /// With --self-check: write the scatter plot of estimated against true
    /// change (SVG) here.
    #[arg(long, requires = "self_check")]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    pub gdc: GdcFlags,
}

pub(super) fn run(a: Args) -> anyhow::Result<()> {
    if a.cv_by_sequence {
        return cross_validate(a);
    }
    if a.self_check {
        return self_check(a);
    }
    let opts = a.frames.window.apply(a.gdc.options()?);
    let frames = frames(&a, &opts)?;
    let sequence = sequences(&a, &frames)?;
    let (report, table) = a.gdc.run(|| -> plpp::Result<_> {
        let report = evaluate(&frames, &opts)?;
        // Per sequence, beside the published code on the same frames.
        let reference: Vec<Vec<f32>> = frames
            .iter()
            .map(|f| plpp::protocol::sequences::masked(&f.full.data, &f.mask))
            .collect();
        let stereo: Vec<Vec<f32>> = frames
            .iter()
            .map(|f| plpp::protocol::sequences::masked(&f.stereo.data, &f.mask))
            .collect();
        let ours = predictions(&frames, &opts)?;
        let paper = predictions(&frames, &GdcOptions::paper())?;
        let table = SequenceTable::new(
            ("these", "paper"),
            &sequence,
            &stereo,
            &reference,
            &ours,
            &paper,
        );
        Ok((report, table))
    })??;
    if a.json {
        let out = serde_json::json!({ "pooled": report, "by_sequence": table });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("options: {}", serde_json::to_string(&opts)?);
        print!("{report}");
        print!("{table}");
    }
    Ok(())
}

/// The frames of `--depth-dir` (and `--std-dir`, `--sweeps`), with the
/// sweeps that `opts` uses.
fn frames(a: &Args, opts: &GdcOptions) -> anyhow::Result<Vec<EvalFrame>> {
    let beams: BeamFilter = a.beams.parse()?;
    a.frames.load(&beams, opts)
}

/// Each frame's sequence: `<kitti>/frames.csv` when it exists, else the
/// id's first two characters.
fn sequences(a: &Args, frames: &[EvalFrame]) -> anyhow::Result<Vec<String>> {
    let ids: Vec<String> = frames.iter().map(|f| f.id.clone()).collect();
    let csv = std::fs::read_to_string(a.frames.kitti.join("frames.csv")).ok();
    Ok(frames_csv::sequences_of(&ids, csv.as_deref())?)
}

fn self_check(a: Args) -> anyhow::Result<()> {
    let opts = a.frames.window.apply(a.gdc.options()?);
    let beams: BeamFilter = a.beams.parse()?;
    let frames = a.frames.load(&beams, &opts)?;
    let sequence = sequences(&a, &frames)?;
    let dataset = plpp::kitti::Dataset::new(&a.frames.kitti);
    let report = a.gdc.run(|| {
        plpp::protocol::self_check::self_check(
            &frames,
            &sequence,
            &dataset,
            &beams,
            &opts,
            a.min_points,
        )
    })??;
    if let Some(path) = &a.plot {
        let svg = plpp::protocol::self_check_plot::self_check_svg(&report)?;
        std::fs::write(path, svg).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("options: {}", serde_json::to_string(&opts)?);
        print!("{report}");
    }
    Ok(())
}

fn cross_validate(a: Args) -> anyhow::Result<()> {
    let base = a.frames.window.apply(a.gdc.options()?);
    let candidates = match &a.candidates {
        None => candidates::default_candidates(&base),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| anyhow::anyhow!("--candidates {}: {e}", path.display()))?;
            candidates::parse_candidates(&base, &text)
                .map_err(|e| anyhow::anyhow!("--candidates {}: {e}", path.display()))?
        }
    };
    // Every candidate's sweeps: read the widest window any of them uses.
    let mut widest = base.clone();
    widest.sweeps = candidates
        .iter()
        .filter_map(|c| c.options.sweeps)
        .chain(base.sweeps)
        .max_by_key(|s| s.window);
    let frames = frames(&a, &widest)?;
    let sequence = sequences(&a, &frames)?;
    let paper = Candidate {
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
