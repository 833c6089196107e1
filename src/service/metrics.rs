//! Prometheus metrics of one server. Each server owns its own recorder (not
//! the process-global one), so several servers in one process — the tests —
//! do not see each other's counts.

use std::sync::Mutex;

use metrics::{Counter, Gauge, Histogram, Key, Label, Level, Metadata, Recorder};
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusRecorder};

use super::moving_average::{self, BinAverages};
use super::self_check_gauges::ClientAverages;
use crate::correction::rig::RigEstimate;
use crate::correction::self_check::SelfCheck;
use crate::stats::RangeStats;

const META: Metadata<'static> = Metadata::new("plpp", Level::INFO, Some("plpp::service"));

pub struct Metrics {
    recorder: PrometheusRecorder,
    bias_ewma: Mutex<BinAverages>,
    /// Moving averages of the rig estimate: (offset px, fb scale).
    rig_ewma: Mutex<(Option<f64>, Option<f64>)>,
    self_check: Mutex<ClientAverages>,
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    pub fn new() -> Self {
        let latency = [
            0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 20.0,
            40.0, 80.0,
        ];
        let recorder = PrometheusBuilder::new()
            .set_buckets_for_metric(Matcher::Suffix("_seconds".into()), &latency)
            .and_then(|b| {
                b.set_buckets_for_metric(
                    Matcher::Full("plpp_batch_size".into()),
                    &[1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 32.0],
                )
            })
            // Both calls only fail on empty bucket lists, which these are not.
            .expect("non-empty bucket lists")
            .build_recorder();
        Metrics {
            recorder,
            bias_ewma: Mutex::new(BinAverages::default()),
            rig_ewma: Mutex::new((None, None)),
            self_check: Mutex::new(ClientAverages::default()),
        }
    }

