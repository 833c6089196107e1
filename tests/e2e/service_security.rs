//! TLS and bearer-token authentication on both listeners, with a
//! certificate made at test time (rcgen): REST over HTTPS and gRPC over
//! TLS serve a real request; a plain-text client is refused; requests
//! without the token get 401 / UNAUTHENTICATED while the health endpoints
//! stay open (unless configured closed); a renewed certificate and a
//! rotated token file take effect without a restart; the relabeler's remote engine
//! connects with a CA and a token; bad TLS or token files stop the server
//! at start with the file named.

use crate::support;

use std::path::{Path, PathBuf};
use std::time::Duration;

use plpp::api::client::{ClientSettings, Connector};
use plpp::api::proto as pb;
use plpp::stereo::fake::FakeSettings;
use support::*;

const TOKEN: &str = "s3cr3t-token-0123456789";

struct Secrets {
    _dir: tempfile::TempDir,
    cert: PathBuf,
    key: PathBuf,
    tokens: PathBuf,
    cert_pem: String,
}

fn secrets() -> Secrets {
    let dir = tempfile::tempdir().unwrap();
    let rcgen::CertifiedKey { cert, signing_key } =
        rcgen::generate_simple_self_signed(vec!["localhost".to_string()]).unwrap();
    let cert_pem = cert.pem();
    let p = |n: &str| dir.path().join(n);
    std::fs::write(p("cert.pem"), &cert_pem).unwrap();
    std::fs::write(p("key.pem"), signing_key.serialize_pem()).unwrap();
    // two tokens: rotation keeps the old one valid while clients move
    std::fs::write(
        p("tokens"),
        format!("# rotated 15 Dec\nold-token-abcdefghijklmnop\n{TOKEN}\n"),
    )
    .unwrap();
    Secrets {
        cert: p("cert.pem"),
        key: p("key.pem"),
        tokens: p("tokens"),
        cert_pem,
        _dir: dir,
    }
}

fn https_client(ca_pem: &str) -> reqwest::Client {
    reqwest::Client::builder()
        .add_root_certificate(reqwest::Certificate::from_pem(ca_pem.as_bytes()).unwrap())
        .build()
        .unwrap()
}

/// A gRPC client over TLS to `localhost:port`, trusting the CA in `ca`.
async fn tls_client(port: u16, ca: &Path) -> plpp::api::client::Client {
    Connector::new(ClientSettings {
        tls_ca: Some(ca.to_path_buf()),
        ..Default::default()
    })
    .unwrap()
    .connect(&format!("https://localhost:{port}"))
    .await
    .expect("TLS connect")
}

