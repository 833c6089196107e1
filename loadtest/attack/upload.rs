//! Uploads: clients whose request bodies are the attack. `big-burst`:
//! every connection uploads a full frame (the bundled KITTI frame with its
//! 64-beam scan, asking for float32 depth, corrected depth and the cloud)
//! at once and never reads the answer. `slow-upload`: every connection
//! sends a full frame's headers, then its body at 1 KB/s. Each over HTTP/1
//! (REST), HTTP/2 (REST, h2c with prior knowledge) and gRPC.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use prost::Message;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

use super::h2raw::{self, Stingy};
use super::hold::{hold, until_closed};
use super::{payload, Ctx, Notes, Outcome};

/// The wire an upload class speaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Wire {
    /// REST over HTTP/1.1.
    Http1,
    /// REST over HTTP/2 (prior knowledge).
    H2,
    /// gRPC `Estimate`.
    Grpc,
}

impl Wire {
    /// The listener the wire's uploads go to.
    fn port(self, ctx: &Ctx) -> std::net::SocketAddr {
        match self {
            Wire::Grpc => ctx.grpc,
            Wire::Http1 | Wire::H2 => ctx.http,
        }
    }
}

/// The bytes of one upload: what precedes the body (HTTP/1: the request
/// head; HTTP/2: the header block) and the body.
struct Upload {
    head: Vec<u8>,
    body: Vec<u8>,
}

impl Upload {
    fn new(wire: Wire, ctx: &Ctx) -> Self {
        match wire {
            Wire::Http1 => {
                let body = payload::multipart(&ctx.full);
                Upload {
                    head: payload::rest_head(body.len()),
                    body,
                }
            }
            Wire::H2 => {
                let body = payload::multipart(&ctx.full);
                let content_type = format!("multipart/form-data; boundary={}", payload::BOUNDARY);
                let length = body.len().to_string();
                Upload {
                    head: h2raw::hpack(&[
                        (":method", "POST"),
                        (":scheme", "http"),
                        (":path", "/v1/estimate"),
                        (":authority", "localhost"),
                        ("content-type", &content_type),
                        ("content-length", &length),
                    ]),
                    body,
                }
            }
            Wire::Grpc => Upload {
                head: h2raw::grpc_headers("/plpp.v1.Plpp/Estimate", &[]),
                body: h2raw::grpc_message(&ctx.full.encode_to_vec(), false),
            },
        }
    }
}

/// What the uploaders saw.
#[derive(Default)]
struct Counts {
    opened: AtomicUsize,
    sent_in_full: AtomicUsize,
    body_bytes_sent: AtomicUsize,
}

impl Counts {
    fn notes(&self, notes: &mut Notes) {
        for (k, v) in [
            ("connections opened", &self.opened),
            ("uploads sent in full", &self.sent_in_full),
            ("body bytes sent", &self.body_bytes_sent),
        ] {
            notes.insert(k.into(), v.load(Ordering::Relaxed).into());
        }
    }
}

/// Sends one whole upload on a new connection, then holds the connection
/// without reading from it (HTTP/2: reading only what the upload's flow
/// control needs, and granting the server no window for its answer).
async fn burst_one(wire: Wire, addr: std::net::SocketAddr, up: &Upload, counts: &Counts) {
    match wire {
        Wire::Http1 => {
            let Ok(mut s) = TcpStream::connect(addr).await else {
                return;
            };
            counts.opened.fetch_add(1, Ordering::Relaxed);
            if s.write_all(&up.head).await.is_err() || s.write_all(&up.body).await.is_err() {
                return;
            }
            counts.sent_in_full.fetch_add(1, Ordering::Relaxed);
            counts
                .body_bytes_sent
                .fetch_add(up.body.len(), Ordering::Relaxed);
            std::future::pending::<()>().await;
        }
        Wire::H2 | Wire::Grpc => {
            let Some(mut c) = Stingy::open(addr, &[]).await else {
                return;
            };
            counts.opened.fetch_add(1, Ordering::Relaxed);
            if c.headers(1, &up.head, false).await.is_none()
                || c.data(1, &up.body, true).await.is_none()
            {
                return;
            }
            counts.sent_in_full.fetch_add(1, Ordering::Relaxed);
            counts
                .body_bytes_sent
                .fetch_add(up.body.len(), Ordering::Relaxed);
            std::future::pending::<()>().await;
        }
    }
}