    fn key(name: &'static str, labels: &[(&'static str, String)]) -> Key {
        Key::from_parts(
            name,
            labels
                .iter()
                .map(|(k, v)| Label::new(*k, v.clone()))
                .collect::<Vec<_>>(),
        )
    }

    fn counter(&self, name: &'static str, labels: &[(&'static str, String)]) -> Counter {
        self.recorder
            .register_counter(&Self::key(name, labels), &META)
    }

    fn gauge(&self, name: &'static str, labels: &[(&'static str, String)]) -> Gauge {
        self.recorder
            .register_gauge(&Self::key(name, labels), &META)
    }

    fn histogram(&self, name: &'static str, labels: &[(&'static str, String)]) -> Histogram {
        self.recorder
            .register_histogram(&Self::key(name, labels), &META)
    }

    /// A finished request: `plpp_requests_total{method,status}` and
    /// `plpp_request_seconds{method}`.
    pub fn request(&self, method: &str, status: &str, seconds: f64) {
        self.counter(
            "plpp_requests_total",
            &[
                ("method", method.to_string()),
                ("status", status.to_string()),
            ],
        )
        .increment(1);
        self.histogram("plpp_request_seconds", &[("method", method.to_string())])
            .record(seconds);
    }

    /// `plpp_stage_seconds{stage}`: decode, queue, model, gdc (the
    /// self-check included), self_check, encode.
    pub fn stage(&self, stage: &'static str, seconds: f64) {
        self.histogram("plpp_stage_seconds", &[("stage", stage.to_string())])
            .record(seconds);
    }

    /// `plpp_stage_seconds{stage="model",backend}`: one model run.
    pub fn model_run(&self, backend: &str, seconds: f64) {
        self.histogram(
            "plpp_stage_seconds",
            &[
                ("stage", "model".to_string()),
                ("backend", backend.to_string()),
            ],
        )
        .record(seconds);
    }

    /// `plpp_queue_depth`: requests waiting for the model.
    pub fn queue_depth(&self, n: usize) {
        self.gauge("plpp_queue_depth", &[]).set(n as f64);
    }

    /// `plpp_batch_size`: requests per model run.
    pub fn batch_size(&self, n: usize) {
        self.histogram("plpp_batch_size", &[]).record(n as f64);
    }

    /// `plpp_gdc_busy_workers`.
    pub fn gdc_busy(&self, n: usize) {
        self.gauge("plpp_gdc_busy_workers", &[]).set(n as f64);
    }

    /// `plpp_ready`: 1 while `/readyz` answers 200, else 0; set at each
    /// scrape, so an alert can see a server that stays unready.
    pub fn ready(&self, ready: bool) {
        self.gauge("plpp_ready", &[])
            .set(if ready { 1.0 } else { 0.0 });
    }

    /// Every series a scrape should see before the first request: the
    /// gauges and the refusal counters at zero.
    pub fn publish_zeros(&self) {
        self.queue_depth(0);
        self.gdc_busy(0);
        for reason in [
            "deadline",
            "cancelled",
            "queue_full",
            "gdc_full",
            "abandoned_run",
            "response_budget",
            "request_budget",
        ] {
            self.counter("plpp_dropped_total", &[("reason", reason.to_string())])
                .increment(0);
        }
    }

    /// `plpp_connections_open{listener}` and `plpp_connections_idle{listener}`
    /// (no request in flight): the connections of one listener now.
    pub fn connections(&self, listener: &'static str, open: usize, idle: usize) {
        let l = [("listener", listener.to_string())];
        self.gauge("plpp_connections_open", &l).set(open as f64);
        self.gauge("plpp_connections_idle", &l).set(idle as f64);
    }

    /// `plpp_connections_closed_total{listener,reason}`: a connection ended,
    /// and why (`idle`, `age`, `evicted`, `header_timeout`, `write_timeout`,
    /// `peer_limit`, `keepalive`, `shutdown`, `client`).
    pub fn connection_closed(&self, listener: &'static str, reason: &'static str) {
        self.listener_counter("plpp_connections_closed_total", listener, reason)
            .increment(1);
    }

    fn listener_counter(
        &self,
        name: &'static str,
        listener: &'static str,
        reason: &'static str,
    ) -> Counter {
        self.counter(
            name,
            &[
                ("listener", listener.to_string()),
                ("reason", reason.to_string()),
            ],
        )
    }

    /// The closes series of one listener at zero (before the first close).
    pub fn connection_closed_zero(&self, listener: &'static str, reason: &'static str) {
        self.listener_counter("plpp_connections_closed_total", listener, reason)
            .increment(0);
    }

    /// `plpp_streams_reset_total{listener,reason}`: an HTTP/2 stream reset
    /// by the server (`write_timeout`: its response made no progress).
    pub fn stream_reset(&self, listener: &'static str, reason: &'static str) {
        self.listener_counter("plpp_streams_reset_total", listener, reason)
            .increment(1);
    }

    /// `plpp_response_bytes_held`: encoded responses not yet handed to
    /// their connections in full (the response budget's use).
    pub fn response_bytes_held(&self, bytes: usize) {
        self.gauge("plpp_response_bytes_held", &[])
            .set(bytes as f64);
    }

    /// `plpp_request_bytes_held`: request bodies read and not yet decoded,
    /// both listeners (the request budget's use).
    pub fn request_bytes_held(&self, bytes: usize) {
        self.gauge("plpp_request_bytes_held", &[]).set(bytes as f64);
    }

    /// `plpp_dropped_total{reason}`: queued work never run (`deadline`,
    /// `cancelled`), a model run stopped midway because nobody waited for
    /// it any more (`abandoned_run`, one per batch), or work refused
    /// (`queue_full` for the model queue, `gdc_full` for the GDC stage,
    /// `response_budget` while the response budget is spent,
    /// `request_budget` when a request body does not fit in the request
    /// budget).
    pub fn dropped(&self, reason: &'static str) {
        self.counter("plpp_dropped_total", &[("reason", reason.to_string())])
            .increment(1);
    }

    /// `plpp_auth_refused_total{reason}`: requests refused for their
    /// `authorization` header (`missing`, `malformed`, `wrong`).
    pub fn auth_refused(&self, reason: &'static str) {
        self.counter("plpp_auth_refused_total", &[("reason", reason.to_string())])
            .increment(1);
    }

    /// Per-range stereo-vs-LiDAR bias (stereo minus LiDAR, metres):
    /// `plpp_stereo_lidar_bias_metres{range}` (last request) and
    /// `plpp_stereo_lidar_bias_ewma_metres{range}` (moving average). A rig
    /// whose calibration drifts shows a growing bias, mostly at range.
    pub fn range_bias(&self, stats: &RangeStats) {
        let biases: Vec<Option<f64>> = stats.bins.iter().map(|b| b.bias).collect();
        let avgs = self
            .bias_ewma
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .update(&biases);
        for (bin, avg) in stats.bins.iter().zip(avgs) {
            let (Some(b), Some(next)) = (bin.bias, avg) else {
                continue;
            };
            let range = format!("{}-{}", bin.lo, bin.hi);
            self.gauge("plpp_stereo_lidar_bias_metres", &[("range", range.clone())])
                .set(b);
            self.gauge("plpp_stereo_lidar_bias_ewma_metres", &[("range", range)])
                .set(next);
        }
    }

    /// The rig estimate of the last request and its moving average (the
    /// bias averages' weight): `plpp_rig_disparity_offset_px`,
    /// `plpp_rig_fb_scale`, each also `_ewma`, and the last offset's
    /// uncertainty `plpp_rig_disparity_offset_sigma_px`.
    pub fn rig(&self, r: &RigEstimate) {
        let (o, s) = {
            let mut ewma = self.rig_ewma.lock().unwrap_or_else(|p| p.into_inner());
            (
                moving_average::step(&mut ewma.0, r.offset_px),
                moving_average::step(&mut ewma.1, r.fb_scale),
            )
        };
        self.gauge("plpp_rig_disparity_offset_px", &[])
            .set(r.offset_px);
        self.gauge("plpp_rig_disparity_offset_sigma_px", &[])
            .set(r.offset_sigma_px);
        self.gauge("plpp_rig_fb_scale", &[]).set(r.fb_scale);
        self.gauge("plpp_rig_disparity_offset_px_ewma", &[]).set(o);
        self.gauge("plpp_rig_fb_scale_ewma", &[]).set(s);
    }

    /// A request's self-check: per range, `plpp_self_check_change{range}`
    /// (the last request's estimated change of the median error),
    /// `plpp_self_check_change_ewma{range,client}` (its moving average per
    /// client tag, `super::self_check_gauges`), and
    /// `plpp_self_check_harm_total{range,client}` (requests whose interval
    /// said the correction made the range worse).
    pub fn self_check(&self, check: &SelfCheck, client: &str) {
        let mut avgs = self.self_check.lock().unwrap_or_else(|p| p.into_inner());
        let (tag, updated) = avgs.update(check, client);
        drop(avgs);
        for (range, last, avg) in updated {
            self.gauge("plpp_self_check_change", &[("range", range.clone())])
                .set(last);
            let labels = [("range", range), ("client", tag.clone())];
            self.gauge("plpp_self_check_change_ewma", &labels).set(avg);
        }
        for b in check.harmed() {
            let labels = [
                ("range", format!("{}-{}", b.lo, b.hi)),
                ("client", tag.clone()),
            ];
            self.counter("plpp_self_check_harm_total", &labels)
                .increment(1);
        }
    }

    /// Prometheus text exposition.
    pub fn render(&self) -> String {
        self.recorder.handle().render()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_counts_histograms_and_bias() {
        let m = Metrics::new();
        m.request("Estimate", "ok", 0.2);
        m.request("Estimate", "ok", 0.3);
        m.batch_size(3);
        let stats = crate::stats::range_stats(
            &crate::depth::DepthMap::from_vec(2, 1, vec![11.0, 25.0]).unwrap(),
            &crate::depth::DepthMap::from_vec(2, 1, vec![10.0, 24.0]).unwrap(),
            None,
            &crate::stats::DEFAULT_EDGES,
        )
        .unwrap();
        m.range_bias(&stats);
        let text = m.render();
        assert!(
            text.contains(r#"plpp_requests_total{method="Estimate",status="ok"} 2"#),
            "{text}"
        );
        assert!(
            text.contains(r#"plpp_batch_size_bucket{le="2"} 0"#),
            "{text}"
        );
        assert!(
            text.contains(r#"plpp_batch_size_bucket{le="3"} 1"#),
            "{text}"
        );
        assert!(
            text.contains(r#"plpp_stereo_lidar_bias_metres{range="10-20"} 1"#),
            "{text}"
        );
        assert!(
            !text.contains(r#"range="0-10""#),
            "empty bins have no gauge: {text}"
        );
    }
}