#[tokio::test]
async fn both_listeners_serve_over_tls_and_refuse_plain_text() {
    let s = secrets();
    let server = start_fake(FakeSettings::default(), |c| {
        c.tls_cert = Some(s.cert.clone());
        c.tls_key = Some(s.key.clone());
    })
    .await;
    let http_port = server.http_addr.port();
    let f = synthetic_frame_sized(320, 96);

    // REST over HTTPS: health and a real estimate
    let https = https_client(&s.cert_pem);
    let base = format!("https://localhost:{http_port}");
    let r = https.get(format!("{base}/readyz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let r = post_form(&https, &format!("{base}/v1/estimate"), form(&f, true, None)).await;
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
    // plain HTTP to the TLS port gets no HTTP answer
    let plain = reqwest::Client::new()
        .get(format!("http://localhost:{http_port}/readyz"))
        .send()
        .await;
    assert!(plain.is_err(), "plain text served: {plain:?}");
    // a client that does not trust the certificate fails the handshake
    let untrusting = reqwest::Client::builder()
        .tls_built_in_root_certs(false)
        .build()
        .unwrap()
        .get(format!("{base}/readyz"))
        .send()
        .await;
    assert!(untrusting.is_err());

    // gRPC over TLS (ALPN h2)
    let mut client = tls_client(server.grpc_addr.port(), &s.cert).await;
    let info = client
        .get_model_info(pb::GetModelInfoRequest {})
        .await
        .unwrap()
        .into_inner();
    assert!(!info.name.is_empty());
    let out = client
        .estimate(estimate_request(&f, true))
        .await
        .unwrap()
        .into_inner();
    assert!(out.timings.is_some());
    // a plain-text gRPC client cannot talk to it
    let plain = Connector::plain()
        .connect(&server.grpc_addr.to_string())
        .await
        .map(|mut c| async move { c.get_model_info(pb::GetModelInfoRequest {}).await });
    match plain {
        Err(_) => {}
        Ok(call) => assert!(call.await.is_err()),
    }
    server.shutdown();
    server.wait().await.unwrap();
}

#[tokio::test]
async fn requests_need_the_token_and_health_stays_open() {
    let s = secrets();
    let server = start_fake(FakeSettings::default(), |c| {
        c.auth_token_file = Some(s.tokens.clone());
    })
    .await;
    let http = reqwest::Client::new();
    let base = format!("http://{}", server.http_addr);
    let f = synthetic_frame_sized(320, 96);

    for (auth, want) in [
        (None, "missing"),
        (Some("Bearer wrong-token-0123456789"), "not accepted"),
        (Some(TOKEN), "not a 'Bearer"),
    ] {
        let mut req = http.get(format!("{base}/v1/model"));
        if let Some(a) = auth {
            req = req.header("authorization", a);
        }
        let r = req.send().await.unwrap();
        assert_eq!(r.status(), 401);
        assert_eq!(r.headers()["www-authenticate"], "Bearer");
        let body: serde_json::Value = r.json().await.unwrap();
        assert_eq!(body["error"]["code"], "UNAUTHENTICATED");
        let msg = body["error"]["message"].as_str().unwrap();
        assert!(msg.contains(want), "{msg}");
    }
    // refused before the body is read, and the refusal reaches a client
    // still uploading a large body
    let r = post_form(&http, &format!("{base}/v1/estimate"), form(&f, true, None)).await;
    assert_eq!(r.status(), 401);
    let addr = server.http_addr;
    let status =
        tokio::task::spawn_blocking(move || slow_upload_status(addr, "/v1/estimate", "", 16 << 20))
            .await
            .unwrap();
    assert_eq!(status, Ok(401), "the 401 reaches a client still uploading");
    // metrics are not health: closed
    let r = http.get(format!("{base}/metrics")).send().await.unwrap();
    assert_eq!(r.status(), 401);
    for path in ["/healthz", "/readyz"] {
        let r = http.get(format!("{base}{path}")).send().await.unwrap();
        assert_eq!(r.status(), 200, "{path}");
    }
    for token in [TOKEN, "old-token-abcdefghijklmnop"] {
        let r = http
            .post(format!("{base}/v1/estimate"))
            .bearer_auth(token)
            .multipart(form(&f, true, None))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
    }
    let m = support::metrics_with_token(&http, &base, TOKEN).await;
    assert!(metric(&m, "plpp_auth_refused_total{reason=\"missing\"}") >= 2.0);

    // gRPC: UNAUTHENTICATED without the token, served with it, health open
    let mut client = grpc_client(server.grpc_addr).await;
    let e = client
        .get_model_info(pb::GetModelInfoRequest {})
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::Unauthenticated);
    assert!(e.message().contains("missing"), "{}", e.message());
    let mut with_token = Connector::new(ClientSettings {
        token: Some(TOKEN.into()),
        ..Default::default()
    })
    .unwrap()
    .connect(&server.grpc_addr.to_string())
    .await
    .unwrap();
    assert!(with_token
        .estimate(estimate_request(&f, true))
        .await
        .is_ok());
    let health =
        tonic_health::pb::health_client::HealthClient::new(grpc_channel(server.grpc_addr).await)
            .check(tonic_health::pb::HealthCheckRequest {
                service: String::new(),
            })
            .await;
    assert!(health.is_ok(), "{health:?}");
    server.shutdown();
    server.wait().await.unwrap();

    // health closed too when configured so
    let server = start_fake(FakeSettings::default(), |c| {
        c.auth_token = Some(TOKEN.to_string());
        c.auth_health_open = false;
    })
    .await;
    let r = http
        .get(format!("http://{}/readyz", server.http_addr))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);
    server.shutdown();
    server.wait().await.unwrap();
}

