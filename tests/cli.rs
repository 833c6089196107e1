//! The CLI end to end on a generated frame (no KITTI data needed): the
//! synthetic scene written as KITTI files into a temporary folder.

use std::path::Path;
use std::process::Command;

use plpp::depth::DepthMap;

fn plpp(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_plpp"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// The synthetic scene (`plpp::synthetic`) as KITTI files under `dir`,
/// with short names for the test; returns the true depth of the left image.
fn write_frame(dir: &Path) -> DepthMap {
    let truth = plpp::synthetic::write_sample(dir, 1242, 375).unwrap();
    for (from, to) in [
        ("calib/000000.txt", "calib.txt"),
        ("velodyne/000000.bin", "scan.bin"),
        ("image_2/000000.png", "left.png"),
    ] {
        std::fs::rename(dir.join(from), dir.join(to)).unwrap();
    }
    DepthMap::from_vec(1242, 375, truth).unwrap()
}

#[test]
fn sparsify_project_stats_correct() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let truth = write_frame(d);
    let p = |name: &str| d.join(name).to_string_lossy().into_owned();

    let (ok, out, err) = plpp(&[
        "sparsify",
        &p("scan.bin"),
        "--beams",
        "4",
        "--out",
        &p("four.bin"),
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("points kept"), "{out}");
    let four = plpp::kitti::read_scan(&d.join("four.bin")).unwrap();
    let full = plpp::kitti::read_scan(&d.join("scan.bin")).unwrap();
    assert!(!four.points.is_empty() && four.points.len() < full.points.len() / 10);

    let (ok, _, err) = plpp(&[
        "project",
        "--lidar",
        &p("scan.bin"),
        "--calib",
        &p("calib.txt"),
        "--image",
        &p("left.png"),
        "--out",
        &p("lidar.png"),
    ]);
    assert!(ok, "{err}");
    let projected = DepthMap::read(&d.join("lidar.png")).unwrap();
    assert!(projected.count_valid() > 5000);

    // A dense "stereo" map of the scene, 5% too far: stats see it.
    let data = truth.data.iter().map(|&z| z * 1.05).collect();
    let biased = DepthMap::from_vec(1242, 375, data).unwrap();
    biased.write(&d.join("stereo.npy")).unwrap();
    let (ok, out, err) = plpp(&[
        "stats",
        "--depth",
        &p("stereo.npy"),
        "--lidar",
        &p("scan.bin"),
        "--calib",
        &p("calib.txt"),
        "--json",
    ]);
    assert!(ok, "{err}");
    let stats: serde_json::Value = serde_json::from_str(&out).unwrap();
    let bias = stats["all"]["bias"].as_f64().unwrap();
    let rel = stats["all"]["rel"].as_f64().unwrap();
    // 5% of the scene's depth, blurred by rounding LiDAR points to pixels
    // where the ground's depth changes fast between rows.
    assert!(rel > 0.035 && rel < 0.065 && bias > 0.0, "{out}");

    let (ok, _, err) = plpp(&[
        "correct",
        "--depth",
        &p("stereo.npy"),
        "--lidar",
        &p("scan.bin"),
        "--calib",
        &p("calib.txt"),
        "--beams",
        "4",
        "--out",
        &p("corrected.npy"),
    ]);
    assert!(ok, "{err}");
    let corrected = DepthMap::read(&d.join("corrected.npy")).unwrap();
    let err_of = |m: &DepthMap| {
        let (mut s, mut n) = (0.0, 0);
        for (a, r) in m.data.iter().zip(&projected.data) {
            // Where the four beams hit the ground, boxes and wall, and around.
            if *r > 30.0 && *r < 75.0 && *a > 0.0 {
                s += ((a - r) / r).abs() as f64;
                n += 1;
            }
        }
        s / n as f64
    };
    assert!(
        err_of(&corrected) < 0.6 * err_of(&biased),
        "{} vs {}",
        err_of(&corrected),
        err_of(&biased)
    );
}

#[test]
fn bad_input_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::write(d.join("bad.bin"), [0u8; 30]).unwrap();
    let bad = d.join("bad.bin").to_string_lossy().into_owned();
    let (ok, _, err) = plpp(&[
        "sparsify",
        &bad,
        "--out",
        &d.join("o.bin").to_string_lossy(),
    ]);
    assert!(!ok && err.contains("multiple of 16"), "{err}");
    let (ok, _, err) = plpp(&["sparsify", &bad, "--beams", "3", "--out", "x"]);
    assert!(!ok && err.contains("beams"), "{err}");
    std::fs::write(d.join("calib.txt"), "P2: 1 2 3\n").unwrap();
    let (ok, _, err) = plpp(&[
        "stats",
        "--depth",
        "nope.npy",
        "--lidar",
        &bad,
        "--calib",
        &d.join("calib.txt").to_string_lossy(),
    ]);
    assert!(!ok && err.contains("nope.npy"), "{err}");
}
