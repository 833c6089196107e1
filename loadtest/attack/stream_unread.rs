//! An EstimateStream that sends frame after frame (up to the scale's
//! count, each asking for the largest response) and never reads a
//! response: it grants the server no window, so that the server can send
//! nothing past the first 64 KiB and must stop reading by itself.

use std::time::Duration;

use prost::Message;

use super::h2raw::{self, Stingy};
use super::{Ctx, Notes, Outcome};

pub(crate) async fn run(ctx: &Ctx) -> Outcome {
    let mut notes = Notes::new();
    let Some(mut c) = Stingy::open(ctx.grpc, &[]).await else {
        return Outcome::failed(notes, "could not open the HTTP/2 connection".into());
    };
    let msg = h2raw::grpc_message(&ctx.largest.encode_to_vec(), false);
    let mut sent = 0usize;
    let send = async {
        c.headers(
            1,
            &h2raw::grpc_headers("/plpp.v1.Plpp/EstimateStream", &[]),
            false,
        )
        .await?;
        for _ in 0..ctx.scale.stream_messages {
            c.data(1, &msg, false).await?;
            sent += 1;
        }
        // All sent: go on reading (and granting nothing) to the end.
        while c.pump(Duration::from_secs(3600)).await.is_some() {}
        None::<()>
    };
    let closed = tokio::select! {
        _ = send => true,
        _ = tokio::time::sleep_until(ctx.until.into()) => false,
    };
    notes.insert("messages the server took".into(), sent.into());
    notes.insert("message bytes".into(), msg.len().into());
    notes.insert("response bytes let through".into(), c.data_in.into());
    notes.insert("streams reset by the server".into(), c.resets.into());
    notes.insert("connection closed by the server".into(), closed.into());
    Outcome::observed(notes)
}
