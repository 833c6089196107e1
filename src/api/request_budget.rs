//! The budget of request bytes held in memory across both listeners: a
//! body's bytes count from when they are read off the connection until
//! the request's inputs have been decoded (the raw bytes are dropped
//! then), against `--request-budget-mb`. Without it, a burst of large
//! uploads is read into memory whole however few of them can be served.
//!
//! Bytes are charged as each body frame arrives ([`Counted`]), so a slow
//! upload holds only what it has sent. A frame that does not fit beside
//! what is held is not waited for: the request is refused at once (503 /
//! RESOURCE_EXHAUSTED with `Retry-After`, counted as
//! `plpp_dropped_total{reason="request_budget"}`) and everything it held
//! is released, so no request is left half-read holding memory (a wait
//! would let partial bodies fill the budget and then wait on each other
//! until their body timeouts). The rest of a refused body is read and
//! dropped in the background, as for any refusal before the body
//! (`discard`). While the budget is spent, new requests are refused
//! before their bodies are read.

use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

use bytes::Bytes;
use http_body::{Body, Frame, SizeHint};

use crate::error::{Error, Result};
use crate::service::metrics::Metrics;

type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// Request bytes held, against a limit.
pub struct RequestBudget {
    limit: usize,
    held: AtomicUsize,
    metrics: Arc<Metrics>,
}

impl RequestBudget {
    pub fn new(limit: usize, metrics: Arc<Metrics>) -> Arc<Self> {
        metrics.request_bytes_held(0);
        Arc::new(RequestBudget {
            limit,
            held: AtomicUsize::new(0),
            metrics,
        })
    }

    /// Bytes held now.
    pub fn held(&self) -> usize {
        self.held.load(Ordering::Acquire)
    }

    /// The error a refused request gets (not counted: see [`Slot`]).
    pub fn refusal(&self) -> Error {
        Error::Unavailable(format!(
            "{:.0} MiB of request bodies are held in memory, the server's budget (--request-budget-mb {})",
            self.held() as f64 / f64::from(1 << 20),
            self.limit >> 20
        ))
    }

    /// Refuses a new request, before its body is read, while the budget is
    /// spent.
    pub fn admit(&self) -> Result<()> {
        if self.held() >= self.limit {
            self.metrics.dropped("request_budget");
            return Err(self.refusal());
        }
        Ok(())
    }

    /// Charges `bytes` when they fit beside what is held (a frame larger
    /// than the whole budget fits when nothing else is held).
    fn try_charge(&self, bytes: usize) -> bool {
        let mut held = self.held();
        loop {
            if held > 0 && held.saturating_add(bytes) > self.limit {
                return false;
            }
            match self.held.compare_exchange_weak(
                held,
                held + bytes,
                Ordering::AcqRel,
                Ordering::Acquire,
            ) {
                Ok(_) => {
                    self.metrics.request_bytes_held(held + bytes);
                    return true;
                }
                Err(now) => held = now,
            }
        }
    }

    fn release(&self, bytes: usize) {
        if bytes == 0 {
            return;
        }
        let now = self.held.fetch_sub(bytes, Ordering::AcqRel) - bytes;
        self.metrics.request_bytes_held(now);
    }

    /// A new request's account.
    pub fn slot(self: &Arc<Self>) -> Arc<Slot> {
        Arc::new(Slot {
            budget: self.clone(),
            bytes: AtomicUsize::new(0),
            refused: AtomicBool::new(false),
        })
    }
}

/// One request's bytes in the budget, charged as its body arrives;
/// released when the slot is dropped or its bytes are taken over by a
/// [`RawBytes`].
pub struct Slot {
    budget: Arc<RequestBudget>,
    bytes: AtomicUsize,
    refused: AtomicBool,
}

impl Slot {
    /// Charges one frame; false (and the refusal counted, once) when it
    /// does not fit.
    fn charge(&self, bytes: usize) -> bool {
        if self.budget.try_charge(bytes) {
            self.bytes.fetch_add(bytes, Ordering::AcqRel);
            return true;
        }
        if !self.refused.swap(true, Ordering::AcqRel) {
            self.budget.metrics.dropped("request_budget");
        }
        false
    }

