//! The CLI end to end on a generated frame (no KITTI data needed): a plane
//! scene written as KITTI files into a temporary folder.

use std::path::Path;
use std::process::Command;

use plpp::depth::DepthMap;

const CALIB: &str = "P0: 7.215377e+02 0 6.095593e+02 0 0 7.215377e+02 1.72854e+02 0 0 0 1 0
P1: 7.215377e+02 0 6.095593e+02 -3.875744e+02 0 7.215377e+02 1.72854e+02 0 0 0 1 0
P2: 7.215377e+02 0 6.095593e+02 4.485728e+01 0 7.215377e+02 1.72854e+02 2.163791e-01 0 0 1 2.745884e-03
P3: 7.215377e+02 0 6.095593e+02 -3.395242e+02 0 7.215377e+02 1.72854e+02 2.199936e+00 0 0 1 2.729905e-03
R0_rect: 1 0 0 0 1 0 0 0 1
Tr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0
";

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

/// A scan of a ground plane 1.65 m below the sensor, every 0.4 degrees of
/// elevation from -2.4 to +0.4 and 0.2 degrees of azimuth, plus the image.
fn write_frame(dir: &Path) {
    let mut pts = Vec::new();
    for e in 0..64 {
        let elev = (-24.8f64 + 0.4 * e as f64 + 0.2).to_radians();
        for a in 0..450 {
            let az = (-45.0f64 + 0.2 * a as f64).to_radians();
            let r = if elev < -0.001 {
                1.65 / (-elev).tan()
            } else {
                60.0
            };
            if r > 79.0 {
                continue;
            }
            let (x, y, z) = (
                r * az.cos(),
                r * az.sin(),
                if elev < -0.001 { -1.65 } else { r * elev.tan() },
            );
            pts.push([x as f32, y as f32, z as f32, 0.5]);
        }
    }
    std::fs::write(dir.join("calib.txt"), CALIB).unwrap();
    plpp::kitti::write_scan(&dir.join("scan.bin"), &pts).unwrap();
    image::RgbImage::from_fn(1242, 375, |x, y| {
        image::Rgb([(x % 256) as u8, (y % 256) as u8, 128])
    })
    .save(dir.join("left.png"))
    .unwrap();
}

#[test]
fn sparsify_project_stats_correct() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    write_frame(d);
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

    // A dense "stereo" map of the ground plane, 5% too far: stats see it.
    let calib = plpp::kitti::parse_object_calib("calib", CALIB).unwrap();
    let data = (0..1242 * 375)
        .map(|i| {
            let ray = calib.image_to_rect((i % 1242) as f64, (i / 1242) as f64, 1.0);
            let z = if ray[1] > 0.01 { 1.65 / ray[1] } else { 0.0 };
            if z < 90.0 {
                (z * 1.05) as f32
            } else {
                0.0
            }
        })
        .collect();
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
    // 5% of the plane's depth, blurred by rounding LiDAR points to pixels
    // where the ground's depth changes fast between rows (measured 4.4%).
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
            // Where the four beams hit this ground (43 and 67 m) and around.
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
