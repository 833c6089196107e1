//! Load generator: closed loop (N clients, each sending its next request
//! when the previous one is answered) or open loop (Poisson arrivals at a
//! fixed rate, whatever the answers), over gRPC or REST, bounded by a
//! request count and/or a duration, against a running server (`--target`)
//! or one it starts in-process on loopback. Reports throughput,
//! p50/p90/p99/max latency and answers by status code, as a table or
//! `--json`; with `--sample-pid` also the server's RSS, open file
//! descriptors and p99 per time window (soak runs).
//!
//! ```sh
//! cargo run --release --example loadgen -- --model models/tiny_random.onnx --clients 1,2,4,8 --requests 40
//! cargo run --release --example loadgen -- --model models/tiny_random.onnx --rate 5,10,20 --duration-s 20
//! cargo run --release --example loadgen -- --target 127.0.0.1:8080 --protocol rest --rate 2 --duration-s 60 --json
//! cargo run --release --example loadgen -- attack --class all     # the attack suite (attack/mod.rs)
//! ```

#[path = "attack/mod.rs"]
mod attack;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use plpp::api::proto as pb;
use serde::Serialize;
use tokio::sync::Mutex;

#[derive(Clone, Copy, Debug, ValueEnum, Serialize, PartialEq)]
#[serde(rename_all = "lowercase")]
enum Protocol {
    Grpc,
    Rest,
}

#[derive(Clone, Copy, Debug, ValueEnum, Serialize, PartialEq)]
#[serde(rename_all = "lowercase")]
enum CallKind {
    /// Stereo model, then GDC with 4 simulated beams.
    Estimate,
    /// GDC only, on a given depth map.
    Correct,
}

#[derive(Parser)]
struct Args {
    /// A running server: `host:port` of its gRPC listener (`--protocol
    /// grpc`) or of its HTTP listener (`rest`). Without it, a server is
    /// started in this process on loopback ports.
    #[arg(long)]
    target: Option<String>,
    #[arg(long, value_enum, default_value_t = Protocol::Grpc)]
    protocol: Protocol,
    #[arg(long, value_enum, default_value_t = CallKind::Estimate)]
    call: CallKind,
    /// Closed loop: these client counts, one run each.
    #[arg(long, value_delimiter = ',')]
    clients: Vec<usize>,
    /// Open loop: these arrival rates (requests/s), one run each.
    #[arg(long, value_delimiter = ',')]
    rate: Vec<f64>,
    /// Requests per run (closed loop: in all, over the clients).
    #[arg(long)]
    requests: Option<usize>,
    /// Longest run (s): no request starts after it.
    #[arg(long)]
    duration_s: Option<f64>,
    /// Deadline of each request (s), sent to the server.
    #[arg(long, default_value_t = 60.0)]
    deadline_s: f64,
    /// Requests sent and not counted before the first run.
    #[arg(long, default_value_t = 1)]
    warmup: usize,
    /// Frames from this KITTI folder (object layout) for `estimate`;
    /// default: the synthetic scene at KITTI's size.
    #[arg(long)]
    kitti: Option<PathBuf>,
    /// Bearer token file, for servers with authentication.
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// Sample this process's RSS and open files every `--sample-every-s`
    /// (0: this process, which holds the in-process server).
    #[arg(long)]
    sample_pid: Option<u32>,
    #[arg(long, default_value_t = 10.0)]
    sample_every_s: f64,
    /// Seed of the open loop's arrival times.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Print JSON (one object, every run) instead of tables.
    #[arg(long)]
    json: bool,
    // --- the in-process server (without --target) ---
    /// Model [default: the built-in default].
    #[arg(long)]
    model: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = plpp::stereo::BackendChoice::Ort)]
    backend: plpp::stereo::BackendChoice,
    #[arg(long, default_value_t = 1)]
    max_batch_size: usize,
    #[arg(long, default_value_t = 32)]
    queue_capacity: usize,
    #[arg(long, default_value_t = 16)]
    gdc_queue_capacity: usize,
    /// GDC workers (0 = one per core).
    #[arg(long, default_value_t = 0)]
    gdc_workers: usize,
    /// Stereo runtime threads (0 = one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

/// What one request is, ready to send many times.
struct Payload {
    grpc_estimate: pb::EstimateRequest,
    grpc_correct: pb::CorrectRequest,
    /// Multipart parts: (name, file name, bytes).
    parts: Vec<(&'static str, Option<&'static str>, Vec<u8>)>,
}

