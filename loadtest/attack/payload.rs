//! The requests the suite sends: a small frame for the honest clients, a
//! KITTI-sized one that asks for the largest response (float32 depth and
//! the point cloud) for the slow readers, as gRPC messages and as raw
//! HTTP/1.1 requests.

use std::net::SocketAddr;
use std::time::Duration;

use plpp::api::proto as pb;

/// An Estimate request for the synthetic scene at `width` x `height`;
/// `largest`: float32 depth and every point come back.
pub(crate) fn estimate(width: usize, height: usize, largest: bool) -> pb::EstimateRequest {
    let f = plpp::synthetic::render_frame(width, height).expect("synthetic frame");
    let image = |png: Vec<u8>| pb::Image {
        kind: Some(pb::image::Kind::Encoded(png)),
    };
    let outputs = largest.then(|| pb::OutputOptions {
        depth: Some(true),
        points: true,
        depth_format: pb::DepthFormat::Float32.into(),
        ..Default::default()
    });
    pb::EstimateRequest {
        left: Some(image(f.left.to_png().expect("png"))),
        right: Some(image(f.right.to_png().expect("png"))),
        calib: Some(pb::Calibration {
            kind: Some(pb::calibration::Kind::KittiText(f.calib.clone())),
        }),
        options: Some(pb::Options {
            outputs,
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// The bundled KITTI frame 050004 (`tests/data/kitti`: two PNGs, its
/// calibration and its 64-beam scan) asking for float32 depth, corrected
/// depth and the whole cloud: a full frame's upload, and the largest
/// response.
pub(crate) fn full_frame() -> pb::EstimateRequest {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/kitti");
    let read = |file: &str| {
        std::fs::read(format!("{dir}/{file}")).expect("the bundled frame 050004 (tests/data/kitti)")
    };
    let image = |png: Vec<u8>| pb::Image {
        kind: Some(pb::image::Kind::Encoded(png)),
    };
    pb::EstimateRequest {
        left: Some(image(read("image_2/050004.png"))),
        right: Some(image(read("image_3/050004.png"))),
        calib: Some(pb::Calibration {
            kind: Some(pb::calibration::Kind::KittiText(
                String::from_utf8_lossy(&read("calib/050004.txt")).into_owned(),
            )),
        }),
        lidar: Some(pb::Lidar {
            kind: Some(pb::lidar::Kind::Points(read("velodyne/050004.bin"))),
        }),
        options: Some(pb::Options {
            outputs: Some(pb::OutputOptions {
                depth: Some(true),
                corrected_depth: Some(true),
                points: true,
                depth_format: pb::DepthFormat::Float32.into(),
                ..Default::default()
            }),
            ..Default::default()
        }),
        ..Default::default()
    }
}

fn encoded(img: &Option<pb::Image>) -> &[u8] {
    match img.as_ref().and_then(|i| i.kind.as_ref()) {
        Some(pb::image::Kind::Encoded(b)) => b,
        _ => &[],
    }
}

fn calib_text(req: &pb::EstimateRequest) -> &str {
    match req.calib.as_ref().and_then(|c| c.kind.as_ref()) {
        Some(pb::calibration::Kind::KittiText(t)) => t,
        _ => "",
    }
}

fn lidar_points(req: &pb::EstimateRequest) -> Option<&[u8]> {
    match req.lidar.as_ref().and_then(|l| l.kind.as_ref()) {
        Some(pb::lidar::Kind::Points(b)) => Some(b),
        _ => None,
    }
}

pub(crate) const BOUNDARY: &str = "plppattackboundary";

/// The multipart body of `req` for `POST /v1/estimate`.
pub(crate) fn multipart(req: &pb::EstimateRequest) -> Vec<u8> {
    let outputs = req.options.as_ref().and_then(|o| o.outputs.as_ref());
    let options = match outputs {
        Some(o) if o.points && o.corrected_depth == Some(true) => {
            r#"{"outputs":{"depth":true,"corrected_depth":true,"depth_format":"float32","points":true}}"#
        }
        Some(o) if o.points => {
            r#"{"outputs":{"depth":true,"depth_format":"float32","points":true}}"#
        }
        _ => "{}",
    };
    let mut body = Vec::new();
    let mut part = |name: &str, file: Option<&str>, bytes: &[u8]| {
        body.extend_from_slice(format!("--{BOUNDARY}\r\n").as_bytes());
        let disposition = match file {
            Some(f) => {
                format!("Content-Disposition: form-data; name=\"{name}\"; filename=\"{f}\"\r\n\r\n")
            }
            None => format!("Content-Disposition: form-data; name=\"{name}\"\r\n\r\n"),
        };
        body.extend_from_slice(disposition.as_bytes());
        body.extend_from_slice(bytes);
        body.extend_from_slice(b"\r\n");
    };
    part("left", Some("l.png"), encoded(&req.left));
    part("right", Some("r.png"), encoded(&req.right));
    part("calib", Some("c.txt"), calib_text(req).as_bytes());
    if let Some(scan) = lidar_points(req) {
        part("lidar", Some("scan.bin"), scan);
    }
    part("options", None, options.as_bytes());
    body.extend_from_slice(format!("--{BOUNDARY}--\r\n").as_bytes());
    body
}

/// The raw HTTP/1.1 request head of a `POST /v1/estimate` (keep-alive)
/// whose multipart body is `body_len` bytes.
pub(crate) fn rest_head(body_len: usize) -> Vec<u8> {
    format!(
        "POST /v1/estimate HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary={BOUNDARY}\r\nContent-Length: {body_len}\r\n\r\n"
    )
    .into_bytes()
}

/// `req` as one raw HTTP/1.1 `POST /v1/estimate` (keep-alive).
pub(crate) fn rest_raw(req: &pb::EstimateRequest) -> Vec<u8> {
    let body = multipart(req);
    let mut out = rest_head(body.len());
    out.extend(body);
    out
}

/// `req` over REST on a new connection: `OK` or the error envelope's code.
pub(crate) async fn rest_estimate(
    http: SocketAddr,
    req: &pb::EstimateRequest,
    limit: Duration,
) -> Result<String, String> {
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(0)
        .timeout(limit)
        .build()
        .map_err(|e| e.to_string())?;
    let r = client
        .post(format!("http://{http}/v1/estimate"))
        .header(
            "content-type",
            format!("multipart/form-data; boundary={BOUNDARY}"),
        )
        .header("x-request-timeout-ms", limit.as_millis().to_string())
        .body(multipart(req))
        .send()
        .await
        .map_err(|e| format!("{e}"))?;
    let status = r.status().as_u16();
    let body = r.bytes().await.map_err(|e| format!("{e}"))?;
    if status == 200 {
        return Ok("OK".into());
    }
    let v: Option<serde_json::Value> = serde_json::from_slice(&body).ok();
    Ok(v.and_then(|v| {
        v["error"]["code"]
            .as_str()
            .map(|c| format!("{c} ({status})"))
    })
    .unwrap_or_else(|| format!("HTTP_{status}")))
}
