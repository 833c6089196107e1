use plpp::cloud_filter::CloudFilter;
use plpp::lidar::BeamFilter;
use plpp::protocol::cloud_filter::{measure, Tables, Variant};

#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    /// With --std-dir, the tails-by-confidence rows too.
    #[command(flatten)]
    pub frames: super::FrameFlags,
    /// The model's depth range `MIN,MAX` (m), as its description gives
    /// (`GET /v1/model` depth_min, depth_max; the default PSMNet: 1,400).
    #[arg(long, value_delimiter = ',', num_args = 2, default_values_t = [1.0, 400.0])]
    pub model_range: Vec<f32>,
    /// Height caps to measure (m, LiDAR frame z).
    #[arg(long, value_delimiter = ',', default_values_t = [1.0])]
    pub max_height: Vec<f32>,
    /// Discontinuity steps to measure (px of disparity).
    #[arg(long, value_delimiter = ',', default_values_t = [1.0, 2.0, 4.0])]
    pub tail_disparity_jump: Vec<f32>,
    /// Spread thresholds to measure (px), with --std-dir.
    #[arg(long, value_delimiter = ',', default_values_t = [1.0, 2.0, 4.0])]
    pub max_disparity_std: Vec<f32>,
    /// Cloud range (m): deeper pixels make no point.
    #[arg(long, default_value_t = 80.0)]
    pub max_depth: f32,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// The rows: no filter, each test alone at each setting, all three at the
/// defaults.
fn variants(a: &Args) -> Vec<Variant> {
    let d = CloudFilter::default();
    let row = |name: String, filter: CloudFilter, with_std: bool| Variant {
        name,
        filter,
        with_std,
    };
    let with_std = a.frames.std_dir.is_some();
    let tails = CloudFilter { tails: true, ..d };
    let mut v = vec![row("none".into(), d, false)];
    v.extend(a.max_height.iter().map(|&h| {
        let f = CloudFilter {
            max_height: Some(h),
            ..d
        };
        row(format!("max_height {h}"), f, false)
    }));
    let range = CloudFilter {
        model_range: true,
        ..d
    };
    v.push(row("model_range".into(), range, false));
    v.extend(a.tail_disparity_jump.iter().map(|&j| {
        let f = CloudFilter {
            tail_disparity_jump: j,
            ..tails
        };
        row(format!("tails jump {j}"), f, false)
    }));
    let stds = if with_std {
        &a.max_disparity_std[..]
    } else {
        &[]
    };
    v.extend(stds.iter().map(|&s| {
        let f = CloudFilter {
            max_disparity_std: s,
            ..tails
        };
        row(format!("tails std {s}"), f, true)
    }));
    let all = CloudFilter {
        max_height: a.max_height.first().copied(),
        model_range: true,
        tails: true,
        ..d
    };
    let how = if with_std { "std" } else { "jump" };
    v.push(row(format!("all (tails {how})"), all, with_std));
    v
}

pub(super) fn run(a: Args) -> anyhow::Result<()> {
    let vs = variants(&a);
    for v in &vs {
        v.filter.validate("")?;
    }
    let range = (a.model_range[0], a.model_range[1]);
    let frames = a
        .frames
        .load(&BeamFilter::preset(4)?, &plpp::gdc::GdcOptions::default())?;
    let m = measure(&frames, &vs, range, a.max_depth)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&m)?);
    } else {
        println!(
            "{} frames; model range {}-{} m; cloud up to {} m",
            frames.len(),
            range.0,
            range.1,
            a.max_depth
        );
        print!("{}", Tables(&m));
    }
    Ok(())
}