fn payloads(a: &Args) -> Vec<Payload> {
    let options_estimate =
        r#"{"simulate_beams":4,"outputs":{"depth":false,"corrected_depth":false}}"#;
    let options_correct = r#"{"outputs":{"corrected_depth":false}}"#;
    let pb_outputs = Some(pb::OutputOptions {
        depth: Some(false),
        corrected_depth: Some(false),
        ..Default::default()
    });
    // left PNG, right PNG, calibration text, scan, depth map (.npy)
    type Input = (Vec<u8>, Vec<u8>, String, Vec<u8>, Option<Vec<u8>>);
    let mut inputs: Vec<Input> = Vec::new();
    if let Some(k) = &a.kitti {
        let ds = plpp::kitti::Dataset::new(k);
        for id in ds
            .frame_ids()
            .expect("KITTI frame ids")
            .into_iter()
            .take(16)
        {
            let read = |d: &str, ext: &str| {
                std::fs::read(k.join(d).join(format!("{id}.{ext}"))).expect("KITTI file")
            };
            inputs.push((
                read("image_2", "png"),
                read("image_3", "png"),
                String::from_utf8(read("calib", "txt")).expect("calibration text"),
                read("velodyne", "bin"),
                None,
            ));
        }
    }
    {
        let f = plpp::synthetic::render_frame(1241, 376).expect("synthetic frame");
        let calib = plpp::kitti::parse_object_calib("calib", &f.calib).expect("calibration");
        let depth = plpp::synthetic::disparity_biased(&f.truth, calib.fb(), 0.5);
        let item = (
            f.left.to_png().expect("png"),
            f.right.to_png().expect("png"),
            f.calib.clone(),
            f.scan_bytes(),
            Some(depth.to_npy()),
        );
        if a.kitti.is_none() || a.call == CallKind::Correct {
            inputs.push(item);
        }
    }
    inputs
        .into_iter()
        .filter(|i| a.call == CallKind::Estimate || i.4.is_some())
        .map(|(left, right, calib, scan, depth)| {
            let depth = depth.unwrap_or_default();
            let image = |b: &Vec<u8>| pb::Image {
                kind: Some(pb::image::Kind::Encoded(b.clone())),
            };
            let pb_calib = pb::Calibration {
                kind: Some(pb::calibration::Kind::KittiText(calib.clone())),
            };
            let lidar = pb::Lidar {
                kind: Some(pb::lidar::Kind::Points(scan.clone())),
            };
            let mut parts = Vec::new();
            match a.call {
                CallKind::Estimate => {
                    parts.push(("left", Some("l.png"), left.clone()));
                    parts.push(("right", Some("r.png"), right.clone()));
                    parts.push(("options", None, options_estimate.as_bytes().to_vec()));
                }
                CallKind::Correct => {
                    parts.push(("depth", Some("d.npy"), depth.clone()));
                    parts.push(("options", None, options_correct.as_bytes().to_vec()));
                }
            }
            parts.push(("calib", Some("c.txt"), calib.into_bytes()));
            parts.push(("lidar", Some("s.bin"), scan));
            Payload {
                grpc_estimate: pb::EstimateRequest {
                    left: Some(image(&left)),
                    right: Some(image(&right)),
                    calib: Some(pb_calib.clone()),
                    lidar: Some(lidar.clone()),
                    options: Some(pb::Options {
                        gdc: Some(true),
                        simulate_beams: 4,
                        outputs: pb_outputs,
                        ..Default::default()
                    }),
                    ..Default::default()
                },
                grpc_correct: pb::CorrectRequest {
                    depth: Some(pb::DepthMap {
                        data: depth,
                        ..Default::default()
                    }),
                    calib: Some(pb_calib),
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
        })
        .collect()
}

/// Sends requests to one server.
#[derive(Clone)]
enum Sender {
    Grpc(pb::plpp_client::PlppClient<tonic::transport::Channel>),
    Rest(reqwest::Client, String),
}

struct Ctx {
    payloads: Vec<Payload>,
    call: CallKind,
    deadline: Duration,
    token: Option<String>,
}

/// One answer: when it was sent (s from the run's start), how long it
/// took, and its status code (`OK`, a gRPC code name, or `HTTP_<n>` for a
/// REST answer without the error envelope; `TRANSPORT` when none came).
struct Answer {
    sent_s: f64,
    latency_s: f64,
    code: String,
}

async fn send(s: &mut Sender, ctx: &Ctx, i: usize) -> String {
    let p = &ctx.payloads[i % ctx.payloads.len()];
    match s {
        Sender::Grpc(c) => {
            let auth = |req: &mut tonic::metadata::MetadataMap| {
                if let Some(t) = &ctx.token {
                    if let Ok(v) = format!("Bearer {t}").parse() {
                        req.insert("authorization", v);
                    }
                }
            };
            let r = match ctx.call {
                CallKind::Estimate => {
                    let mut req = tonic::Request::new(p.grpc_estimate.clone());
                    req.set_timeout(ctx.deadline);
                    auth(req.metadata_mut());
                    c.estimate(req).await.map(drop)
                }
                CallKind::Correct => {
                    let mut req = tonic::Request::new(p.grpc_correct.clone());
                    req.set_timeout(ctx.deadline);
                    auth(req.metadata_mut());
                    c.correct(req).await.map(drop)
                }
            };
            match r {
                Ok(()) => "OK".into(),
                Err(s) => grpc_code_name(s.code()),
            }
        }
        Sender::Rest(http, base) => {
            let path = match ctx.call {
                CallKind::Estimate => "v1/estimate",
                CallKind::Correct => "v1/correct",
            };
            let mut form = reqwest::multipart::Form::new();
            for (name, file, bytes) in &p.parts {
                let part = reqwest::multipart::Part::bytes(bytes.clone());
                form = form.part(
                    *name,
                    match file {
                        Some(f) => part.file_name(*f),
                        None => part,
                    },
                );
            }
            let mut req = http
                .post(format!("{base}/{path}"))
                .header("x-request-timeout-ms", ctx.deadline.as_millis().to_string())
                .multipart(form)
                .timeout(ctx.deadline + Duration::from_secs(30));
            if let Some(t) = &ctx.token {
                req = req.bearer_auth(t);
            }
            match req.send().await {
                Ok(r) if r.status().is_success() => {
                    // read the whole body: the request is done when it is
                    match r.bytes().await {
                        Ok(_) => "OK".into(),
                        Err(_) => "TRANSPORT".into(),
                    }
                }
                Ok(r) => {
                    let status = r.status().as_u16();
                    let body: Option<serde_json::Value> = r.json().await.ok();
                    body.and_then(|b| b["error"]["code"].as_str().map(str::to_string))
                        .unwrap_or_else(|| format!("HTTP_{status}"))
                }
                Err(e) => {
                    transport_error(&e);
                    "TRANSPORT".into()
                }
            }
        }
    }
}

/// Prints the first few transport errors (the rest are only counted).
fn transport_error(e: &dyn std::error::Error) {
    static SEEN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    if SEEN.fetch_add(1, std::sync::atomic::Ordering::Relaxed) < 3 {
        let mut msg = e.to_string();
        let mut src = e.source();
        while let Some(s) = src {
            msg.push_str(&format!(": {s}"));
            src = s.source();
        }
        eprintln!("transport error: {msg}");
    }
}

fn grpc_code_name(c: tonic::Code) -> String {
    use tonic::Code::*;
    match c {
        Ok => "OK",
        Cancelled => "CANCELLED",
        Unknown => "UNKNOWN",
        InvalidArgument => "INVALID_ARGUMENT",
        DeadlineExceeded => "DEADLINE_EXCEEDED",
        NotFound => "NOT_FOUND",
        AlreadyExists => "ALREADY_EXISTS",
        PermissionDenied => "PERMISSION_DENIED",
        ResourceExhausted => "RESOURCE_EXHAUSTED",
        FailedPrecondition => "FAILED_PRECONDITION",
        Aborted => "ABORTED",
        OutOfRange => "OUT_OF_RANGE",
        Unimplemented => "UNIMPLEMENTED",
        Internal => "INTERNAL",
        Unavailable => "UNAVAILABLE",
        DataLoss => "DATA_LOSS",
        Unauthenticated => "UNAUTHENTICATED",
    }
    .into()
}

async fn sender(protocol: Protocol, addr: &str) -> Sender {
    match protocol {
        Protocol::Grpc => {
            let ch = tonic::transport::Endpoint::from_shared(format!("http://{addr}"))
                .expect("target address")
                .connect()
                .await
                .expect("connect to the gRPC target");
            Sender::Grpc(
                pb::plpp_client::PlppClient::new(ch)
                    .max_decoding_message_size(256 << 20)
                    .max_encoding_message_size(256 << 20),
            )
        }
        Protocol::Rest => Sender::Rest(reqwest::Client::new(), format!("http://{addr}")),
    }
}

/// One run: closed loop with `clients`, or open loop at `rate`.
#[derive(Clone, Copy, Debug, Serialize)]
#[serde(rename_all = "lowercase")]
enum Load {
    Closed { clients: usize },
    Open { rate: f64 },
}

#[derive(Serialize)]
struct Percentiles {
    p50: f64,
    p90: f64,
    p99: f64,
    max: f64,
    mean: f64,
}

fn percentiles(mut v: Vec<f64>) -> Option<Percentiles> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let at = |p: f64| v[(((v.len() - 1) as f64) * p).round() as usize];
    Some(Percentiles {
        p50: at(0.5),
        p90: at(0.9),
        p99: at(0.99),
        max: v[v.len() - 1],
        mean: v.iter().sum::<f64>() / v.len() as f64,
    })
}

#[derive(Serialize)]
struct Window {
    t_s: f64,
    rss_mib: Option<f64>,
    open_fds: Option<usize>,
    threads: Option<usize>,
    answered: usize,
    ok: usize,
    ok_p99_s: Option<f64>,
}

#[derive(Serialize)]
struct Report {
    load: Load,
    protocol: Protocol,
    call: CallKind,
    deadline_s: f64,
    wall_s: f64,
    sent: usize,
    answered: usize,
    /// Sent and never answered (no status, no transport error): must be 0.
    lost: usize,
    /// Answers that came later than the deadline plus 1 s.
    late: usize,
    codes: BTreeMap<String, usize>,
    ok_per_s: f64,
    offered_per_s: f64,
    ok_latency_s: Option<Percentiles>,
    all_latency_s: Option<Percentiles>,
    /// Least-squares slope of the sampled RSS (MiB per minute).
    rss_slope_mib_per_min: Option<f64>,
    windows: Vec<Window>,
}

fn slope(points: &[(f64, f64)]) -> Option<f64> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

fn proc_sample(pid: u32) -> (Option<f64>, Option<usize>, Option<usize>) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<f64>().ok())
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .ok()
        .map(|d| d.count());
    (
        field("VmRSS:").map(|kb| kb / 1024.0),
        fds,
        field("Threads:").map(|t| t as usize),
    )
}

