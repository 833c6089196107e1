//! The per-connection service in front of a listener's router: it counts
//! each request in flight on its connection from the moment its headers
//! arrive until its response body is done or dropped, and watches both
//! bodies so that the listener can tell a connection that waits on its
//! client (a request body that does not arrive, a response that is not
//! read) from one the server is busy with.
//!
//! Response bodies are handed to the connection in pieces of at most
//! [`CHUNK`] bytes (slices of one buffer, no copies), so that a response
//! that stops moving is seen within one piece, and the response's share
//! of the response budget ([`super::response_budget::Charge`], moved here
//! from the response's extensions) is held until the body is done.

use std::convert::Infallible;
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};

use axum::body::Body;
use axum::http::{Request, Response};
use axum::Router;
use bytes::Bytes;
use http_body::{Frame, SizeHint};
use hyper::body::Incoming;

use super::connections::{Conn, InFlight, RequestState};
use super::response_budget::Charge;
use super::stream_exec::StreamCancel;

/// The largest piece of a response body handed to the connection at once
/// (HTTP/2's default frame size).
pub(crate) const CHUNK: usize = 16 * 1024;

/// `router`, serving the requests of one connection.
#[derive(Clone)]
pub(crate) struct Tracked {
    router: Router,
    conn: Arc<Conn>,
}

impl Tracked {
    pub(crate) fn new(router: Router, conn: Arc<Conn>) -> Self {
        Tracked { router, conn }
    }
}

type ResponseFuture =
    Pin<Box<dyn Future<Output = Result<Response<ResponseBody>, Infallible>> + Send>>;

impl tower_service::Service<Request<Incoming>> for Tracked {
    type Response = Response<ResponseBody>;
    type Error = Infallible;
    type Future = ResponseFuture;

    fn poll_ready(&mut self, _cx: &mut Context<'_>) -> Poll<Result<(), Infallible>> {
        Poll::Ready(Ok(()))
    }

    fn call(&mut self, req: Request<Incoming>) -> ResponseFuture {
        let in_flight = self.conn.begin();
        let state = in_flight.state().clone();
        let req = req.map(|inner| RequestBody {
            inner,
            state: state.clone(),
        });
        let routed = tower_service::Service::call(&mut self.router, req);
        Box::pin(async move {
            // HTTP/2: this runs in the stream's own task (see stream_exec).
            if let Some(cancel) = StreamCancel::current() {
                state.bind_stream(cancel);
            }
            let Ok(resp) = routed.await;
            let (mut parts, body) = resp.into_parts();
            let charge = parts.extensions.remove::<Charge>();
            Ok(Response::from_parts(
                parts,
                ResponseBody {
                    inner: body,
                    pending: None,
                    in_flight: Some(in_flight),
                    charge,
                },
            ))
        })
    }
}

/// A request body that tells its request's state when it waits for the
/// client.
pub(crate) struct RequestBody {
    inner: Incoming,
    state: Arc<RequestState>,
}

impl http_body::Body for RequestBody {
    type Data = Bytes;
    type Error = hyper::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, hyper::Error>>> {
        let polled = Pin::new(&mut self.inner).poll_frame(cx);
        self.state.body_waiting(polled.is_pending());
        polled
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

/// A response body handed out in pieces, holding its request in flight and
/// its budget share until it is done.
pub(crate) struct ResponseBody {
    inner: Body,
    /// The rest of a frame larger than [`CHUNK`].
    pending: Option<Bytes>,
    in_flight: Option<InFlight>,
    charge: Option<Charge>,
}

impl ResponseBody {
    fn handed(&self) {
        if let Some(f) = &self.in_flight {
            f.state().response_handed();
        }
    }

    fn finish(&mut self) {
        if let Some(f) = self.in_flight.take() {
            f.state().response_done();
        }
        self.charge = None;
    }
}

/// The first [`CHUNK`] bytes of `data`, leaving the rest in `rest`.
fn piece(mut data: Bytes, rest: &mut Option<Bytes>) -> Bytes {
    if data.len() > CHUNK {
        let first = data.split_to(CHUNK);
        *rest = Some(data);
        first
    } else {
        data
    }
}

impl http_body::Body for ResponseBody {
    type Data = Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, axum::Error>>> {
        let this = &mut *self;
        if let Some(rest) = this.pending.take() {
            let data = piece(rest, &mut this.pending);
            this.handed();
            return Poll::Ready(Some(Ok(Frame::data(data))));
        }
        match Pin::new(&mut this.inner).poll_frame(cx) {
            Poll::Pending => {
                if let Some(f) = &this.in_flight {
                    f.state().response_waiting();
                }
                Poll::Pending
            }
            Poll::Ready(Some(Ok(frame))) => {
                let frame = match frame.into_data() {
                    Ok(data) => Frame::data(piece(data, &mut this.pending)),
                    Err(other) => other,
                };
                this.handed();
                Poll::Ready(Some(Ok(frame)))
            }
            done => {
                this.finish();
                done
            }
        }
    }

    fn is_end_stream(&self) -> bool {
        self.pending.is_none() && self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        let inner = self.inner.size_hint();
        let extra = self.pending.as_ref().map_or(0, |p| p.len() as u64);
        let mut hint = SizeHint::new();
        hint.set_lower(inner.lower() + extra);
        if let Some(upper) = inner.upper() {
            hint.set_upper(upper + extra);
        }
        hint
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pieces_cover_the_frame_in_order() {
        let data = Bytes::from((0..(CHUNK * 2 + 5)).map(|i| i as u8).collect::<Vec<_>>());
        let mut rest = None;
        let mut out = piece(data.clone(), &mut rest).to_vec();
        while let Some(r) = rest.take() {
            out.extend_from_slice(&piece(r, &mut rest));
        }
        assert_eq!(out, data.to_vec());
        let mut rest = None;
        assert_eq!(piece(Bytes::from_static(b"ab"), &mut rest), "ab");
        assert!(rest.is_none());
    }
}
