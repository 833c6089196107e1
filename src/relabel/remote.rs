//! The remote engine (`--server ADDR[,ADDR...]`): the model stage runs on
//! `plpp serve` instances over gRPC instead of in this process; reading,
//! GDC and writing stay here, so the outputs are the in-process engine's
//! for the same model (a server asked for one pair per batch, as here,
//! gives the same depth).
//!
//! Each frame is one `Estimate` call without LiDAR (GDC off), asking for
//! the float32 depth. Servers are taken round robin; at most
//! `in_flight_per_server` calls wait on each; frames leave the stage in
//! the order they came (a window of calls in flight, answered in order).
//! RESOURCE_EXHAUSTED: wait the server's `retry-after` (at least the
//! current backoff, doubling up to `max_backoff`) and try the next server;
//! UNAVAILABLE: the next server at once, backing off once every server has
//! refused in turn; every call carries what is left of the frame's
//! deadline, and a frame whose deadline passes fails at the model stage.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender};
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use tokio::sync::Semaphore;
use tonic::Code;
use tracing::{debug, info};

use super::estimate::Estimated;
use super::failures::{FrameFailure, Stage};
use super::inputs::Loaded;
use super::manifest::ModelUsed;
use crate::api::client::{error_chain, Client, ClientSettings, Connector};
use crate::api::proto as pb;
use crate::depth::DepthMap;
use crate::error::{Error, Result};

/// How the remote engine calls its servers.
#[derive(Clone, Debug)]
pub struct RemoteSettings {
    /// `host:port` (or `http://host:port`, `https://host:port`) of each
    /// server.
    pub servers: Vec<String>,
    pub in_flight_per_server: usize,
    /// Per frame, from its first call to its answer.
    pub deadline: Duration,
    pub max_backoff: Duration,
    /// TLS trust, the bearer token and the message limit of every call.
    pub client: ClientSettings,
}

/// The shared state of the calls.
struct Calls {
    clients: Vec<Client>,
    slots: Vec<Arc<Semaphore>>,
    next: AtomicUsize,
    settings: RemoteSettings,
    /// The servers' model's `[depth_min, depth_max]` (m).
    depth_range: (f32, f32),
}

/// Connected servers and the runtime their calls run on.
pub struct Remote {
    runtime: tokio::runtime::Runtime,
    calls: Arc<Calls>,
    model: ModelUsed,
}

impl Remote {
    /// Prepares a channel to every server (connected on first use, so a
    /// server that is down at the start is only skipped) and asks the
    /// first server that answers which model they run. Every server of a
    /// job must run the same model and settings: the caller's
    /// responsibility, as with any load-balanced service.
    pub fn connect(settings: RemoteSettings) -> Result<Remote> {
        if settings.servers.is_empty() {
            return Err(Error::invalid("server", "no server address"));
        }
        if settings.in_flight_per_server == 0 {
            return Err(Error::invalid("server-in-flight", "must be at least 1"));
        }
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("plpp-relabel-grpc")
            .enable_all()
            .build()
            .map_err(|e| Error::Internal(format!("cannot start the gRPC runtime: {e}")))?;
        let connector = Connector::new(settings.client.clone())?;
        let clients = {
            let _g = runtime.enter();
            settings
                .servers
                .iter()
                .map(|a| connector.connect_lazy(a))
                .collect::<Result<Vec<_>>>()?
        };
        let (model, depth_range) = runtime
            .block_on(model_info(&clients, &settings.servers))
            .map_err(|e| match e {
                Error::Model(m)
                    if !connector.has_ca()
                        && settings.servers.iter().any(|a| a.starts_with("https://")) =>
                {
                    Error::Model(format!(
                        "{m}; https servers were checked against the system's CA certificates: --server-ca names a private CA"
                    ))
                }
                e => e,
            })?;
        info!(
            servers = settings.servers.len(),
            model = %model.name,
            backend = %model.backend,
            "remote engine: servers answer"
        );
        let slots = settings
            .servers
            .iter()
            .map(|_| Arc::new(Semaphore::new(settings.in_flight_per_server)))
            .collect();
        Ok(Remote {
            runtime,
            calls: Arc::new(Calls {
                clients,
                slots,
                next: AtomicUsize::new(0),
                settings,
                depth_range,
            }),
            model,
        })
    }

    pub fn model(&self) -> &ModelUsed {
        &self.model
    }

