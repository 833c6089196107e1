//! What the load generator sends: KITTI frames or the synthetic scene,
//! as gRPC requests and as REST multipart parts.

use plpp::api::proto as pb;

use super::args::{Args, CallKind};

/// What one request is, ready to send many times.
pub(crate) struct Payload {
    pub grpc_estimate: pb::EstimateRequest,
    pub grpc_correct: pb::CorrectRequest,
    /// Multipart parts: (name, file name, bytes).
    pub parts: Parts,
}

/// One frame's files: left PNG, right PNG, calibration text, scan and
/// (the synthetic scene only) a depth map as `.npy`.
struct Input {
    left: Vec<u8>,
    right: Vec<u8>,
    calib: String,
    scan: Vec<u8>,
    depth: Option<Vec<u8>>,
}

/// The first 16 frames of a KITTI folder (object layout).
fn kitti_inputs(k: &std::path::Path) -> Vec<Input> {
    let ds = plpp::kitti::Dataset::new(k);
    let ids = ds.frame_ids().expect("KITTI frame ids");
    ids.into_iter()
        .take(16)
        .map(|id| {
            let read = |d: &str, ext: &str| {
                std::fs::read(k.join(d).join(format!("{id}.{ext}"))).expect("KITTI file")
            };
            Input {
                left: read("image_2", "png"),
                right: read("image_3", "png"),
                calib: String::from_utf8(read("calib", "txt")).expect("calibration text"),
                scan: read("velodyne", "bin"),
                depth: None,
            }
        })
        .collect()
}

/// The synthetic scene at KITTI's size, with a disparity-biased depth map
/// for `correct`.
fn synthetic_input() -> Input {
    let f = plpp::synthetic::render_frame(1241, 376).expect("synthetic frame");
    let calib = plpp::kitti::parse_object_calib("calib", &f.calib).expect("calibration");
    let depth = plpp::synthetic::disparity_biased(&f.truth, calib.fb(), 0.5);
    Input {
        left: f.left.to_png().expect("png"),
        right: f.right.to_png().expect("png"),
        calib: f.calib.clone(),
        scan: f.scan_bytes(),
        depth: Some(depth.to_npy()),
    }
}

/// The requests of a run: KITTI frames for `estimate` with `--kitti`,
/// else (and always for `correct`, which needs a depth map) the
/// synthetic scene.
pub(crate) fn payloads(a: &Args) -> Vec<Payload> {
    let mut inputs = a.kitti.as_deref().map(kitti_inputs).unwrap_or_default();
    if a.kitti.is_none() || a.call == CallKind::Correct {
        inputs.push(synthetic_input());
    }
    inputs
        .into_iter()
        .filter(|i| a.call == CallKind::Estimate || i.depth.is_some())
        .map(|i| payload(a.call, !a.no_gdc, i))
        .collect()
}

type Parts = Vec<(&'static str, Option<&'static str>, Vec<u8>)>;

fn multipart(call: CallKind, gdc: bool, i: &Input) -> Parts {
    let options_estimate = format!(
        r#"{{"gdc":{gdc},"simulate_beams":4,"outputs":{{"depth":false,"corrected_depth":false}}}}"#
    );
    let options_correct = r#"{"outputs":{"corrected_depth":false}}"#;
    let mut parts = Vec::new();
    match call {
        CallKind::Estimate => {
            parts.push(("left", Some("l.png"), i.left.clone()));
            parts.push(("right", Some("r.png"), i.right.clone()));
            parts.push(("options", None, options_estimate.into_bytes()));
        }
        CallKind::Correct => {
            parts.push(("depth", Some("d.npy"), i.depth.clone().unwrap_or_default()));
            parts.push(("options", None, options_correct.as_bytes().to_vec()));
        }
    }
    parts.push(("calib", Some("c.txt"), i.calib.clone().into_bytes()));
    parts.push(("lidar", Some("s.bin"), i.scan.clone()));
    parts
}

fn payload(call: CallKind, gdc: bool, i: Input) -> Payload {
    let parts = multipart(call, gdc, &i);
    let image = |b: Vec<u8>| pb::Image {
        kind: Some(pb::image::Kind::Encoded(b)),
    };
    let calib = pb::Calibration {
        kind: Some(pb::calibration::Kind::KittiText(i.calib)),
    };
    let lidar = pb::Lidar {
        kind: Some(pb::lidar::Kind::Points(i.scan)),
    };
    Payload {
        grpc_estimate: pb::EstimateRequest {
            left: Some(image(i.left)),
            right: Some(image(i.right)),
            calib: Some(calib.clone()),
            lidar: Some(lidar.clone()),
            options: Some(pb::Options {
                gdc: Some(gdc),
                simulate_beams: 4,
                outputs: Some(pb::OutputOptions {
                    depth: Some(false),
                    corrected_depth: Some(false),
                    ..Default::default()
                }),
                ..Default::default()
            }),
            ..Default::default()
        },
        grpc_correct: pb::CorrectRequest {
            depth: Some(pb::DepthMap {
                data: i.depth.unwrap_or_default(),
                ..Default::default()
            }),
            calib: Some(calib),
            lidar: Some(lidar),
            options: Some(pb::Options {
                outputs: Some(pb::OutputOptions {
                    corrected_depth: Some(false),
                    ..Default::default()
                }),
                ..Default::default()
            }),
            ..Default::default()
        },
        parts,
    }
}
