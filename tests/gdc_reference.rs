//! GDC under the reference protocol on the 24 frames: the paper mode
//! reproduces the published code's figures, the default mode meets the
//! accuracy targets, and leave-one-sequence-out cross-validation meets the
//! bar of settings that generalise (no bin worse than the stereo by more
//! than 0.3%, every 10-50 m bin reduced by at least 1.5 times what the
//! published code reduces on the same held-out frames).

mod support;

use plpp::gdc::GdcOptions;
use plpp::lidar::BeamFilter;
use plpp::protocol::candidates::Candidate;
use plpp::protocol::cv::cross_validate;
use plpp::protocol::{evaluate, frame_files, load_frames, EvalFrame, EvalReport, Source};

fn run(test: &str, opts: &GdcOptions) -> Option<EvalReport> {
    let kitti = support::kitti(test)?;
    let reference = support::reference(test)?;
    let frames = load_frames(&Source {
        kitti: &kitti.join("odometry"),
        depth_dir: &reference.join("psmnet_depth"),
        std_dir: None,
        beams: &BeamFilter::four_beam(),
        sweeps: None,
    })
    .unwrap();
    Some(evaluate(&frames, opts).unwrap())
}

fn change(r: &EvalReport, bin: usize) -> f64 {
    let (b, a) = (
        r.before.bins[bin].median.unwrap(),
        r.after.bins[bin].median.unwrap(),
    );
    100.0 * (a - b) / b
}

#[test]
fn paper_mode_reproduces_the_published_code() {
    let Some(report) = run(
        "paper_mode_reproduces_the_published_code",
        &GdcOptions::paper(),
    ) else {
        return;
    };
    let reference = support::reference("paper_mode_reproduces_the_published_code")
        .unwrap()
        .join("reference_gdc_pooled.json");
    let published: serde_json::Value =
        serde_json::from_slice(&std::fs::read(reference).unwrap()).unwrap();
    for (i, row) in published.as_array().unwrap().iter().enumerate() {
        let pixels = row["pixels"].as_u64().unwrap() as usize;
        let before = row["median_before"].as_f64().unwrap();
        let after = row["median_after"].as_f64().unwrap();
        assert_eq!(
            report.before.bins[i].count, pixels,
            "bin {i}: same evaluated pixels"
        );
        assert!(
            (report.before.bins[i].median.unwrap() - before).abs() < 1e-5,
            "bin {i}"
        );
        let ours = report.after.bins[i].median.unwrap();
        // The published code differs only in k-NN ties and float order.
        assert!(
            (ours - after).abs() / after < 0.005,
            "bin {i}: {ours} vs published {after}"
        );
    }
}

#[test]
fn default_mode_meets_the_accuracy_targets() {
    let Some(report) = run(
        "default_mode_meets_the_accuracy_targets",
        &GdcOptions::default(),
    ) else {
        return;
    };
    eprintln!("{report}");
    for (bin, target) in [(1, -12.0), (2, -25.0), (3, -20.0), (4, -15.0)] {
        assert!(
            change(&report, bin) <= target,
            "bin {bin}: {:.1}% > {target}%",
            change(&report, bin)
        );
    }
    for bin in 0..8 {
        assert!(
            change(&report, bin) <= 0.3,
            "bin {bin} worse: {:.1}%",
            change(&report, bin)
        );
    }
    // Converged, with the true residual (recomputed) within a factor 2 of
    // the tolerance the recursive residual was held to.
    let tolerance = GdcOptions::default().tolerance;
    for f in &report.frames {
        let d = f.diagnostics.as_ref().expect("every frame has landmarks");
        assert!(
            d.converged && d.true_relative_residual < 2.0 * tolerance,
            "{}: {d:?}",
            f.id
        );
    }
}

#[test]
fn cross_validated_by_sequence_the_defaults_generalise() {
    let test = "cross_validated_by_sequence_the_defaults_generalise";
    let (Some(kitti), Some(reference)) = (support::kitti(test), support::reference(test)) else {
        return;
    };
    let dataset = plpp::kitti::Dataset::new(kitti.join("odometry"));
    let frames: Vec<EvalFrame> = frame_files(&reference.join("psmnet_depth"))
        .unwrap()
        .iter()
        .map(|p| EvalFrame::load(&dataset, p, None, &BeamFilter::four_beam(), None).unwrap())
        .collect();
    let ids: Vec<String> = frames.iter().map(|f| f.id.clone()).collect();
    let csv = std::fs::read_to_string(kitti.join("odometry/frames.csv")).unwrap();
    let sequence = plpp::protocol::frames_csv::sequences_of(&ids, Some(&csv)).unwrap();
    // The default and its neighbours in the built-in grid (a few, for
    // time): hard landmarks, the narrower band, the looser gate.
    let base = GdcOptions::default();
    let candidates = vec![
        Candidate {
            name: "default".into(),
            options: base.clone(),
        },
        Candidate {
            name: "hard landmarks".into(),
            options: GdcOptions {
                lidar_noise: None,
                ..base.clone()
            },
        },
        Candidate {
            name: "band -1..6".into(),
            options: GdcOptions {
                band: Some([-1.0, 6.0]),
                ..base.clone()
            },
        },
        Candidate {
            name: "gate 1 m + 0.002 G^2".into(),
            options: GdcOptions {
                gate: 1.0,
                gate_quadratic: 0.002,
                ..base.clone()
            },
        },
    ];
    let paper = Candidate {
        name: "paper".into(),
        options: GdcOptions::paper(),
    };
    let r = cross_validate(&frames, &sequence, &candidates, Some(&paper)).unwrap();
    eprintln!("{r}");
    assert_eq!(r.folds.len(), 8);
    let change = |before: &plpp::stats::RangeStats, after: &plpp::stats::RangeStats, bin: usize| {
        let (b, a) = (
            before.bins[bin].median.unwrap(),
            after.bins[bin].median.unwrap(),
        );
        (a - b) / b
    };
    let published = &r.baseline.as_ref().unwrap().after;
    for bin in 0..8 {
        let ours = change(&r.before, &r.cross_validated, bin);
        assert!(ours <= 0.003, "bin {bin}: held out {:+.2}%", 100.0 * ours);
        if (1..5).contains(&bin) {
            let theirs = change(&r.before, published, bin);
            assert!(
                ours <= 1.5 * theirs.min(0.0) && ours < 0.0,
                "bin {bin}: held out {:+.2}%, published code {:+.2}%",
                100.0 * ours,
                100.0 * theirs
            );
        }
    }
}
