//! One run: closed loop (N clients, each sending its next request when
//! the previous one is answered) or open loop (Poisson arrivals at a
//! fixed rate, whatever the answers), bounded by a request count and/or a
//! duration, with the server's process sampled alongside.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::Mutex;
use tokio::task::JoinHandle;

use super::report::{percentiles, slope, InProcess, Load, Report, Window};
use super::send::{send, Ctx, Sender, ServerTimes, Target};

/// One answer: when it was sent (s from the run's start), how long it
/// took, its status code and the server's timings when OK.
pub(crate) struct Answer {
    sent_s: f64,
    latency_s: f64,
    code: String,
    times: Option<ServerTimes>,
}

type Answers = Arc<Mutex<Vec<Answer>>>;

/// What bounds a run: a request count and/or an end.
#[derive(Clone)]
struct Bounds {
    limit: usize,
    end: Option<Instant>,
    sent: Arc<AtomicUsize>,
}

impl Bounds {
    /// `requests` in all and/or `duration_s`: at least one of them.
    fn new(requests: Option<usize>, duration_s: Option<f64>) -> Bounds {
        let end = duration_s.map(|d| Instant::now() + Duration::from_secs_f64(d));
        let limit = requests.unwrap_or(usize::MAX);
        if limit == usize::MAX && end.is_none() {
            panic!("give --requests, --requests-per-client or --duration-s");
        }
        Bounds {
            limit,
            end,
            sent: Arc::default(),
        }
    }

    /// The index of the next request to send, if the run goes on.
    fn claim(&self) -> Option<usize> {
        if self.end.is_some_and(|e| Instant::now() >= e) {
            return None;
        }
        let i = self.sent.fetch_add(1, Ordering::Relaxed);
        (i < self.limit).then_some(i)
    }

    fn sent(&self) -> usize {
        self.sent.load(Ordering::Relaxed).min(self.limit)
    }
}

/// Samples a process and the answers since the last sample into windows.
#[derive(Clone)]
struct Sampler {
    pid: u32,
    t0: Instant,
    answers: Answers,
    seen: Arc<AtomicUsize>,
    windows: Arc<std::sync::Mutex<Vec<Window>>>,
}

impl Sampler {
    async fn sample(&self) {
        let (rss, fds, threads) = super::sample::proc_sample(self.pid);
        let got = self.answers.lock().await;
        let from = self.seen.swap(got.len(), Ordering::Relaxed);
        let new = &got[from.min(got.len())..];
        let ok: Vec<f64> = new
            .iter()
            .filter(|x| x.code == "OK")
            .map(|x| x.latency_s)
            .collect();
        let w = Window {
            t_s: self.t0.elapsed().as_secs_f64(),
            rss_mib: rss,
            open_fds: fds,
            threads,
            answered: new.len(),
            ok: ok.len(),
            ok_p99_s: percentiles(ok).map(|p| p.p99),
        };
        drop(got);
        lock(&self.windows).push(w);
    }

    /// Samples every `every` until aborted.
    fn spawn(&self, every: Duration) -> JoinHandle<()> {
        let me = self.clone();
        tokio::spawn(async move {
            loop {
                me.sample().await;
                tokio::time::sleep(every).await;
            }
        })
    }

    fn windows(&self) -> Vec<Window> {
        std::mem::take(&mut *lock(&self.windows))
    }
}

fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Exponential inter-arrival times of a Poisson process (xorshift64*).
struct Arrivals(u64);

impl Arrivals {
    fn new(seed: u64) -> Self {
        Arrivals(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1)
    }

