//! Reading and dropping the body of a request refused before its body was
//! read (full queue, no token). Over HTTP/1.1 a server that answers early
//! and closes the connection with the upload still arriving makes the
//! kernel reset it, and a client still writing its body sees "broken pipe"
//! instead of the 429 or 401 it was sent. So the refused body is read and
//! dropped in the background, within the same bounds as a body that is
//! used (`--max-message-mb`, `--body-timeout-s`); nothing of it is kept.
//! A client that asked `Expect: 100-continue` has not sent its body and
//! will not: its body is left alone.

use std::time::Duration;

use axum::body::Body;
use axum::http::{header, HeaderMap};
use futures_util::StreamExt;

/// Drops `body` as it arrives, in a task of its own, up to `max_bytes` and
/// `timeout`, whichever comes first.
pub(crate) fn in_background(headers: &HeaderMap, body: Body, max_bytes: usize, timeout: Duration) {
    let expects_continue = headers
        .get(header::EXPECT)
        .is_some_and(|v| v.as_bytes().eq_ignore_ascii_case(b"100-continue"));
    if expects_continue {
        return;
    }
    tokio::spawn(async move {
        let mut stream = body.into_data_stream();
        let mut read = 0usize;
        let _ = tokio::time::timeout(timeout, async {
            while let Some(Ok(chunk)) = stream.next().await {
                read += chunk.len();
                if read > max_bytes {
                    break;
                }
                // A client that writes fast keeps its socket readable, so
                // without this the task would drop a whole body in one
                // poll while health checks and admitted requests wait
                // behind it on the same worker.
                tokio::task::yield_now().await;
            }
        })
        .await;
    });
}
