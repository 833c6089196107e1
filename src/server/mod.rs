//! The composition root: configuration, start-up (backend, model thread,
//! GDC pool, both listeners), serving and shutdown. Dependencies run one
//! way: server -> api -> service -> numerics.
//!
//! Shutdown: both listeners stop accepting, in-flight requests finish (the
//! model thread drains its queue before it exits), bounded by
//! `shutdown_grace_s`; then `serve` returns `Ok` and the process exits 0.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;
use tokio::task::JoinHandle;
use tracing::{info, warn};

pub(crate) mod config;

pub use config::Config;

use crate::api;
use crate::error::{Error, Result};
use crate::service::batcher::{BatchSettings, Batcher};
use crate::service::engine::EngineSettings;
use crate::service::metrics::Metrics;
use crate::service::pool::GdcPool;
use crate::service::Engine;
use crate::stereo::{resolve_model_path, StereoBackend};

/// A started server.
pub struct RunningServer {
    pub grpc_addr: SocketAddr,
    pub http_addr: SocketAddr,
    pub engine: Arc<Engine>,
    shutdown: watch::Sender<bool>,
    task: JoinHandle<Result<()>>,
    grace: Duration,
}

impl RunningServer {
    /// Stops accepting; in-flight requests go on to the end.
    pub fn shutdown(&self) {
        self.engine.start_draining();
        let _ = self.shutdown.send(true);
    }

    /// Waits until both servers and the model thread have finished, at most
    /// the configured grace period after `shutdown`.
    pub async fn wait(self) -> Result<()> {
        let grace = self.grace;
        let mut rx = self.shutdown.subscribe();
        let task = self.task;
        // Keep the engine alive only through the servers.
        drop(self.engine);
        tokio::pin!(task);
        tokio::select! {
            r = &mut task => return r.map_err(|e| Error::Internal(format!("server task: {e}")))?,
            _ = rx.wait_for(|s| *s) => {}
        }
        match tokio::time::timeout(grace, task).await {
            Ok(r) => r.map_err(|e| Error::Internal(format!("server task: {e}")))?,
            Err(_) => {
                warn!(
                    grace_s = grace.as_secs(),
                    "shutdown grace period over: in-flight work abandoned"
                );
                Ok(())
            }
        }
    }
}

fn bind_err(addr: SocketAddr, e: std::io::Error) -> Error {
    Error::invalid("listen address", format!("cannot bind {addr}: {e}"))
}

/// Loads the configured model, starts the workers and both servers. Port 0
/// picks free ports (see `grpc_addr`, `http_addr`).
pub async fn start(config: &Config) -> Result<RunningServer> {
    // Bad TLS or token files fail before the model spends seconds loading.
    config.tls()?;
    config.auth()?;
    let path = resolve_model_path(config.model.clone());
    let flags = config.stereo.clone();
    let backend = tokio::task::spawn_blocking(move || flags.load(&path))
        .await
        .map_err(|e| Error::Internal(format!("model loading task: {e}")))??;
    start_with(config, backend).await
}

/// Starts the workers and both servers around an already loaded backend
/// (tests pass the fake one).
pub async fn start_with(config: &Config, backend: Box<dyn StereoBackend>) -> Result<RunningServer> {
    let tls = config.tls()?;
    if let Some(t) = &tls {
        t.files.watch(Duration::from_secs(config.tls_reload_s));
    }
    let tls = tls.map(|t| t.acceptor);
    let auth = config.auth()?;
    if let Some(a) = &auth {
        a.watch(Duration::from_secs(config.auth_reload_s));
    }
    let metrics = Arc::new(Metrics::new());
    let settings = BatchSettings {
        max_batch_size: config.max_batch_size,
        max_queue_delay: config.max_queue_delay(),
        capacity: config.queue_capacity,
    };
    let (batcher, model_thread) =
        Batcher::start(backend, settings, !config.no_warmup, metrics.clone())?;
    let gdc = GdcPool::new(
        config.gdc_workers(),
        config.gdc_queue_capacity,
        metrics.clone(),
    )?;
    let engine = Engine::new(
        batcher,
        gdc,
        metrics.clone(),
        EngineSettings {
            stall_bound: Duration::from_secs(config.gdc_stall_s),
            max_pixels: config.max_pixels,
        },
    );

    let grpc_listener = api::listener::bind(config.grpc_addr, config.listen_backlog)
        .map_err(|e| bind_err(config.grpc_addr, e))?;
    let http_listener = api::listener::bind(config.http_addr, config.listen_backlog)
        .map_err(|e| bind_err(config.http_addr, e))?;
    let grpc_addr = grpc_listener
        .local_addr()
        .map_err(|e| bind_err(config.grpc_addr, e))?;
    let http_addr = http_listener
        .local_addr()
        .map_err(|e| bind_err(config.http_addr, e))?;
    let (shutdown, _) = watch::channel(false);

    let state = api::State::new(engine.clone(), metrics, config.api_settings()).secured(tls, auth);
    let grpc = api::grpc::serve(state.clone(), grpc_listener, stopped(&shutdown))?;
    let http = api::rest::serve(state, http_listener, stopped(&shutdown));
    info!(%grpc_addr, %http_addr, "plpp serving");
    let task = tokio::spawn(async move {
        let (g, h) = tokio::join!(grpc, http);
        // The servers have dropped the engine: the model thread finishes
        // what is queued and exits.
        let _ = tokio::task::spawn_blocking(move || model_thread.join()).await;
        info!("plpp stopped");
        g.and(h)
    });
    Ok(RunningServer {
        grpc_addr,
        http_addr,
        engine,
        shutdown,
        task,
        grace: Duration::from_secs(config.shutdown_grace_s),
    })
}

/// A future that completes when `shutdown` is signalled.
fn stopped(
    shutdown: &watch::Sender<bool>,
) -> impl std::future::Future<Output = ()> + Send + 'static {
    let mut rx = shutdown.subscribe();
    async move {
        let _ = rx.wait_for(|s| *s).await;
    }
}

/// Serves until SIGTERM or SIGINT, then shuts down gracefully.
pub async fn serve(config: Config) -> Result<()> {
    let server = start(&config).await?;
    wait_for_signal().await;
    info!("signal received: draining");
    server.shutdown();
    server.wait().await
}

async fn wait_for_signal() {
    use tokio::signal::unix::{signal, SignalKind};
    match (
        signal(SignalKind::terminate()),
        signal(SignalKind::interrupt()),
    ) {
        (Ok(mut term), Ok(mut int)) => {
            tokio::select! {
                _ = term.recv() => {}
                _ = int.recv() => {}
            }
        }
        _ => {
            warn!("cannot install signal handlers; stopping on ctrl-c only");
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}