    fn next_gap(&mut self, rate: f64) -> Duration {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let u =
            ((self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        Duration::from_secs_f64(-u.ln() / rate)
    }
}

/// Claims requests within the run's bounds and records their answers.
#[derive(Clone)]
struct Recorder {
    bounds: Bounds,
    ctx: Arc<Ctx>,
    t0: Instant,
    answers: Answers,
}

impl Recorder {
    /// Sends request `i` and records its answer.
    async fn timed(&self, s: &mut Sender, i: usize) {
        let t = Instant::now();
        let reply = send(s, &self.ctx, i).await;
        self.answers.lock().await.push(Answer {
            sent_s: (t - self.t0).as_secs_f64(),
            latency_s: t.elapsed().as_secs_f64(),
            code: reply.code,
            times: reply.times,
        });
    }
}

/// What a run is given.
pub(crate) struct Run<'a> {
    pub target: &'a Target,
    pub ctx: Arc<Ctx>,
    pub server: Option<InProcess>,
    /// The process to sample (none: no windows).
    pub sample_pid: Option<u32>,
    pub sample_every: Duration,
    pub seed: u64,
}

/// `clients` clients, each on its own connection, one request at a time.
async fn closed(r: &Run<'_>, clients: usize, rec: &Recorder) -> Vec<JoinHandle<()>> {
    let mut tasks = Vec::new();
    for _ in 0..clients {
        let mut s = r.target.sender().await;
        let rec = rec.clone();
        tasks.push(tokio::spawn(async move {
            while let Some(i) = rec.bounds.claim() {
                rec.timed(&mut s, i).await;
            }
        }));
    }
    tasks
}

/// Poisson arrivals at `rate` over a few connections, as several callers
/// would have, whatever the answers.
async fn open(r: &Run<'_>, rate: f64, rec: &Recorder) -> Vec<JoinHandle<()>> {
    let mut pool = Vec::new();
    for _ in 0..4 {
        pool.push(r.target.sender().await);
    }
    let mut arrivals = Arrivals::new(r.seed);
    let mut next = Instant::now();
    let mut tasks = Vec::new();
    while let Some(i) = rec.bounds.claim() {
        tokio::time::sleep_until(next.into()).await;
        let mut s = pool[i % pool.len()].clone();
        let rec = rec.clone();
        tasks.push(tokio::spawn(async move { rec.timed(&mut s, i).await }));
        next += arrivals.next_gap(rate);
    }
    tasks
}

/// Runs `load` for `requests` in all and/or `duration_s` (at least one)
/// and reports it.
pub(crate) async fn run(
    r: &Run<'_>,
    load: Load,
    requests: Option<usize>,
    duration_s: Option<f64>,
) -> Report {
    let answers: Answers = Arc::default();
    let t0 = Instant::now();
    let b = Bounds::new(requests, duration_s);
    let sampler = r.sample_pid.map(|pid| Sampler {
        pid,
        t0,
        answers: answers.clone(),
        seen: Arc::default(),
        windows: Arc::default(),
    });
    let sampling = sampler.as_ref().map(|s| s.spawn(r.sample_every));
    let rec = Recorder {
        bounds: b,
        ctx: r.ctx.clone(),
        t0,
        answers: answers.clone(),
    };
    let tasks = match load {
        Load::Closed { clients } => closed(r, clients, &rec).await,
        Load::Open { rate } => open(r, rate, &rec).await,
    };
    let mut lost = 0;
    for t in tasks {
        if t.await.is_err() {
            lost += 1;
        }
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let windows = match (sampling, sampler) {
        (Some(h), Some(s)) => {
            h.abort();
            let _ = h.await;
            s.sample().await; // the state at the end
            s.windows()
        }
        _ => Vec::new(),
    };
    let answers = std::mem::take(&mut *answers.lock().await);
    let sent = rec.bounds.sent();
    // a task that panicked never answered
    let lost = lost.max(sent - answers.len());
    summarize(r, load, Tally { wall_s, sent, lost }, &answers, windows)
}

/// A run's counts, beside its answers.
struct Tally {
    wall_s: f64,
    sent: usize,
    lost: usize,
}

/// The mean model batch and the median service overhead of OK answers
/// that carry the server's timings.
fn batches_and_overhead(ok: &[&Answer]) -> (Option<f64>, Option<f64>) {
    let timed: Vec<(f64, ServerTimes)> = ok
        .iter()
        .filter_map(|x| Some((x.latency_s, x.times?)))
        .collect();
    let mean_batch = (!timed.is_empty())
        .then(|| timed.iter().map(|(_, s)| s.batch_size as f64).sum::<f64>() / timed.len() as f64);
    let overhead = timed
        .iter()
        .map(|(w, s)| (w - s.model_s - s.gdc_s) / w)
        .collect();
    (mean_batch, percentiles(overhead).map(|p| p.p50))
}

fn summarize(
    r: &Run<'_>,
    load: Load,
    t: Tally,
    answers: &[Answer],
    windows: Vec<Window>,
) -> Report {
    let mut codes = BTreeMap::new();
    for x in answers {
        *codes.entry(x.code.clone()).or_insert(0) += 1;
    }
    let deadline_s = r.ctx.deadline.as_secs_f64();
    let late = answers
        .iter()
        .filter(|x| x.latency_s > deadline_s + 1.0)
        .count();
    let ok: Vec<&Answer> = answers.iter().filter(|x| x.code == "OK").collect();
    let (mean_batch, overhead_p50) = batches_and_overhead(&ok);
    let last_sent = answers.iter().map(|x| x.sent_s).fold(0.0, f64::max);
    Report {
        load,
        protocol: r.target.protocol,
        call: r.ctx.call,
        server: r.server,
        deadline_s,
        wall_s: t.wall_s,
        sent: t.sent,
        answered: answers.len(),
        lost: t.lost,
        late,
        ok_per_s: ok.len() as f64 / t.wall_s,
        offered_per_s: if last_sent > 0.0 {
            answers.len() as f64 / last_sent
        } else {
            0.0
        },
        codes,
        ok_latency_s: percentiles(ok.iter().map(|x| x.latency_s).collect()),
        all_latency_s: percentiles(answers.iter().map(|x| x.latency_s).collect()),
        mean_batch,
        overhead_p50,
        rss_slope_mib_per_min: slope(
            &windows
                .iter()
                .filter_map(|w| Some((w.t_s / 60.0, w.rss_mib?)))
                .collect::<Vec<_>>(),
        ),
        windows,
    }
}
