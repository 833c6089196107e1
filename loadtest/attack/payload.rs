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

const BOUNDARY: &str = "plppattackboundary";

/// The multipart body of `req` for `POST /v1/estimate`.
fn multipart(req: &pb::EstimateRequest) -> Vec<u8> {
    let largest = req
        .options
        .as_ref()
        .and_then(|o| o.outputs.as_ref())
        .is_some_and(|o| o.points);
    let options = if largest {
        r#"{"outputs":{"depth":true,"depth_format":"float32","points":true}}"#
    } else {
        "{}"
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
    part("options", None, options.as_bytes());
    body.extend_from_slice(format!("--{BOUNDARY}--\r\n").as_bytes());
    body
}

/// `req` as one raw HTTP/1.1 `POST /v1/estimate` (keep-alive).
pub(crate) fn rest_raw(req: &pb::EstimateRequest) -> Vec<u8> {
    let body = multipart(req);
    let mut out = format!(
        "POST /v1/estimate HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary={BOUNDARY}\r\nContent-Length: {}\r\n\r\n",
        body.len()
    )
    .into_bytes();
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
