//! Load generator: closed loop (N clients, each sending its next request
//! when the previous one is answered) or open loop (Poisson arrivals at a
//! fixed rate, whatever the answers), over gRPC or REST, bounded by a
//! request count and/or a duration, against a running server (`--target`)
//! or one it starts in-process on loopback (one after another for each
//! `--max-batch-size`: batching off and on side by side). Reports
//! throughput, p50/p90/p99/max latency, answers by status code, the mean
//! model batch and the service overhead ((latency - model - GDC) /
//! latency, median), as a table or `--json`; with `--sample-pid` also the
//! server's RSS, open file descriptors and p99 per time window (soak
//! runs).
//!
//! ```sh
//! cargo run --release --example loadgen -- --model models/tiny_random.onnx --clients 1,2,4,8 --requests 40
//! cargo run --release --example loadgen -- --model models/tiny_random.onnx --rate 5,10,20 --duration-s 20
//! cargo run --release --example loadgen -- --target 127.0.0.1:8080 --protocol rest --rate 2 --duration-s 60 --json
//! cargo run --release --example loadgen -- --kitti ../shared/kitti/odometry --max-batch-size 1,4 --max-queue-delay-ms 20 --clients 1,2,4,8 --requests-per-client 1
//! cargo run --release --example loadgen -- attack --class all     # the attack suite (attack/mod.rs)
//! ```

#[path = "attack/mod.rs"]
mod attack;
#[path = "loadgen/mod.rs"]
mod loadgen;

use clap::Parser;

fn main() {
    // `loadgen attack ...`: the attack suite, its own flags (attack/mod.rs).
    if std::env::args().nth(1).as_deref() == Some("attack") {
        std::process::exit(attack::main(std::env::args().skip(1)));
    }
    let a = loadgen::args::Args::parse();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("tokio runtime");
    runtime.block_on(loadgen::main_async(a));
}
