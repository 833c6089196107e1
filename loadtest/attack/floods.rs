//! PING and SETTINGS floods: one HTTP/2 connection on the gRPC port
//! sending one kind of frame as fast as it can until the attack ends,
//! reading (and counting) the server's acknowledgements.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

use super::h2raw::{self, frame, read_frame, ACK, PING, SETTINGS};
use super::{Ctx, Notes, Outcome};

#[derive(Clone, Copy)]
pub(crate) enum Flood {
    Ping,
    Settings,
}

pub(crate) async fn run(ctx: &Ctx, kind: Flood) -> Outcome {
    let mut notes = Notes::new();
    let Ok(s) = TcpStream::connect(ctx.grpc).await else {
        return Outcome::failed(notes, "could not connect".into());
    };
    let (mut r, mut w) = s.into_split();
    let one = match kind {
        Flood::Ping => frame(PING, 0, 0, &[7u8; 8]),
        Flood::Settings => h2raw::settings(&[(0x3, 100)]),
    };
    // 64 frames per write.
    let batch: Vec<u8> = one.iter().copied().cycle().take(one.len() * 64).collect();
    let sent = Arc::new(AtomicUsize::new(0));
    let until = ctx.until;
    let t0 = Instant::now();
    let writer = {
        let sent = sent.clone();
        tokio::spawn(async move {
            if w.write_all(&h2raw::hello()).await.is_err() {
                return;
            }
            while Instant::now() < until {
                if w.write_all(&batch).await.is_err() {
                    return;
                }
                sent.fetch_add(64, Ordering::Relaxed);
            }
        })
    };
    let mut acks = 0usize;
    let mut goaway = None;
    let want = match kind {
        Flood::Ping => PING,
        Flood::Settings => SETTINGS,
    };
    while let Some(f) = read_frame(
        &mut r,
        until
            .saturating_duration_since(Instant::now())
            .max(Duration::from_millis(1)),
    )
    .await
    {
        if f.kind == want && f.flags & ACK != 0 {
            acks += 1;
        }
        if let Some(c) = f.goaway_code() {
            goaway = Some(h2raw::code_name(c));
            break;
        }
        if Instant::now() >= until {
            break;
        }
    }
    writer.abort();
    let secs = t0.elapsed().as_secs_f64();
    let sent = sent.load(Ordering::Relaxed);
    notes.insert("frames sent".into(), sent.into());
    notes.insert(
        "frames per second".into(),
        ((sent as f64 / secs) as u64).into(),
    );
    notes.insert("acknowledged".into(), acks.into());
    if let Some(g) = &goaway {
        notes.insert("GOAWAY".into(), g.clone().into());
    }
    Outcome::observed(notes)
}
