//! Connections that cost the attacker a file descriptor and nothing else:
//! HTTP/2 connections that send the preface and SETTINGS and then nothing
//! (never a stream, never a PING answer), on either port; and plain TCP
//! connections that send nothing at all.

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

use super::h2raw;
use super::hold::{hold, until_closed};
use super::{Ctx, Notes, Outcome};

async fn h2_silent(mut s: TcpStream) {
    if s.write_all(&h2raw::hello()).await.is_err() {
        return;
    }
    until_closed(&mut s).await;
}

async fn tcp_silent(mut s: TcpStream) {
    until_closed(&mut s).await;
}

/// HTTP/2 connections with no stream, on the gRPC port (`grpc`) or the
/// REST port (h2c with prior knowledge).
pub async fn h2_idle(ctx: &Ctx, grpc: bool) -> Outcome {
    let addr = if grpc { ctx.grpc } else { ctx.http };
    let held = hold(
        addr,
        ctx.scale.connections,
        ctx.until,
        ctx.scale.reopen,
        h2_silent,
    )
    .await;
    let mut notes = Notes::new();
    held.notes(&mut notes);
    Outcome::observed(notes)
}

/// TCP connections that send nothing, on the REST port.
pub async fn silent_tcp(ctx: &Ctx) -> Outcome {
    let held = hold(
        ctx.http,
        ctx.scale.connections,
        ctx.until,
        ctx.scale.reopen,
        tcp_silent,
    )
    .await;
    let mut notes = Notes::new();
    held.notes(&mut notes);
    Outcome::observed(notes)
}