    /// Whether a frame of this request was refused.
    pub fn refused(&self) -> bool {
        self.refused.load(Ordering::Acquire)
    }

    /// Bytes charged and not yet taken.
    pub fn bytes(&self) -> usize {
        self.bytes.load(Ordering::Acquire)
    }

    /// The bytes charged so far, now held by the returned value (the
    /// request's parsed inputs hold them until they are decoded).
    pub fn take(&self) -> RawBytes {
        RawBytes {
            budget: self.budget.clone(),
            bytes: self.bytes.swap(0, Ordering::AcqRel),
        }
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        self.budget.release(*self.bytes.get_mut());
    }
}

/// Bytes of one request's inputs in the budget; released when dropped.
pub struct RawBytes {
    budget: Arc<RequestBudget>,
    bytes: usize,
}

impl RawBytes {
    pub fn bytes(&self) -> usize {
        self.bytes
    }
}

impl Drop for RawBytes {
    fn drop(&mut self) {
        self.budget.release(self.bytes);
    }
}

/// How the rest of a refused body is read and dropped.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Drain {
    pub max_bytes: usize,
    pub timeout: Duration,
}

/// A request body whose frames are charged to a [`Slot`] as they arrive.
/// A frame that does not fit ends the body with `refuse()`'s error, and
/// the rest of the body is drained in the background when `drain` says so.
pub(crate) struct Counted<B> {
    inner: Option<B>,
    slot: Arc<Slot>,
    refuse: fn(Error) -> BoxError,
    drain: Option<Drain>,
    /// The body must have ended by then (see [`Counted::within`]).
    deadline: Option<(Pin<Box<tokio::time::Sleep>>, Duration)>,
}

impl<B> Counted<B> {
    pub(crate) fn new(
        inner: B,
        slot: Arc<Slot>,
        refuse: fn(Error) -> BoxError,
        drain: Option<Drain>,
    ) -> Self {
        Counted {
            inner: Some(inner),
            slot,
            refuse,
            drain,
            deadline: None,
        }
    }

    /// Ends the body with a `ReadTimeout` (`--body-timeout-s`) when it has
    /// not ended `timeout` from now: gRPC has no other bound on how long a
    /// message may take to arrive (REST bounds its whole parse instead).
    pub(crate) fn within(mut self, timeout: Duration) -> Self {
        self.deadline = Some((Box::pin(tokio::time::sleep(timeout)), timeout));
        self
    }
}

/// The refusal as a plain error (REST maps it from the slot).
pub(crate) fn plain_refusal(e: Error) -> BoxError {
    Box::new(e)
}