    /// One frame, waiting for its answer (the sequential engine).
    pub fn estimate(&self, l: Loaded) -> std::result::Result<Estimated, FrameFailure> {
        self.runtime.block_on(self.calls.clone().estimate(l))
    }

    /// The model stage of the pipeline: frames from `from`, estimates to
    /// `to`, in order, with up to servers x in-flight calls at once.
    pub fn stage(
        &self,
        from: Receiver<std::result::Result<Loaded, FrameFailure>>,
        to: SyncSender<std::result::Result<Estimated, FrameFailure>>,
    ) {
        let window = self.calls.slots.len() * self.calls.settings.in_flight_per_server;
        let calls = self.calls.clone();
        self.runtime.block_on(async move {
            let (tx, rx) = tokio::sync::mpsc::channel(window);
            // The reader's channel is a std one: a blocking task bridges it.
            let bridge = tokio::task::spawn_blocking(move || {
                for item in from {
                    if tx.blocking_send(item).is_err() {
                        break;
                    }
                }
            });
            let mut answers = tokio_stream::wrappers::ReceiverStream::new(rx)
                .map(|item: std::result::Result<Loaded, FrameFailure>| {
                    let calls = calls.clone();
                    async move {
                        let l = item?;
                        let id = l.id.clone();
                        // A task per call, so calls progress while the
                        // writer side is blocked on a full channel.
                        tokio::spawn(calls.estimate(l)).await.unwrap_or_else(|e| {
                            Err(FrameFailure::new(
                                &id,
                                Stage::Model,
                                Error::Internal(format!("a gRPC call task failed: {e}")),
                            ))
                        })
                    }
                })
                .buffered(window);
            while let Some(r) = answers.next().await {
                // Blocks this thread (not a runtime worker) while the GDC
                // stage is busy: back-pressure on the calls.
                if to.send(r).is_err() {
                    break;
                }
            }
            drop(answers);
            let _ = bridge.await;
        });
    }
}

async fn model_info(clients: &[Client], addrs: &[String]) -> Result<(ModelUsed, (f32, f32))> {
    let mut errors = Vec::new();
    for (c, a) in clients.iter().zip(addrs) {
        let mut req = tonic::Request::new(pb::GetModelInfoRequest {});
        req.set_timeout(Duration::from_secs(10));
        match c.clone().get_model_info(req).await {
            Ok(r) => {
                let m = r.into_inner();
                let used = ModelUsed {
                    name: m.name,
                    version: m.version,
                    backend: m.backend,
                    precision: m.precision,
                    model_file: m.model_file,
                };
                return Ok((used, (m.depth_min, m.depth_max)));
            }
            Err(s) => errors.push(format!("{a}: {}", with_sources(&s))),
        }
    }
    Err(Error::Model(format!(
        "no server answered GetModelInfo ({})",
        errors.join("; ")
    )))
}

/// A status's message and the errors under it.
fn with_sources(s: &tonic::Status) -> String {
    error_chain(s.message(), std::error::Error::source(s))
}

/// The server's `retry-after` (seconds), if it sent one.
fn retry_after(s: &tonic::Status) -> Option<Duration> {
    let v = s.metadata().get("retry-after")?.to_str().ok()?;
    v.trim()
        .parse::<f64>()
        .ok()
        .filter(|x| x.is_finite() && *x >= 0.0)
        .map(Duration::from_secs_f64)
}

/// The request for one frame: the decoded pair as raw RGB (the server
/// then sees exactly the pixels decoded here), the calibration's values,
/// no LiDAR, the float32 depth back.
fn request(l: &Loaded) -> pb::EstimateRequest {
    let raw = |img: &crate::rgb::RgbImage| pb::Image {
        kind: Some(pb::image::Kind::Raw(pb::RawImage {
            width: img.width as u32,
            height: img.height as u32,
            rgb: img.data.clone(),
        })),
    };
    let c = &l.calib;
    pb::EstimateRequest {
        request_id: format!("relabel-{}", l.id),
        left: Some(raw(&l.left)),
        right: Some(raw(&l.right)),
        calib: Some(pb::Calibration {
            kind: Some(pb::calibration::Kind::Structured(
                pb::StructuredCalibration {
                    fu: c.fu,
                    fv: c.fv,
                    cu: c.cu,
                    cv: c.cv,
                    bx: c.bx(),
                    by: c.by(),
                    baseline: c.baseline,
                    velo_to_rect: c.velo_to_rect.iter().flatten().copied().collect(),
                },
            )),
        }),
        lidar: None,
        ground_truth_points: Vec::new(),
        options: Some(pb::Options {
            gdc: Some(false),
            outputs: Some(pb::OutputOptions {
                depth: Some(true),
                corrected_depth: Some(false),
                depth_format: pb::DepthFormat::Float32 as i32,
                ..Default::default()
            }),
            ..Default::default()
        }),
        sweeps: Vec::new(),
        pose: None,
    }
}