#[tokio::test]
async fn a_renewed_certificate_serves_new_connections_without_a_restart() {
    let s = secrets();
    let server = start_fake(FakeSettings::default(), |c| {
        c.tls_cert = Some(s.cert.clone());
        c.tls_key = Some(s.key.clone());
        c.tls_reload_s = 1;
    })
    .await;
    let url = format!("https://localhost:{}/readyz", server.http_addr.port());
    // a new client each time: a new connection, a new handshake
    let ok = |ca: String| {
        let url = url.clone();
        async move {
            https_client(&ca)
                .get(&url)
                .send()
                .await
                .is_ok_and(|r| r.status() == 200)
        }
    };
    assert!(ok(s.cert_pem.clone()).await);
    // renewal: a new key and certificate, each written aside and renamed
    // in, the key first (a moment where the two do not fit)
    let rcgen::CertifiedKey { cert, signing_key } =
        rcgen::generate_simple_self_signed(vec!["localhost".to_string()]).unwrap();
    let new_pem = cert.pem();
    let swap = |path: &PathBuf, text: &str| {
        let aside = path.with_extension("new");
        std::fs::write(&aside, text).unwrap();
        std::fs::rename(&aside, path).unwrap();
    };
    swap(&s.key, &signing_key.serialize_pem());
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert!(
        ok(s.cert_pem.clone()).await,
        "a key that does not fit keeps the old pair"
    );
    swap(&s.cert, &new_pem);
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while !ok(new_pem.clone()).await {
        assert!(
            std::time::Instant::now() < deadline,
            "the renewed certificate was not served within 10 s"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert!(
        !ok(s.cert_pem.clone()).await,
        "the old certificate is no longer served"
    );
    // the certificate file now holds the renewed certificate
    let mut client = tls_client(server.grpc_addr.port(), &s.cert).await;
    assert!(client
        .get_model_info(pb::GetModelInfoRequest {})
        .await
        .is_ok());
    // a broken file is refused and the certificate in use stays
    swap(&s.cert, "not a certificate\n");
    tokio::time::sleep(Duration::from_millis(2500)).await;
    assert!(ok(new_pem.clone()).await);
    server.shutdown();
    server.wait().await.unwrap();
}

#[tokio::test]
async fn a_rotated_token_file_takes_effect_without_a_restart() {
    let s = secrets();
    let server = start_fake(FakeSettings::default(), |c| {
        c.auth_token_file = Some(s.tokens.clone());
        c.auth_reload_s = 1;
    })
    .await;
    let http = reqwest::Client::new();
    let url = format!("http://{}/v1/model", server.http_addr);
    let status = |token: &'static str| {
        let req = http.get(&url).bearer_auth(token);
        async move { req.send().await.unwrap().status().as_u16() }
    };
    assert_eq!(status(TOKEN).await, 200);
    let new = "rotated-token-0123456789";
    // written aside and renamed in, as a secret volume swaps its files
    let aside = s.tokens.with_extension("new");
    std::fs::write(&aside, format!("{new}\n")).unwrap();
    std::fs::rename(&aside, &s.tokens).unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while status(new).await != 200 {
        assert!(
            std::time::Instant::now() < deadline,
            "the new token was not accepted within 10 s"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert_eq!(status(TOKEN).await, 401, "the removed token is refused");
    // a bad file is refused and the tokens in use stay
    std::fs::write(&aside, "short\n").unwrap();
    std::fs::rename(&aside, &s.tokens).unwrap();
    tokio::time::sleep(Duration::from_millis(2500)).await;
    assert_eq!(status(new).await, 200);
    server.shutdown();
    server.wait().await.unwrap();
}

#[tokio::test]
async fn the_relabelers_remote_engine_connects_with_a_ca_and_a_token() {
    use plpp::relabel::remote::{Remote, RemoteSettings};
    let s = secrets();
    let server = start_fake(FakeSettings::default(), |c| {
        c.tls_cert = Some(s.cert.clone());
        c.tls_key = Some(s.key.clone());
        c.auth_token_file = Some(s.tokens.clone());
    })
    .await;
    let addr = format!("https://localhost:{}", server.grpc_addr.port());
    let settings = |ca: Option<PathBuf>, token: Option<&str>| RemoteSettings {
        servers: vec![addr.clone()],
        in_flight_per_server: 1,
        deadline: std::time::Duration::from_secs(20),
        max_backoff: std::time::Duration::from_secs(1),
        client: plpp::api::client::ClientSettings {
            tls_ca: ca,
            token: token.map(str::to_string),
            ..Default::default()
        },
    };
    // the server's own token file serves the client: its first token
    let first = plpp::api::client::read_token_file(&s.tokens).unwrap();
    assert_eq!(first, "old-token-abcdefghijklmnop");
    let ok = settings(Some(s.cert.clone()), Some(first.as_str()));
    let no_token = settings(Some(s.cert.clone()), None);
    let no_ca = settings(None, Some(TOKEN));
    // Remote::connect runs its own runtime: off this one's threads
    let (ok, no_token, no_ca) = tokio::task::spawn_blocking(move || {
        (
            Remote::connect(ok).map(|r| r.model().name.clone()),
            Remote::connect(no_token).err().map(|e| e.to_string()),
            Remote::connect(no_ca).err().map(|e| e.to_string()),
        )
    })
    .await
    .unwrap();
    assert!(!ok.unwrap().is_empty());
    let no_token = no_token.expect("refused without a token");
    assert!(no_token.contains("missing"), "{no_token}");
    // without --server-ca the system's roots are trusted, and the test
    // certificate is in none of them: refused, the error says why and what to do
    let no_ca = no_ca.expect("a self-signed server is not trusted without --server-ca");
    assert!(
        no_ca.contains("certificate") && no_ca.contains("--server-ca"),
        "{no_ca}"
    );
    server.shutdown();
    server.wait().await.unwrap();
}

#[tokio::test]
async fn bad_tls_or_token_files_stop_the_start_naming_the_file() {
    let s = secrets();
    let dir = tempfile::tempdir().unwrap();
    let garbage = dir.path().join("garbage.pem");
    std::fs::write(&garbage, "not a certificate").unwrap();
    let short = dir.path().join("short");
    std::fs::write(&short, "abc\n").unwrap();
    type Tweak<'a> = Box<dyn Fn(&mut plpp::server::Config) + 'a>;
    let cases: Vec<(Tweak, String)> = vec![
        (
            Box::new(|c| {
                c.tls_cert = Some(garbage.clone());
                c.tls_key = Some(s.key.clone());
            }),
            "garbage.pem".into(),
        ),
        (
            Box::new(|c| {
                c.tls_cert = Some(s.cert.clone());
                c.tls_key = Some(dir.path().join("absent.pem"));
            }),
            "absent.pem".into(),
        ),
        (
            Box::new(|c| c.auth_token_file = Some(short.clone())),
            "at least 16".into(),
        ),
    ];
    for (tweak, want) in cases {
        let mut c = plpp::server::Config::from_env();
        c.grpc_addr = "127.0.0.1:0".parse().unwrap();
        c.http_addr = "127.0.0.1:0".parse().unwrap();
        tweak(&mut c);
        let backend = Box::new(plpp::stereo::fake::FakeBackend::new(FakeSettings::default()));
        let e = plpp::server::start_with(&c, backend)
            .await
            .err()
            .expect("refused");
        assert!(e.to_string().contains(&want), "{e}");
    }
}
