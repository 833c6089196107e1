//! The attack suite (`loadtest/attack`, `loadgen attack`) in its short
//! form: every class for a few seconds against the tiny model, each
//! against a fresh `plpp serve` process with a small connection limit and
//! response budget. Every honest health check must answer within 1 s,
//! readiness must hold, the server's peak RSS must stay within a bound,
//! so must the memory the attack's connections pin (the RSS with them
//! open, the work they caused done, less the RSS once they closed), and
//! each class's own expectation (GOAWAY codes, refusal codes) must hold.
//!
//! `PLPP_ATTACK_SERVER_BIN` runs the suite against another build of
//! `plpp` (its settings go as `PLPP_*` variables, which an older build
//! ignores where it does not know them); `PLPP_ATTACK_CLASSES` (names,
//! comma-separated) runs only those classes.

mod support;

#[allow(dead_code)]
#[path = "../loadtest/attack/mod.rs"]
mod attack;

use attack::server::Spawn;
use attack::{Bounds, Class, Scale, Under};

/// The connection limit of the servers under attack (the attack holds a
/// quarter more connections than this).
const MAX_CONNECTIONS: usize = 64;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_attack_class_in_short() {
    if !support::ort("every_attack_class_in_short") {
        return;
    }
    let bin = std::env::var_os("PLPP_ATTACK_SERVER_BIN").map_or_else(
        || env!("CARGO_BIN_EXE_plpp").into(),
        std::path::PathBuf::from,
    );
    let env = [
        ("PLPP_BACKEND", "ort".to_string()),
        ("PLPP_INTRA_OP_THREADS", "1".into()),
        ("PLPP_GDC_WORKERS", "1".into()),
        ("PLPP_MAX_CONNECTIONS", MAX_CONNECTIONS.to_string()),
        // Requests waiting hold their inputs (~8 MB for a KITTI-sized
        // frame): a short queue keeps that part of the RSS small, so that
        // the bound sees the responses.
        ("PLPP_QUEUE_CAPACITY", "8".into()),
        // The gzip bomb of the short scale (64 MiB) is 4x this.
        ("PLPP_MAX_MESSAGE_MB", "16".into()),
        ("PLPP_RESPONSE_BUDGET_MB", "32".into()),
        // The upload classes' 48 full frames (~3.4 MB each) do not fit.
        ("PLPP_REQUEST_BUDGET_MB", "64".into()),
        ("PLPP_WRITE_TIMEOUT_S", "2".into()),
        // glibc's arenas are trimmed every 100 ms instead of every 5 s, so
        // that the RSS is what the server holds, not what it recently
        // freed: the bound is on memory pinned by an attack.
        ("PLPP_MALLOC_TRIM_MS", "100".into()),
    ];
    let mut under = Under::Spawn(Spawn {
        bin,
        model: support::tiny_model(),
        env: env
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect(),
    });
    let bounds = Bounds {
        health_max_s: 1.0,
        rss_growth_mib: 600.0,
        pinned_mib: 64.0,
    };
    eprintln!("{}", attack::HEADER);
    let classes: Vec<Class> = match std::env::var("PLPP_ATTACK_CLASSES") {
        Ok(names) => names
            .split(',')
            .map(|n| <Class as clap::ValueEnum>::from_str(n, true).expect("a class name"))
            .collect(),
        Err(_) => Class::ALL.to_vec(),
    };
    let reports = attack::suite(&mut under, &classes, Scale::short(MAX_CONNECTIONS), |r| {
        eprintln!("{}", attack::row(r, &bounds))
    })
    .await
    .expect("the servers start");
    let failed: Vec<String> = reports
        .iter()
        .filter_map(|r| {
            let f = r.failures(&bounds);
            (!f.is_empty()).then(|| {
                format!(
                    "{}: {}\n{}",
                    r.class.name(),
                    f.join("; "),
                    serde_json::to_string(r).unwrap_or_default()
                )
            })
        })
        .collect();
    assert!(failed.is_empty(), "classes failed:\n{}", failed.join("\n"));
}