impl<B> Body for Counted<B>
where
    B: Body<Data = Bytes> + Unpin + Send + 'static,
    B::Error: Into<BoxError>,
{
    type Data = Bytes;
    type Error = BoxError;

    fn poll_frame(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<std::result::Result<Frame<Bytes>, BoxError>>> {
        let this = self.get_mut();
        let Some(inner) = this.inner.as_mut() else {
            return Poll::Ready(None);
        };
        let frame = match Pin::new(inner).poll_frame(cx) {
            Poll::Pending => {
                if let Some((sleep, timeout)) = this.deadline.as_mut() {
                    if sleep.as_mut().poll(cx).is_ready() {
                        let secs = timeout.as_secs();
                        this.inner = None;
                        return Poll::Ready(Some(Err((this.refuse)(Error::ReadTimeout(format!(
                            "the request body did not arrive within {secs} s (--body-timeout-s)"
                        ))))));
                    }
                }
                return Poll::Pending;
            }
            Poll::Ready(None) => return Poll::Ready(None),
            Poll::Ready(Some(Err(e))) => return Poll::Ready(Some(Err(e.into()))),
            Poll::Ready(Some(Ok(f))) => f,
        };
        let len = frame.data_ref().map_or(0, Bytes::len);
        if len == 0 || this.slot.charge(len) {
            return Poll::Ready(Some(Ok(frame)));
        }
        // Refused: nothing more of this body is kept.
        drop(frame);
        if let (Some(rest), Some(d)) = (this.inner.take(), this.drain) {
            tokio::spawn(drain(rest, d));
        }
        this.inner = None;
        Poll::Ready(Some(Err((this.refuse)(this.slot.budget.refusal()))))
    }

    fn is_end_stream(&self) -> bool {
        self.inner.as_ref().is_none_or(Body::is_end_stream)
    }

    fn size_hint(&self) -> SizeHint {
        self.inner
            .as_ref()
            .map_or_else(|| SizeHint::with_exact(0), Body::size_hint)
    }
}

/// Reads `body` and drops it, up to `d`'s bounds.
async fn drain<B>(mut body: B, d: Drain)
where
    B: Body<Data = Bytes> + Unpin,
{
    let mut read = 0usize;
    let _ = tokio::time::timeout(d.timeout, async {
        loop {
            let len = match std::future::poll_fn(|cx| Pin::new(&mut body).poll_frame(cx)).await {
                Some(Ok(frame)) => frame.data_ref().map_or(0, Bytes::len),
                _ => break,
            };
            read += len;
            if read > d.max_bytes {
                break;
            }
            // Dropped bytes yield to other tasks after each frame (see
            // `discard::in_background`).
            tokio::task::yield_now().await;
        }
    })
    .await;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn charges_frames_refuses_past_the_limit_and_releases() {
        let b = RequestBudget::new(100, Arc::new(Metrics::new()));
        b.admit().unwrap();
        let s1 = b.slot();
        assert!(s1.charge(60));
        let s2 = b.slot();
        assert!(!s2.charge(60), "60 + 60 is over 100");
        assert!(s2.refused() && !s1.refused());
        assert!(s2.charge(40));
        assert_eq!(b.held(), 100);
        let e = b.admit().unwrap_err();
        assert!(e.to_string().contains("--request-budget-mb"), "{e}");
        // The parsed inputs take over the bytes; the slot holds none.
        let raw = s1.take();
        assert_eq!((raw.bytes(), s1.bytes()), (60, 0));
        drop(s1);
        assert_eq!(b.held(), 100);
        drop(raw);
        drop(s2);
        assert_eq!(b.held(), 0);
        // Alone, a frame larger than the budget goes through.
        let s3 = b.slot();
        assert!(s3.charge(500));
    }

    #[tokio::test]
    async fn a_refused_body_ends_with_the_refusal_and_holds_nothing() {
        let b = RequestBudget::new(1000, Arc::new(Metrics::new()));
        let other = b.slot();
        assert!(other.charge(900));
        let slot = b.slot();
        let chunks: Vec<std::result::Result<Frame<Bytes>, std::convert::Infallible>> = vec![
            Ok(Frame::data(Bytes::from(vec![0u8; 50]))),
            Ok(Frame::data(Bytes::from(vec![0u8; 80]))),
            Ok(Frame::data(Bytes::from(vec![0u8; 10]))),
        ];
        let inner = http_body_util::StreamBody::new(futures_util::stream::iter(chunks));
        let mut body = Box::pin(Counted::new(inner, slot.clone(), plain_refusal, None));
        let next = |body: &mut Pin<Box<Counted<_>>>| {
            let f = std::future::poll_fn(|cx| body.as_mut().poll_frame(cx));
            futures_util::FutureExt::now_or_never(f).expect("ready")
        };
        let first = next(&mut body).expect("a frame").expect("fits");
        assert_eq!(first.data_ref().map(Bytes::len), Some(50));
        assert_eq!(b.held(), 950);
        let refused = next(&mut body).expect("an error").unwrap_err();
        assert!(refused.to_string().contains("--request-budget-mb"));
        assert!(next(&mut body).is_none(), "the body ends after a refusal");
        drop(body);
        assert!(slot.refused());
        drop(slot);
        assert_eq!(b.held(), 900, "the refused request holds nothing");
    }
}
