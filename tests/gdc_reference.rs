//! GDC under the reference protocol on the 24 frames: the paper mode
//! reproduces the published code's figures, the default mode meets the
//! accuracy targets (issue: 10-20 m <= -6%, 20-30 <= -20%, 30-40 <= -6%,
//! 40-50 <= -3%, no bin worse by more than 0.5%).

mod support;

use plpp::gdc::eval::{evaluate, EvalReport};
use plpp::gdc::GdcOptions;
use plpp::lidar::BeamFilter;

fn run(test: &str, opts: &GdcOptions) -> Option<EvalReport> {
    let kitti = support::kitti(test)?;
    let reference = support::reference(test)?;
    Some(
        evaluate(
            &kitti.join("odometry"),
            &reference.join("psmnet_depth"),
            &BeamFilter::four_beam(),
            opts,
        )
        .unwrap(),
    )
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
    for (bin, target) in [(1, -6.0), (2, -20.0), (3, -6.0), (4, -3.0)] {
        assert!(
            change(&report, bin) <= target,
            "bin {bin}: {:.1}% > {target}%",
            change(&report, bin)
        );
    }
    for bin in 0..8 {
        assert!(
            change(&report, bin) <= 0.5,
            "bin {bin} worse: {:.1}%",
            change(&report, bin)
        );
    }
    // Converged, with the true residual (recomputed) within a factor 2 of
    // the tolerance the recursive residual was held to.
    let tolerance = GdcOptions::default().tolerance;
    for f in &report.frames {
        assert!(
            f.diagnostics.converged && f.diagnostics.true_relative_residual < 2.0 * tolerance,
            "{}: {:?}",
            f.id,
            f.diagnostics
        );
    }
}
