//! Load test: throughput and latency (p50, p99) at several client
//! concurrencies, with batching off (max batch 1) and on, against an
//! in-process server on loopback (gRPC), plus the service overhead at one
//! request in flight: (client latency - model time - GDC time) / latency.
//!
//! ```sh
//! cargo run --release --example loadtest -- --model models/tiny_random.onnx --requests 8
//! cargo run --release --example loadtest -- --requests 1 --concurrency 1,2,4,8   # real model: slow
//! ```
//! Each client sends its requests one after another (frames of
//! ../shared/kitti/odometry, round robin, with their LiDAR, 4 beams, GDC on).

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use plpp::api::proto as pb;
use plpp::server::Config;

#[derive(Parser)]
struct Args {
    /// Model [default: the built-in default, PSMNet].
    #[arg(long)]
    model: Option<PathBuf>,
    /// KITTI folder (object layout).
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/kitti/odometry"))]
    kitti: PathBuf,
    /// Client counts to run.
    #[arg(long, default_value = "1,2,4,8", value_delimiter = ',')]
    concurrency: Vec<usize>,
    /// Requests per client at each concurrency.
    #[arg(long, default_value_t = 4)]
    requests: usize,
    /// Max batch size of the "batching on" server.
    #[arg(long, default_value_t = 4)]
    batch: usize,
    /// Max queue delay (ms) of the "batching on" server.
    #[arg(long, default_value_t = 20)]
    delay_ms: u64,
    /// Stereo runtime threads (0 = one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Stereo backend: ort, openvino or auto.
    #[arg(long, value_enum, default_value_t = plpp::stereo::BackendChoice::Ort)]
    backend: plpp::stereo::BackendChoice,
    /// Run only this mode: off or on.
    #[arg(long)]
    only: Option<String>,
    /// Without GDC (model only).
    #[arg(long)]
    no_gdc: bool,
}

fn request(kitti: &std::path::Path, id: &str, gdc: bool) -> pb::EstimateRequest {
    let read =
        |d: &str, ext: &str| std::fs::read(kitti.join(d).join(format!("{id}.{ext}"))).unwrap();
    pb::EstimateRequest {
        request_id: id.into(),
        left: Some(pb::Image {
            kind: Some(pb::image::Kind::Encoded(read("image_2", "png"))),
        }),
        right: Some(pb::Image {
            kind: Some(pb::image::Kind::Encoded(read("image_3", "png"))),
        }),
        calib: Some(pb::Calibration {
            kind: Some(pb::calibration::Kind::KittiText(
                String::from_utf8(read("calib", "txt")).unwrap(),
            )),
        }),
        lidar: Some(pb::Lidar {
            kind: Some(pb::lidar::Kind::Points(read("velodyne", "bin"))),
        }),
        ground_truth_points: Vec::new(),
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
    }
}

fn pct(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

#[tokio::main]
async fn main() {
    let a = Args::parse();
    let ids: Vec<String> = plpp::kitti::Dataset::new(a.kitti.parent().unwrap().join("odometry"))
        .frame_ids()
        .unwrap_or_default();
    let ids = if ids.is_empty() {
        vec!["000000".to_string()]
    } else {
        ids
    };
    let reqs: Vec<pb::EstimateRequest> = ids
        .iter()
        .take(16)
        .map(|id| request(&a.kitti, id, !a.no_gdc))
        .collect();
    let modes: Vec<(&str, usize, u64)> = [("off", 1, 0), ("on", a.batch, a.delay_ms)]
        .into_iter()
        .filter(|(m, _, _)| a.only.as_deref().is_none_or(|o| o == *m))
        .collect();
    println!("| batching | clients | requests | throughput (req/s) | p50 (s) | p99 (s) | mean batch | overhead p50 |");
    println!("|---|---|---|---|---|---|---|---|");
    for (mode, batch, delay) in modes {
        let mut c = Config::from_env();
        c.model = a.model.clone();
        c.grpc_addr = "127.0.0.1:0".parse().unwrap();
        c.http_addr = "127.0.0.1:0".parse().unwrap();
        c.max_batch_size = batch;
        c.max_queue_delay_ms = delay;
        c.stereo.intra_op_threads = a.threads;
        c.stereo.backend = a.backend;
        c.queue_capacity = 64;
        let server = plpp::server::start(&c).await.expect("server");
        server.engine.warmed_up().await;
        let url = format!("http://{}", server.grpc_addr);
        for &n in &a.concurrency {
            let t0 = Instant::now();
            let mut tasks = Vec::new();
            for client_i in 0..n {
                let url = url.clone();
                let reqs = reqs.clone();
                let per = a.requests;
                tasks.push(tokio::spawn(async move {
                    let mut client = pb::plpp_client::PlppClient::connect(url)
                        .await
                        .unwrap()
                        .max_decoding_message_size(64 << 20);
                    let mut out = Vec::new();
                    for k in 0..per {
                        let r = reqs[(client_i * per + k) % reqs.len()].clone();
                        let t = Instant::now();
                        let resp = client.estimate(r).await.expect("estimate").into_inner();
                        let wall = t.elapsed().as_secs_f64();
                        let tm = resp.timings.unwrap_or_default();
                        out.push((wall, tm.model_ms / 1e3, tm.gdc_ms / 1e3, tm.batch_size));
                    }
                    out
                }));
            }
            let mut all = Vec::new();
            for t in tasks {
                all.extend(t.await.unwrap());
            }
            let elapsed = t0.elapsed().as_secs_f64();
            let mut lat: Vec<f64> = all.iter().map(|x| x.0).collect();
            lat.sort_by(f64::total_cmp);
            let mut overhead: Vec<f64> = all.iter().map(|(w, m, g, _)| (w - m - g) / w).collect();
            overhead.sort_by(f64::total_cmp);
            let mean_batch = all.iter().map(|x| x.3 as f64).sum::<f64>() / all.len() as f64;
            println!(
                "| {mode} (max {batch}, {delay} ms) | {n} | {} | {:.3} | {:.2} | {:.2} | {:.2} | {:.2}% |",
                all.len(),
                all.len() as f64 / elapsed,
                pct(&lat, 0.5),
                pct(&lat, 0.99),
                mean_batch,
                pct(&overhead, 0.5) * 100.0
            );
        }
        server.shutdown();
        server.wait().await.unwrap();
    }
}
