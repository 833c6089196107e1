//! Message size limits: over the configured limit is a clear error on both
//! front ends (here with a 3 MiB limit; the default is 64 MiB).

mod support;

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
