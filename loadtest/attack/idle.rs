//! Connections that cost the attacker a file descriptor and nothing else:
//! HTTP/2 connections that send the preface and SETTINGS and then nothing
//! (never a stream, never a PING answer), on either port; and plain TCP
//! connections that send nothing at all.

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

use super::h2raw;
use super::hold::{held, until_closed};
use super::{Ctx, Outcome};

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
pub(crate) async fn h2_idle(ctx: &Ctx, grpc: bool) -> Outcome {
    let addr = if grpc { ctx.grpc } else { ctx.http };
    held(addr, ctx.scale.connections, ctx, h2_silent).await
}

/// TCP connections that send nothing, on the REST port.
pub(crate) async fn silent_tcp(ctx: &Ctx) -> Outcome {
    held(ctx.http, ctx.scale.connections, ctx, tcp_silent).await
}