/// Exponential inter-arrival times of a Poisson process (xorshift64*).
struct Arrivals(u64);

impl Arrivals {
    fn next_gap(&mut self, rate: f64) -> Duration {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let u =
            ((self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        Duration::from_secs_f64(-u.ln() / rate)
    }
}

/// Sends request `i` and records its answer.
async fn timed(s: &mut Sender, ctx: &Ctx, i: usize, t0: Instant, answers: &Mutex<Vec<Answer>>) {
    let t = Instant::now();
    let code = send(s, ctx, i).await;
    answers.lock().await.push(Answer {
        sent_s: (t - t0).as_secs_f64(),
        latency_s: t.elapsed().as_secs_f64(),
        code,
    });
}

async fn run(load: Load, a: &Args, addr: &str, ctx: Arc<Ctx>) -> Report {
    let answers: Arc<Mutex<Vec<Answer>>> = Arc::default();
    let t0 = Instant::now();
    let end = a.duration_s.map(|d| t0 + Duration::from_secs_f64(d));
    let limit = a.requests.unwrap_or(usize::MAX);
    if limit == usize::MAX && end.is_none() {
        panic!("give --requests or --duration-s");
    }
    let sent = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let claim = {
        let sent = sent.clone();
        move || {
            if end.is_some_and(|e| Instant::now() >= e) {
                return None;
            }
            let i = sent.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            (i < limit).then_some(i)
        }
    };
    let windows: Arc<std::sync::Mutex<Vec<Window>>> = Arc::default();
    let sample = {
        let answers = answers.clone();
        let windows = windows.clone();
        let seen = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        move |pid: u32| {
            let answers = answers.clone();
            let windows = windows.clone();
            let seen = seen.clone();
            async move {
                let (rss, fds, threads) = proc_sample(pid);
                let got = answers.lock().await;
                let from = seen.swap(got.len(), std::sync::atomic::Ordering::Relaxed);
                let new = &got[from.min(got.len())..];
                let ok: Vec<f64> = new
                    .iter()
                    .filter(|x| x.code == "OK")
                    .map(|x| x.latency_s)
                    .collect();
                let w = Window {
                    t_s: t0.elapsed().as_secs_f64(),
                    rss_mib: rss,
                    open_fds: fds,
                    threads,
                    answered: new.len(),
                    ok: ok.len(),
                    ok_p99_s: percentiles(ok).map(|p| p.p99),
                };
                drop(got);
                windows.lock().unwrap_or_else(|p| p.into_inner()).push(w);
            }
        }
    };
    let pid = a
        .sample_pid
        .map(|p| if p == 0 { std::process::id() } else { p });
    let sampler = pid.map(|pid| {
        let every = Duration::from_secs_f64(a.sample_every_s);
        let sample = sample.clone();
        tokio::spawn(async move {
            loop {
                sample(pid).await;
                tokio::time::sleep(every).await;
            }
        })
    });
    let mut tasks = Vec::new();
    match load {
        Load::Closed { clients } => {
            for _ in 0..clients {
                let mut s = sender(a.protocol, addr).await;
                let ctx = ctx.clone();
                let answers = answers.clone();
                let claim = claim.clone();
                tasks.push(tokio::spawn(async move {
                    while let Some(i) = claim() {
                        timed(&mut s, &ctx, i, t0, &answers).await;
                    }
                }));
            }
        }
        Load::Open { rate } => {
            // a few connections, as several callers would have
            let mut pool = Vec::new();
            for _ in 0..4 {
                pool.push(sender(a.protocol, addr).await);
            }
            let mut arrivals = Arrivals(a.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
            let mut next = Instant::now();
            while let Some(i) = claim() {
                tokio::time::sleep_until(next.into()).await;
                let mut s = pool[i % pool.len()].clone();
                let ctx = ctx.clone();
                let answers = answers.clone();
                tasks.push(tokio::spawn(async move {
                    timed(&mut s, &ctx, i, t0, &answers).await;
                }));
                next += arrivals.next_gap(rate);
            }
        }
    }
    let mut lost = 0;
    for t in tasks {
        if t.await.is_err() {
            lost += 1;
        }
    }
    let wall_s = t0.elapsed().as_secs_f64();
    if let (Some(h), Some(pid)) = (sampler, pid) {
        h.abort();
        let _ = h.await;
        sample(pid).await; // the state at the end
    }
    let windows = std::mem::take(&mut *windows.lock().unwrap_or_else(|p| p.into_inner()));
    let answers = std::mem::take(&mut *answers.lock().await);
    let sent = sent.load(std::sync::atomic::Ordering::Relaxed).min(limit);
    // a task that panicked never answered
    let lost = lost.max(sent - answers.len());
    let mut codes = BTreeMap::new();
    for x in &answers {
        *codes.entry(x.code.clone()).or_insert(0) += 1;
    }
    let late = answers
        .iter()
        .filter(|x| x.latency_s > ctx.deadline.as_secs_f64() + 1.0)
        .count();
    let ok: Vec<f64> = answers
        .iter()
        .filter(|x| x.code == "OK")
        .map(|x| x.latency_s)
        .collect();
    let last_sent = answers.iter().map(|x| x.sent_s).fold(0.0, f64::max);
    Report {
        load,
        protocol: a.protocol,
        call: a.call,
        deadline_s: a.deadline_s,
        wall_s,
        sent,
        answered: answers.len(),
        lost,
        late,
        ok_per_s: ok.len() as f64 / wall_s,
        offered_per_s: if last_sent > 0.0 {
            answers.len() as f64 / last_sent
        } else {
            0.0
        },
        codes,
        ok_latency_s: percentiles(ok),
        all_latency_s: percentiles(answers.iter().map(|x| x.latency_s).collect()),
        rss_slope_mib_per_min: slope(
            &windows
                .iter()
                .filter_map(|w| Some((w.t_s / 60.0, w.rss_mib?)))
                .collect::<Vec<_>>(),
        ),
        windows,
    }
}

fn main() {
    // `loadgen attack ...`: the attack suite, its own flags (attack/mod.rs).
    if std::env::args().nth(1).as_deref() == Some("attack") {
        std::process::exit(attack::main(std::env::args().skip(1)));
    }
    let a = Args::parse();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("tokio runtime");
    runtime.block_on(main_async(a));
}

async fn main_async(a: Args) {
    if a.clients.is_empty() && a.rate.is_empty() {
        eprintln!("give --clients N,... (closed loop) and/or --rate R,... (open loop)");
        std::process::exit(2);
    }
    let token = a.token_file.as_ref().map(|p| {
        std::fs::read_to_string(p)
            .expect("token file")
            .lines()
            .next()
            .unwrap_or_default()
            .trim()
            .to_string()
    });
    let (server, addr) = match &a.target {
        Some(t) => (None, t.clone()),
        None => {
            let mut c = plpp::server::Config::from_env();
            c.model = a.model.clone();
            c.grpc_addr = "127.0.0.1:0".parse().expect("address");
            c.http_addr = "127.0.0.1:0".parse().expect("address");
            c.max_batch_size = a.max_batch_size;
            c.queue_capacity = a.queue_capacity;
            c.gdc_queue_capacity = a.gdc_queue_capacity;
            c.gdc_workers = a.gdc_workers;
            c.stereo.intra_op_threads = a.threads;
            c.stereo.backend = a.backend;
            let s = plpp::server::start(&c).await.expect("server starts");
            s.engine.warmed_up().await;
            let addr = match a.protocol {
                Protocol::Grpc => s.grpc_addr.to_string(),
                Protocol::Rest => s.http_addr.to_string(),
            };
            (Some(s), addr)
        }
    };
    let ctx = Arc::new(Ctx {
        payloads: payloads(&a),
        call: a.call,
        deadline: Duration::from_secs_f64(a.deadline_s),
        token,
    });
    let mut warm = sender(a.protocol, &addr).await;
    for i in 0..a.warmup {
        let code = send(&mut warm, &ctx, i).await;
        if code != "OK" {
            eprintln!("warm-up request answered {code}");
        }
    }
    let loads: Vec<Load> = a
        .clients
        .iter()
        .map(|&clients| Load::Closed { clients })
        .chain(a.rate.iter().map(|&rate| Load::Open { rate }))
        .collect();
    if !a.json {
        println!("| load | protocol | call | sent | answered | lost | late | OK/s | p50 (s) | p90 (s) | p99 (s) | max (s) | codes |");
        println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    }
    let mut reports = Vec::new();
    for load in loads {
        let r = run(load, &a, &addr, ctx.clone()).await;
        if !a.json {
            let l = |f: fn(&Percentiles) -> f64| {
                r.ok_latency_s
                    .as_ref()
                    .map(|p| format!("{:.3}", f(p)))
                    .unwrap_or_else(|| "-".into())
            };
            let codes: Vec<String> = r.codes.iter().map(|(k, v)| format!("{k} {v}")).collect();
            println!(
                "| {} | {:?} | {:?} | {} | {} | {} | {} | {:.3} | {} | {} | {} | {} | {} |",
                match r.load {
                    Load::Closed { clients } => format!("closed, {clients} clients"),
                    Load::Open { rate } => format!("open, {rate} req/s"),
                },
                r.protocol,
                r.call,
                r.sent,
                r.answered,
                r.lost,
                r.late,
                r.ok_per_s,
                l(|p| p.p50),
                l(|p| p.p90),
                l(|p| p.p99),
                l(|p| p.max),
                codes.join(", ")
            );
        }
        if !a.json && !r.windows.is_empty() {
            println!();
            println!("| t (s) | RSS (MiB) | open fds | threads | answered | OK | OK p99 (s) |");
            println!("|---|---|---|---|---|---|---|");
            let o = |v: Option<f64>, d: usize| {
                v.map(|x| format!("{x:.d$}")).unwrap_or_else(|| "-".into())
            };
            for w in &r.windows {
                println!(
                    "| {:.0} | {} | {} | {} | {} | {} | {} |",
                    w.t_s,
                    o(w.rss_mib, 1),
                    o(w.open_fds.map(|x| x as f64), 0),
                    o(w.threads.map(|x| x as f64), 0),
                    w.answered,
                    w.ok,
                    o(w.ok_p99_s, 3)
                );
            }
            println!("RSS slope: {} MiB/min", o(r.rss_slope_mib_per_min, 2));
            println!();
        }
        reports.push(r);
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&reports).expect("reports serialise")
        );
    }
    if let Some(s) = server {
        s.shutdown();
        let _ = s.wait().await;
    }
}
