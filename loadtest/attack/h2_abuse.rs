//! HTTP/2 protocol abuse on the gRPC port, repeated on a few connections
//! at once until the attack ends: rapid reset (HEADERS then RST_STREAM,
//! 200 times), a CONTINUATION flood (1,000 frames, never END_HEADERS),
//! and a 2 MB header list. Each try reads what the server answers: the
//! GOAWAY's error code, counted.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

use super::h2raw::{self, frame, until_goaway, CONTINUATION, END_HEADERS, HEADERS, RST_STREAM};
use super::{Ctx, Notes, Outcome};

/// Connections trying at once.
const PARALLEL: usize = 4;

/// What one try writes after the preface.
fn abuse_bytes(kind: Abuse) -> Vec<u8> {
    let mut out = h2raw::hello();
    match kind {
        Abuse::RapidReset => {
            let block = h2raw::grpc_headers("/plpp.v1.Plpp/Estimate", &[]);
            for i in 0..200u32 {
                let id = 2 * i + 1;
                out.extend(frame(HEADERS, END_HEADERS, id, &block));
                out.extend(frame(RST_STREAM, 0, id, &h2raw::CANCEL.to_be_bytes()));
            }
        }
        Abuse::Continuation => {
            out.extend(frame(
                HEADERS,
                0,
                1,
                &h2raw::grpc_headers("/plpp.v1.Plpp/Estimate", &[]),
            ));
            let filler = h2raw::hpack(&[("x-filler", &"a".repeat(100))]);
            for _ in 0..1000 {
                out.extend(frame(CONTINUATION, 0, 1, &filler));
            }
        }
        Abuse::BigHeaders => {
            let value = "b".repeat(1024);
            let fields: Vec<(String, &str)> = (0..2048)
                .map(|i| (format!("x-big-{i}"), value.as_str()))
                .collect();
            let refs: Vec<(&str, &str)> = fields.iter().map(|(k, v)| (k.as_str(), *v)).collect();
            let mut block = h2raw::grpc_headers("/plpp.v1.Plpp/Estimate", &[]);
            block.extend(h2raw::hpack(&refs));
            let chunks: Vec<&[u8]> = block.chunks(16 * 1024).collect();
            for (i, c) in chunks.iter().enumerate() {
                let kind = if i == 0 { HEADERS } else { CONTINUATION };
                let flags = if i + 1 == chunks.len() {
                    END_HEADERS
                } else {
                    0
                };
                out.extend(frame(kind, flags, 1, c));
            }
        }
    }
    out
}

#[derive(Clone, Copy)]
pub(crate) enum Abuse {
    RapidReset,
    Continuation,
    BigHeaders,
}

/// One try: the GOAWAY code's name, or what happened instead.
async fn attempt(addr: std::net::SocketAddr, bytes: Arc<Vec<u8>>) -> String {
    let Ok(Ok(s)) = tokio::time::timeout(Duration::from_secs(2), TcpStream::connect(addr)).await
    else {
        return "connect failed".into();
    };
    let (mut r, mut w) = s.into_split();
    // The server may close before all is written: that is an answer too.
    let writer = tokio::spawn(async move {
        let _ = w.write_all(&bytes).await;
        // Keep the write half open until the reader is done.
        tokio::time::sleep(Duration::from_secs(10)).await;
    });
    let got = until_goaway(&mut r, Duration::from_secs(5)).await;
    writer.abort();
    match got {
        Ok(code) => format!("GOAWAY {}", h2raw::code_name(code)),
        Err(e) => e.to_string(),
    }
}

/// Repeats `kind` on [`PARALLEL`] connections until the attack ends;
/// expects every try answered by a GOAWAY with `want`.
pub(crate) async fn run(ctx: &Ctx, kind: Abuse, want: &str) -> Outcome {
    let bytes = Arc::new(abuse_bytes(kind));
    let seen: Arc<Mutex<BTreeMap<String, usize>>> = Arc::default();
    let mut tasks = Vec::new();
    for _ in 0..PARALLEL {
        let (bytes, seen, addr, until) = (bytes.clone(), seen.clone(), ctx.grpc, ctx.until);
        tasks.push(tokio::spawn(async move {
            while Instant::now() < until {
                let got = attempt(addr, bytes.clone()).await;
                *seen
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .entry(got)
                    .or_insert(0) += 1;
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    let seen = std::mem::take(&mut *seen.lock().unwrap_or_else(|p| p.into_inner()));
    let want = format!("GOAWAY {want}");
    let tries: usize = seen.values().sum();
    let expected = if tries > 0 && seen.get(&want) == Some(&tries) {
        Ok(())
    } else {
        Err(format!("every try should end in {want}; seen {seen:?}"))
    };
    let mut notes = Notes::new();
    notes.insert("bytes per try".into(), bytes.len().into());
    notes.insert(
        "answers".into(),
        serde_json::to_value(&seen).unwrap_or_default(),
    );
    Outcome::expecting(notes, expected)
}
