//! Message size limits: over the configured limit is a clear error on both
//! front ends (here with a 3 MiB limit; the default is 64 MiB).

use crate::support;

use serde_json::Value;

#[tokio::test]
async fn over_the_message_limit_is_a_clear_error() {
    let s = support::start_fake(Default::default(), |c| c.max_message_mb = 3).await;
    let f = support::synthetic_frame(); // 2 x 0.8 MB of PNGs + a 1.9 MB scan: 3.5 MB
    let mut client = support::grpc_client(s.grpc_addr).await;
    let e = client
        .estimate(support::estimate_request(&f, true))
        .await
        .unwrap_err();
    assert!(
        e.message().contains("message length too large"),
        "{:?}: {}",
        e.code(),
        e.message()
    );
    let r = reqwest::Client::new()
        .post(format!("http://{}/v1/estimate", s.http_addr))
        .multipart(support::form(&f, true, None))
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    let j: Value = r.json().await.unwrap();
    assert_eq!(status, 400, "{j}");
    assert_eq!(j["error"]["field"], "body", "{j}");
    assert!(
        j["error"]["message"]
            .as_str()
            .unwrap()
            .contains("max-message-mb"),
        "{j}"
    );
    // under the limit the same server answers
    let r = reqwest::Client::new()
        .post(format!("http://{}/v1/estimate", s.http_addr))
        .multipart(support::form(&f, false, None))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    s.shutdown();
    s.wait().await.unwrap();
}

/// A 192-byte `.npy` whose header claims a (200000, 200000) float32 array.
fn lying_npy() -> Vec<u8> {
    let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (200000, 200000), }";
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    let pad = 192 - 10 - header.len() - 1;
    b.extend_from_slice(&((header.len() + pad + 1) as u16).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    b.extend(std::iter::repeat_n(b' ', pad));
    b.push(b'\n');
    assert_eq!(b.len(), 192);
    b
}

#[tokio::test]
async fn a_tiny_npy_claiming_a_huge_shape_is_refused_and_the_server_keeps_serving() {
    use reqwest::multipart::Part;
    let s = support::start_fake(Default::default(), |_| {}).await;
    let f = support::synthetic_frame();
    let http = reqwest::Client::new();
    let base = format!("http://{}", s.http_addr);
    // REST /v1/correct: the depth map
    let form = support::correct_form(&f, &lying_npy());
    // REST /v1/estimate: the sparse LiDAR depth map
    let form2 = support::form(&f, false, None)
        .part("lidar_depth", Part::bytes(lying_npy()).file_name("l.npy"));
    for (path, form, field) in [("correct", form, "depth"), ("estimate", form2, "lidar")] {
        let r = http
            .post(format!("{base}/v1/{path}"))
            .multipart(form)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 400, "{path}");
        let j: Value = r.json().await.unwrap();
        assert_eq!(j["error"]["field"], field, "{j}");
        assert!(
            j["error"]["message"]
                .as_str()
                .unwrap()
                .contains("160000000000"),
            "{j}"
        );
    }
    // gRPC Correct
    let mut client = support::grpc_client(s.grpc_addr).await;
    let e = client
        .correct(support::correct_request(&f, lying_npy()))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
    assert!(e.message().starts_with("invalid depth"), "{}", e.message());
    // and the same server still answers a good request
    let r = http
        .post(format!("{base}/v1/estimate"))
        .multipart(support::form(&f, false, None))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    s.shutdown();
    s.wait().await.unwrap();
}
