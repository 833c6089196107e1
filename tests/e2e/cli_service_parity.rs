//! `plpp correct` and the service's `/v1/correct` take the same correction
//! path: the same inputs and options give byte-identical corrected depth,
//! the frame-level option `self_calibrate` included, and the option
//! changes the output of a frame whose stereo has a disparity offset.

use std::path::Path;
use std::process::Command;

use base64::Engine;
use plpp::depth::DepthMap;

use crate::support;

/// The synthetic scene with stereo depth off by a disparity offset, its
/// files in `dir`.
fn write_frame(dir: &Path) -> support::Frame {
    let f = support::synthetic_frame();
    let scene = plpp::synthetic::render_frame(1241, 376).unwrap();
    let calib = plpp::kitti::parse_object_calib("calib", &scene.calib).unwrap();
    let stereo = plpp::synthetic::disparity_biased(&scene.truth, calib.fb(), 0.8);
    stereo.write(&dir.join("stereo.npy")).unwrap();
    std::fs::write(dir.join("scan.bin"), &f.velodyne).unwrap();
    std::fs::write(dir.join("calib.txt"), &f.calib).unwrap();
    f
}

fn cli_correct(dir: &Path, gdc_options: &str, out: &str) -> DepthMap {
    let p = |n: &str| dir.join(n).to_string_lossy().into_owned();
    let o = Command::new(env!("CARGO_BIN_EXE_plpp"))
        .args([
            "correct",
            "--depth",
            &p("stereo.npy"),
            "--lidar",
            &p("scan.bin"),
        ])
        .args(["--calib", &p("calib.txt"), "--beams", "4", "--out", &p(out)])
        .args(["--gdc-options", gdc_options])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    DepthMap::read(&dir.join(out)).unwrap()
}

async fn service_correct(
    url: &str,
    f: &support::Frame,
    depth: &[u8],
    gdc_options: &str,
) -> Vec<f32> {
    let options = format!(
        r#"{{"simulate_beams": 4, "holdout_fraction": 0, "gdc_options": {gdc_options}, "outputs": {{"depth_format": "float32"}}}}"#
    );
    let form = support::correct_form(f, depth).text("options", options);
    let r = reqwest::Client::new()
        .post(url)
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let j: serde_json::Value = r.json().await.unwrap();
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(j["corrected_depth"]["data"].as_str().unwrap())
        .unwrap();
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[tokio::test]
async fn the_cli_and_the_service_correct_identically_self_calibration_included() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let f = write_frame(dir);
    let depth = std::fs::read(dir.join("stereo.npy")).unwrap();
    let s = support::start_fake(Default::default(), |_| {}).await;
    let url = format!("http://{}/v1/correct", s.http_addr);
    let mut outputs = Vec::new();
    for (name, gdc) in [("plain", "{}"), ("self", r#"{"self_calibrate": true}"#)] {
        let cli = cli_correct(dir, gdc, &format!("{name}.npy"));
        let service = service_correct(&url, &f, &depth, gdc).await;
        assert_eq!(cli.data.len(), service.len(), "{name}");
        let differing = cli
            .data
            .iter()
            .zip(&service)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(differing, 0, "{name}: {differing} pixels differ");
        outputs.push(cli);
    }
    // The rig estimate takes out the offset before GDC: another output.
    let changed = outputs[0]
        .data
        .iter()
        .zip(&outputs[1].data)
        .filter(|(a, b)| a != b)
        .count();
    assert!(changed > 10_000, "self_calibrate changed {changed} pixels");
}
