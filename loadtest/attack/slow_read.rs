//! Slow readers: clients that ask for the largest response (float32 depth
//! and the whole point cloud of a KITTI-sized frame) and never read it.
//! Over HTTP/1 (REST) the client sends its request and then never reads
//! the socket; over HTTP/2 (gRPC) it reads frames but grants the server
//! no window, so that the server can send nothing past the first 64 KiB.
//! At the end, the connections still open, the class waits for the server
//! to finish the work and reports the RSS then: what slow readers pin.

use std::future::Future;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use prost::Message;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use tokio::sync::watch;

use super::h2raw::{self, Stingy};
use super::{Ctx, Notes, Outcome};

/// When the `i`th of `n` slow readers starts: spread over the first half
/// of the attack, so that the server admits them as it frees room (all at
/// once, most would be refused by the queue limit before any work).
fn start_of(ctx: &Ctx, i: usize, n: usize) -> tokio::time::Instant {
    let half = ctx
        .until
        .saturating_duration_since(std::time::Instant::now())
        / 2;
    tokio::time::Instant::now() + half.mul_f64(i as f64 / n.max(1) as f64)
}

/// Runs `n` slow readers (`one()` each, started spread over the first
/// half of the attack) until the attack ends; then, their connections
/// still open, waits for the server to finish the work they caused and
/// samples its RSS: what they pin. Returns that RSS (MiB).
async fn drive<F, Fut>(ctx: &Ctx, n: usize, one: F) -> Option<f64>
where
    F: Fn() -> Fut,
    Fut: Future<Output = ()> + Send + 'static,
{
    let (release, released) = watch::channel(false);
    let mut tasks = Vec::new();
    for i in 0..n {
        let (client, mut released) = (one(), released.clone());
        let start = start_of(ctx, i, n);
        tasks.push(tokio::spawn(async move {
            tokio::time::sleep_until(start).await;
            tokio::select! {
                _ = client => {}
                _ = released.wait_for(|r| *r) => {}
            }
        }));
    }
    tokio::time::sleep_until(ctx.until.into()).await;
    let pinned = settled_rss(ctx).await;
    let _ = release.send(true);
    for t in tasks {
        let _ = t.await;
    }
    pinned
}

/// The server's RSS once it has no work left (nothing queued, no GDC
/// worker busy, no request finished for 0.5 s), waiting 20 s at most.
async fn settled_rss(ctx: &Ctx) -> Option<f64> {
    let t0 = std::time::Instant::now();
    let mut last = None;
    while t0.elapsed() < Duration::from_secs(20) {
        if let Ok((200, text)) =
            super::honest::http_text(ctx.http, "/metrics", Duration::from_secs(2)).await
        {
            let answered: f64 = text
                .lines()
                .filter(|l| l.starts_with("plpp_requests_total"))
                .filter_map(|l| l.rsplit_once(' ')?.1.parse::<f64>().ok())
                .sum();
            let idle = super::metric(&text, "plpp_queue_depth") == Some(0.0)
                && super::metric(&text, "plpp_gdc_busy_workers") == Some(0.0);
            if idle && last == Some(answered) {
                break;
            }
            last = idle.then_some(answered);
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    ctx.pid.and_then(super::server::rss_mib)
}

/// REST: `POST /v1/estimate`, then nothing (the connection is kept until
/// the attack ends; its response, sent or not, is never read).
pub(crate) async fn rest(ctx: &Ctx) -> Outcome {
    let request = Arc::new(super::payload::rest_raw(&ctx.largest));
    let counts: Arc<[AtomicUsize; 2]> = Arc::default();
    let (r, c, addr) = (request.clone(), counts.clone(), ctx.http);
    let pinned = drive(ctx, ctx.scale.slow_readers, move || {
        let (request, counts) = (r.clone(), c.clone());
        async move {
            let Ok(mut c) = TcpStream::connect(addr).await else {
                return;
            };
            counts[0].fetch_add(1, Ordering::Relaxed);
            if c.write_all(&request).await.is_ok() {
                counts[1].fetch_add(1, Ordering::Relaxed);
            }
            // Never read; hold the connection until released.
            std::future::pending::<()>().await;
        }
    })
    .await;
    let mut notes = Notes::new();
    for (k, i) in [("connections opened", 0), ("requests sent in full", 1)] {
        notes.insert(k.into(), counts[i].load(Ordering::Relaxed).into());
    }
    notes.insert("request bytes".into(), request.len().into());
    Outcome::pinning(notes, pinned)
}

/// gRPC: one Estimate per connection, then no window for the response.
pub(crate) async fn grpc(ctx: &Ctx) -> Outcome {
    let msg = Arc::new(h2raw::grpc_message(&ctx.largest.encode_to_vec(), false));
    let block = Arc::new(h2raw::grpc_headers("/plpp.v1.Plpp/Estimate", &[]));
    let counts: Arc<[AtomicUsize; 3]> = Arc::default();
    let (m, b, c, addr) = (msg.clone(), block, counts.clone(), ctx.grpc);
    let pinned = drive(ctx, ctx.scale.slow_readers, move || {
        let (msg, block, counts) = (m.clone(), b.clone(), c.clone());
        async move {
            let Some(mut c) = Stingy::open(addr, &[]).await else {
                return;
            };
            if c.headers(1, &block, false).await.is_none() || c.data(1, &msg, true).await.is_none()
            {
                return;
            }
            counts[0].fetch_add(1, Ordering::Relaxed);
            while let Some(f) = c.pump(Duration::from_secs(3600)).await {
                if f.kind == h2raw::RST_STREAM {
                    counts[1].fetch_add(1, Ordering::Relaxed);
                }
            }
            counts[2].fetch_add(1, Ordering::Relaxed);
        }
    })
    .await;
    let mut notes = Notes::new();
    for (k, i) in [
        ("requests sent in full", 0),
        ("streams reset by the server", 1),
        ("connections closed by the server", 2),
    ] {
        notes.insert(k.into(), counts[i].load(Ordering::Relaxed).into());
    }
    notes.insert("request bytes".into(), msg.len().into());
    Outcome::pinning(notes, pinned)
}
