//! Slow readers: clients that ask for the largest response (float32 depth
//! and the whole point cloud of a KITTI-sized frame) and never read it.
//! Over HTTP/1 (REST) the client sends its request and then never reads
//! the socket; over HTTP/2 (gRPC) it reads frames but grants the server
//! no window, so that the server can send nothing past the first 64 KiB.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use prost::Message;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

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

/// REST: `POST /v1/estimate`, then nothing (the connection is kept until
/// the attack ends; its response, sent or not, is never read).
pub async fn rest(ctx: &Ctx) -> Outcome {
    let request = Arc::new(super::payload::rest_raw(&ctx.largest));
    let counts: Arc<[AtomicUsize; 2]> = Arc::default();
    let n = ctx.scale.slow_readers;
    let mut tasks = Vec::new();
    for i in 0..n {
        let (request, counts, addr, until) = (request.clone(), counts.clone(), ctx.http, ctx.until);
        let start = start_of(ctx, i, n);
        tasks.push(tokio::spawn(async move {
            tokio::time::sleep_until(start).await;
            let run = async {
                let mut c = TcpStream::connect(addr).await.ok()?;
                counts[0].fetch_add(1, Ordering::Relaxed);
                c.write_all(&request).await.ok()?;
                counts[1].fetch_add(1, Ordering::Relaxed);
                // Never read; hold the connection until the attack ends.
                std::future::pending::<()>().await;
                Some(())
            };
            tokio::select! {
                _ = run => {}
                _ = tokio::time::sleep_until(until.into()) => {}
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    let mut notes = Notes::new();
    notes.insert(
        "connections opened".into(),
        counts[0].load(Ordering::Relaxed).into(),
    );
    notes.insert(
        "requests sent in full".into(),
        counts[1].load(Ordering::Relaxed).into(),
    );
    notes.insert("request bytes".into(), request.len().into());
    Outcome::observed(notes)
}

/// gRPC: one Estimate per connection, then no window for the response.
pub async fn grpc(ctx: &Ctx) -> Outcome {
    let msg = Arc::new(h2raw::grpc_message(&ctx.largest.encode_to_vec(), false));
    let block = Arc::new(h2raw::grpc_headers("/plpp.v1.Plpp/Estimate", &[]));
    let counts: Arc<[AtomicUsize; 3]> = Arc::default();
    let mut tasks = Vec::new();
    let n = ctx.scale.slow_readers;
    for i in 0..n {
        let (msg, block, counts) = (msg.clone(), block.clone(), counts.clone());
        let (addr, until) = (ctx.grpc, ctx.until);
        let start = start_of(ctx, i, n);
        tasks.push(tokio::spawn(async move {
            tokio::time::sleep_until(start).await;
            let run = async {
                let mut c = Stingy::open(addr, &[]).await?;
                c.headers(1, &block, false).await?;
                c.data(1, &msg, true).await?;
                counts[0].fetch_add(1, Ordering::Relaxed);
                while let Some(f) = c.pump(std::time::Duration::from_secs(3600)).await {
                    if f.kind == h2raw::RST_STREAM {
                        counts[1].fetch_add(1, Ordering::Relaxed);
                    }
                }
                Some(())
            };
            tokio::select! {
                _ = run => {
                    counts[2].fetch_add(1, Ordering::Relaxed);
                }
                _ = tokio::time::sleep_until(until.into()) => {}
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    let mut notes = Notes::new();
    for (k, i) in [
        ("requests sent in full", 0),
        ("streams reset by the server", 1),
        ("connections closed by the server", 2),
    ] {
        notes.insert(k.into(), counts[i].load(Ordering::Relaxed).into());
    }
    notes.insert("request bytes".into(), msg.len().into());
    Outcome::observed(notes)
}
