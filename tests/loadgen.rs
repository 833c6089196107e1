//! The load generator (`loadtest/loadgen`, included by path as the
//! attack suite is in `tests/attacks.rs`) against a fake-backend server:
//! it reads a token file as the server does (a `#` comment first is
//! skipped, not sent as the token), over gRPC and REST; and it reports the
//! server's batches and overhead, closed loop by requests per client and
//! open loop by rate.

mod support;

#[allow(dead_code)]
#[path = "../loadtest/loadgen/mod.rs"]
mod loadgen;

use clap::Parser;
use loadgen::args::Args;
use loadgen::report::Report;
use plpp::stereo::fake::FakeSettings;

const TOKEN: &str = "loadgen-token-0123456789";

fn args(extra: &[&str]) -> Args {
    let base = [
        "loadgen", "--call", "estimate", "--no-gdc", "--json", "--warmup", "0",
    ];
    Args::parse_from(base.iter().chain(extra))
}

fn codes(reports: &[Report]) -> Vec<String> {
    reports.iter().map(|r| format!("{:?}", r.codes)).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_file_with_a_comment_first_authenticates_over_grpc_and_rest() {
    let dir = tempfile::tempdir().unwrap();
    let tokens = dir.path().join("tokens");
    std::fs::write(
        &tokens,
        format!("# the server's tokens, rotated today\n\n{TOKEN}\n"),
    )
    .unwrap();
    let server = support::start_fake(FakeSettings::default(), |c| {
        c.auth_token_file = Some(tokens.clone());
    })
    .await;
    let token_file = tokens.to_str().unwrap();
    for (protocol, addr) in [("grpc", server.grpc_addr), ("rest", server.http_addr)] {
        let addr = addr.to_string();
        let a = args(&[
            "--target",
            &addr,
            "--protocol",
            protocol,
            "--token-file",
            token_file,
            "--clients",
            "1",
            "--requests",
            "2",
        ]);
        let reports = loadgen::runs(&a, addr.clone(), None).await;
        assert_eq!(reports.len(), 1);
        let r = &reports[0];
        assert_eq!(
            (r.sent, r.codes.get("OK").copied()),
            (2, Some(2)),
            "{protocol}: {:?}",
            codes(&reports)
        );
    }
    server.shutdown();
    server.wait().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn closed_and_open_loops_report_the_servers_batches_and_overhead() {
    let server = support::start_fake(FakeSettings::default(), |_| {}).await;
    let addr = server.grpc_addr.to_string();
    let a = args(&[
        "--target",
        &addr,
        "--clients",
        "1,2",
        "--requests-per-client",
        "2",
        "--rate",
        "5",
        "--duration-s",
        "2",
    ]);
    let reports = loadgen::runs(&a, addr.clone(), None).await;
    let sent: Vec<usize> = reports.iter().map(|r| r.sent).collect();
    // closed loop: 2 per client; the open loop is bounded by its 2 s
    assert_eq!(&sent[..2], &[2, 4], "{:?}", codes(&reports));
    assert!(sent[2] > 0);
    for r in &reports {
        assert_eq!(r.lost, 0);
        assert_eq!(r.codes.get("OK"), Some(&r.sent), "{:?}", r.codes);
        // every OK answer ran in a model batch of at least one
        assert!(r.mean_batch.is_some_and(|b| b >= 1.0), "{:?}", r.mean_batch);
        let overhead = r.overhead_p50.expect("the server's timings");
        assert!((0.0..=1.0).contains(&overhead), "{overhead}");
    }
    server.shutdown();
    server.wait().await.unwrap();
}