/// `big-burst`: `scale.uploads` connections upload a full frame each, all
/// at once, and never read; they stay open until the attack ends.
pub(crate) async fn big_burst(ctx: &Ctx, wire: Wire) -> Outcome {
    let addr = wire.port(ctx);
    let up = Arc::new(Upload::new(wire, ctx));
    let counts = Arc::new(Counts::default());
    let mut tasks = Vec::new();
    for _ in 0..ctx.scale.uploads {
        let (up, counts) = (up.clone(), counts.clone());
        let until = ctx.until;
        tasks.push(tokio::spawn(async move {
            tokio::select! {
                () = burst_one(wire, addr, &up, &counts) => {}
                () = tokio::time::sleep_until(until.into()) => {}
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    let mut notes = Notes::new();
    counts.notes(&mut notes);
    notes.insert(
        "upload bytes".into(),
        (up.head.len() + up.body.len()).into(),
    );
    Outcome::observed(notes)
}

/// The body's pace: this many bytes each second.
const SLOW_BYTES_PER_S: usize = 1024;

/// Sends the upload's head, then its body at [`SLOW_BYTES_PER_S`], on
/// `s`; returns when the server has closed the connection.
async fn slow_one(wire: Wire, s: TcpStream, up: Arc<Upload>, counts: Arc<Counts>) {
    counts.opened.fetch_add(1, Ordering::Relaxed);
    let pieces = up.body.chunks(SLOW_BYTES_PER_S);
    match wire {
        Wire::Http1 => {
            let (mut r, mut w) = s.into_split();
            let writer = async {
                if w.write_all(&up.head).await.is_err() {
                    return;
                }
                for piece in pieces {
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    if w.write_all(piece).await.is_err() {
                        return;
                    }
                    counts
                        .body_bytes_sent
                        .fetch_add(piece.len(), Ordering::Relaxed);
                }
                counts.sent_in_full.fetch_add(1, Ordering::Relaxed);
                std::future::pending::<()>().await;
            };
            tokio::select! {
                () = writer => {}
                () = until_closed(&mut r) => {}
            }
        }
        Wire::H2 | Wire::Grpc => {
            let Some(mut c) = Stingy::from_stream(s, &[]).await else {
                return;
            };
            if c.headers(1, &up.head, false).await.is_none() {
                return;
            }
            let n = pieces.len();
            'upload: for (i, piece) in pieces.enumerate() {
                // Read what the server sends meanwhile: its answer or a
                // reset ends this upload, and the connection is held, as
                // an HTTP/1 server holds one while it drains the body of
                // a refused upload, until the server closes it.
                let tick = tokio::time::sleep(Duration::from_secs(1));
                tokio::pin!(tick);
                loop {
                    tokio::select! {
                        () = &mut tick => break,
                        f = c.pump(Duration::from_secs(3600)) => match f {
                            None => return,
                            Some(f) if f.stream == 1 && (f.kind == h2raw::HEADERS || f.kind == h2raw::RST_STREAM) => break 'upload,
                            Some(_) => {}
                        },
                    }
                }
                if c.data(1, piece, i + 1 == n).await.is_none() {
                    return;
                }
                counts
                    .body_bytes_sent
                    .fetch_add(piece.len(), Ordering::Relaxed);
                if i + 1 == n {
                    counts.sent_in_full.fetch_add(1, Ordering::Relaxed);
                }
            }
            while c.pump(Duration::from_secs(3600)).await.is_some() {}
        }
    }
}

/// `slow-upload`: `scale.uploads` connections send a full frame's headers,
/// then its body at 1 KB/s, until the attack ends; a connection the server
/// closes is opened again when persistent.
pub(crate) async fn slow_upload(ctx: &Ctx, wire: Wire) -> Outcome {
    let addr = wire.port(ctx);
    let up = Arc::new(Upload::new(wire, ctx));
    let counts = Arc::new(Counts::default());
    let (u, c) = (up.clone(), counts.clone());
    let held = hold(
        addr,
        ctx.scale.uploads,
        ctx.until,
        ctx.scale.reopen,
        move |s| slow_one(wire, s, u.clone(), c.clone()),
    )
    .await;
    let mut notes = Notes::new();
    counts.notes(&mut notes);
    notes.insert(
        "closed by the server".into(),
        held.closed_by_server.load(Ordering::Relaxed).into(),
    );
    notes.insert(
        "upload bytes".into(),
        (up.head.len() + up.body.len()).into(),
    );
    Outcome::observed(notes)
}
