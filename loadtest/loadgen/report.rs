//! What a run reports: latency percentiles, answers by code, the server's
//! batches and overhead, and the sampled windows; as a table or JSON.

use std::collections::BTreeMap;

use serde::Serialize;

use super::args::{CallKind, Protocol};

/// One run: closed loop with `clients`, or open loop at `rate`.
#[derive(Clone, Copy, Debug, Serialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Load {
    Closed { clients: usize },
    Open { rate: f64 },
}

#[derive(Serialize)]
pub(crate) struct Percentiles {
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub max: f64,
    pub mean: f64,
}

pub(crate) fn percentiles(mut v: Vec<f64>) -> Option<Percentiles> {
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
pub(crate) struct Window {
    pub t_s: f64,
    pub rss_mib: Option<f64>,
    pub open_fds: Option<usize>,
    pub threads: Option<usize>,
    pub answered: usize,
    pub ok: usize,
    pub ok_p99_s: Option<f64>,
}

/// The in-process server a run went to (none with `--target`).
#[derive(Clone, Copy, Serialize)]
pub(crate) struct InProcess {
    pub max_batch_size: usize,
    pub max_queue_delay_ms: u64,
}

#[derive(Serialize)]
pub(crate) struct Report {
    pub load: Load,
    pub protocol: Protocol,
    pub call: CallKind,
    pub server: Option<InProcess>,
    pub deadline_s: f64,
    pub wall_s: f64,
    pub sent: usize,
    pub answered: usize,
    /// Sent and never answered (no status, no transport error): must be 0.
    pub lost: usize,
    /// Answers that came later than the deadline plus 1 s.
    pub late: usize,
    pub codes: BTreeMap<String, usize>,
    pub ok_per_s: f64,
    pub offered_per_s: f64,
    pub ok_latency_s: Option<Percentiles>,
    pub all_latency_s: Option<Percentiles>,
    /// Mean model batch of the OK answers, as the server reports it.
    pub mean_batch: Option<f64>,
    /// Median over the OK answers of (client latency - model time - GDC
    /// time) / client latency: the share of the service around the work.
    pub overhead_p50: Option<f64>,
    /// Least-squares slope of the sampled RSS (MiB per minute).
    pub rss_slope_mib_per_min: Option<f64>,
    pub windows: Vec<Window>,
}

pub(crate) fn slope(points: &[(f64, f64)]) -> Option<f64> {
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

/// `v` with `d` decimals, or `-`.
fn or_dash(v: Option<f64>, d: usize) -> String {
    v.map(|x| format!("{x:.d$}")).unwrap_or_else(|| "-".into())
}

pub(crate) fn print_header() {
    println!("| load | server | protocol | call | sent | answered | lost | late | OK/s | p50 (s) | p90 (s) | p99 (s) | max (s) | mean batch | overhead p50 | codes |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
}

/// The run's row of the table, and its windows when it sampled any.
pub(crate) fn print(r: &Report) {
    let l = |f: fn(&Percentiles) -> f64| or_dash(r.ok_latency_s.as_ref().map(f), 3);
    let codes: Vec<String> = r.codes.iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!(
        "| {} | {} | {:?} | {:?} | {} | {} | {} | {} | {:.3} | {} | {} | {} | {} | {} | {} | {} |",
        match r.load {
            Load::Closed { clients } => format!("closed, {clients} clients"),
            Load::Open { rate } => format!("open, {rate} req/s"),
        },
        match r.server {
            Some(s) => format!(
                "max batch {}, {} ms",
                s.max_batch_size, s.max_queue_delay_ms
            ),
            None => "target".into(),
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
        or_dash(r.mean_batch, 2),
        r.overhead_p50
            .map(|x| format!("{:.2}%", x * 100.0))
            .unwrap_or_else(|| "-".into()),
        codes.join(", ")
    );
    if !r.windows.is_empty() {
        print_windows(r);
    }
}

fn print_windows(r: &Report) {
    println!();
    println!("| t (s) | RSS (MiB) | open fds | threads | answered | OK | OK p99 (s) |");
    println!("|---|---|---|---|---|---|---|");
    for w in &r.windows {
        println!(
            "| {:.0} | {} | {} | {} | {} | {} | {} |",
            w.t_s,
            or_dash(w.rss_mib, 1),
            or_dash(w.open_fds.map(|x| x as f64), 0),
            or_dash(w.threads.map(|x| x as f64), 0),
            w.answered,
            w.ok,
            or_dash(w.ok_p99_s, 3)
        );
    }
    println!("RSS slope: {} MiB/min", or_dash(r.rss_slope_mib_per_min, 2));
    println!();
}