/// The float32 depth of a response, checked against the pair's size.
fn depth_of(r: pb::EstimateResponse, w: usize, h: usize) -> Result<DepthMap> {
    let d = r
        .depth
        .ok_or_else(|| Error::Model("the server sent no depth map".into()))?;
    if (d.width as usize, d.height as usize) != (w, h) || d.data.len() != w * h * 4 {
        return Err(Error::Model(format!(
            "the server's depth is {}x{} ({} bytes), the pair {w}x{h}",
            d.width,
            d.height,
            d.data.len()
        )));
    }
    let data = d
        .data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    DepthMap::from_vec(w, h, data)
}

impl Calls {
    async fn estimate(self: Arc<Self>, l: Loaded) -> std::result::Result<Estimated, FrameFailure> {
        let t0 = Instant::now();
        let fail = |e| FrameFailure::new(&l.id, Stage::Model, e);
        let deadline = t0 + self.settings.deadline;
        let req = request(&l);
        let n = self.clients.len();
        let mut backoff = Duration::from_millis(100);
        let mut unavailable_in_a_row = 0;
        let depth = loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(fail(Error::DeadlineExceeded(format!(
                    "no server answered within {:.0} s",
                    self.settings.deadline.as_secs_f64()
                ))));
            }
            let k = self.next.fetch_add(1, Ordering::Relaxed) % n;
            let permit = tokio::time::timeout(left, self.slots[k].clone().acquire_owned()).await;
            let Ok(Ok(_permit)) = permit else {
                continue; // the deadline check above ends the frame
            };
            let mut call = tonic::Request::new(req.clone());
            call.set_timeout(left);
            let status = match self.clients[k].clone().estimate(call).await {
                Ok(r) => {
                    break depth_of(r.into_inner(), l.left.width, l.left.height).map_err(fail)?
                }
                Err(s) => s,
            };
            let server = &self.settings.servers[k];
            match status.code() {
                Code::ResourceExhausted => {
                    let wait = retry_after(&status).unwrap_or_default().max(backoff);
                    debug!(
                        id = l.id,
                        server,
                        wait_ms = wait.as_millis() as u64,
                        "server full: retrying"
                    );
                    tokio::time::sleep(wait.min(left)).await;
                    backoff = (backoff * 2).min(self.settings.max_backoff);
                }
                Code::Unavailable => {
                    debug!(
                        id = l.id,
                        server,
                        error = status.message(),
                        "server unavailable: next server"
                    );
                    unavailable_in_a_row += 1;
                    if unavailable_in_a_row % n == 0 {
                        tokio::time::sleep(backoff.min(left)).await;
                        backoff = (backoff * 2).min(self.settings.max_backoff);
                    }
                }
                Code::DeadlineExceeded => {
                    return Err(fail(Error::DeadlineExceeded(format!(
                        "{server}: {}",
                        status.message()
                    ))))
                }
                Code::InvalidArgument => {
                    return Err(fail(Error::invalid(
                        "request",
                        format!("{server}: {}", status.message()),
                    )))
                }
                _ => {
                    return Err(fail(Error::Model(format!(
                        "{server}: {:?}: {}",
                        status.code(),
                        status.message()
                    ))))
                }
            }
        };
        // The servers' Estimate does not return the spread map.
        Ok(Estimated::from_loaded(l, depth, None, self.depth_range, t0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retry_after_is_read_in_seconds_and_bad_values_ignored() {
        let mut s = tonic::Status::resource_exhausted("full");
        assert_eq!(retry_after(&s), None);
        s.metadata_mut().insert("retry-after", "2".parse().unwrap());
        assert_eq!(retry_after(&s), Some(Duration::from_secs(2)));
        s.metadata_mut()
            .insert("retry-after", "soon".parse().unwrap());
        assert_eq!(retry_after(&s), None);
    }
}
