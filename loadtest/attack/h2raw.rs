//! HTTP/2 frames written by hand, for clients that break the protocol's
//! manners on purpose (no HTTP/2 library lets its user do that): the
//! client preface, frames of any kind, header blocks in HPACK literals
//! without Huffman coding, and a reader that reports what the server
//! sent back (GOAWAY and its error code above all).

use std::collections::HashMap;
use std::net::SocketAddr;
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

pub(crate) const PREFACE: &[u8] = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n";

pub(crate) const DATA: u8 = 0x0;
pub(crate) const HEADERS: u8 = 0x1;
pub(crate) const RST_STREAM: u8 = 0x3;
pub(crate) const SETTINGS: u8 = 0x4;
pub(crate) const PING: u8 = 0x6;
pub(crate) const GOAWAY: u8 = 0x7;
pub(crate) const WINDOW_UPDATE: u8 = 0x8;
pub(crate) const CONTINUATION: u8 = 0x9;

/// SETTINGS_INITIAL_WINDOW_SIZE.
pub(crate) const INITIAL_WINDOW_SIZE: u16 = 0x4;

pub(crate) const END_STREAM: u8 = 0x1;
pub(crate) const ACK: u8 = 0x1;
pub(crate) const END_HEADERS: u8 = 0x4;

/// RST_STREAM's CANCEL.
pub(crate) const CANCEL: u32 = 0x8;

/// One frame: 9-byte header, then the payload.
pub(crate) fn frame(kind: u8, flags: u8, stream: u32, payload: &[u8]) -> Vec<u8> {
    let len = payload.len() as u32;
    let mut f = Vec::with_capacity(9 + payload.len());
    f.extend_from_slice(&len.to_be_bytes()[1..]);
    f.push(kind);
    f.push(flags);
    f.extend_from_slice(&(stream & 0x7fff_ffff).to_be_bytes());
    f.extend_from_slice(payload);
    f
}

/// The preface and an empty SETTINGS frame: what every client sends first.
pub(crate) fn hello() -> Vec<u8> {
    let mut v = PREFACE.to_vec();
    v.extend(frame(SETTINGS, 0, 0, &[]));
    v
}

/// A SETTINGS frame with `(id, value)` pairs.
pub(crate) fn settings(params: &[(u16, u32)]) -> Vec<u8> {
    let mut p = Vec::new();
    for (id, v) in params {
        p.extend_from_slice(&id.to_be_bytes());
        p.extend_from_slice(&v.to_be_bytes());
    }
    frame(SETTINGS, 0, 0, &p)
}

/// HPACK integer with an `n`-bit prefix, `first` holding the pattern bits.
fn hpack_int(out: &mut Vec<u8>, first: u8, n: u32, mut v: usize) {
    let max = (1usize << n) - 1;
    if v < max {
        out.push(first | v as u8);
        return;
    }
    out.push(first | max as u8);
    v -= max;
    while v >= 128 {
        out.push((v % 128) as u8 | 0x80);
        v /= 128;
    }
    out.push(v as u8);
}

fn hpack_str(out: &mut Vec<u8>, s: &[u8]) {
    hpack_int(out, 0, 7, s.len());
    out.extend_from_slice(s);
}

/// A header block: every field a literal without indexing (new name).
pub(crate) fn hpack(headers: &[(&str, &str)]) -> Vec<u8> {
    let mut out = Vec::new();
    for (k, v) in headers {
        out.push(0x00);
        hpack_str(&mut out, k.as_bytes());
        hpack_str(&mut out, v.as_bytes());
    }
    out
}

/// The header block of a gRPC call to `path`, with `extra` fields.
pub(crate) fn grpc_headers(path: &str, extra: &[(&str, &str)]) -> Vec<u8> {
    let mut h = vec![
        (":method", "POST"),
        (":scheme", "http"),
        (":path", path),
        (":authority", "localhost"),
        ("content-type", "application/grpc"),
        ("te", "trailers"),
    ];
    h.extend_from_slice(extra);
    hpack(&h)
}

/// A gRPC length-prefixed message.
pub(crate) fn grpc_message(msg: &[u8], compressed: bool) -> Vec<u8> {
    let mut v = vec![u8::from(compressed)];
    v.extend_from_slice(&(msg.len() as u32).to_be_bytes());
    v.extend_from_slice(msg);
    v
}

/// One frame as read.
pub(crate) struct Frame {
    pub kind: u8,
    pub flags: u8,
    pub stream: u32,
    pub payload: Vec<u8>,
}

impl Frame {
    /// A GOAWAY's error code.
    pub(crate) fn goaway_code(&self) -> Option<u32> {
        (self.kind == GOAWAY && self.payload.len() >= 8).then(|| {
            u32::from_be_bytes([
                self.payload[4],
                self.payload[5],
                self.payload[6],
                self.payload[7],
            ])
        })
    }
}

/// Reads one frame; `None` when the connection closed or `limit` passed.
pub(crate) async fn read_frame<R: AsyncRead + Unpin>(r: &mut R, limit: Duration) -> Option<Frame> {
    tokio::time::timeout(limit, async {
        let mut head = [0u8; 9];
        r.read_exact(&mut head).await.ok()?;
        let len = u32::from_be_bytes([0, head[0], head[1], head[2]]) as usize;
        let mut payload = vec![0u8; len];
        r.read_exact(&mut payload).await.ok()?;
        Some(Frame {
            kind: head[3],
            flags: head[4],
            stream: u32::from_be_bytes([head[5], head[6], head[7], head[8]]) & 0x7fff_ffff,
            payload,
        })
    })
    .await
    .ok()
    .flatten()
}

/// Reads frames until a GOAWAY (its code), the connection closes (`Err`
/// with what was seen) or `limit` passes.
pub(crate) async fn until_goaway<R: AsyncRead + Unpin>(
    r: &mut R,
    limit: Duration,
) -> Result<u32, &'static str> {
    let end = tokio::time::Instant::now() + limit;
    loop {
        let left = end.saturating_duration_since(tokio::time::Instant::now());
        if left.is_zero() {
            return Err("no GOAWAY in time");
        }
        match read_frame(r, left).await {
            Some(f) => {
                if let Some(code) = f.goaway_code() {
                    return Ok(code);
                }
            }
            None => return Err("closed (or timed out) without a GOAWAY"),
        }
    }
}

/// A client connection that keeps to the server's flow control when it
/// sends (it reads every frame, to see WINDOW_UPDATE) but grants the
/// server no window back: to the server, a client that does not read.
pub(crate) struct Stingy {
    s: TcpStream,
    conn_window: i64,
    initial_window: i64,
    stream_windows: HashMap<u32, i64>,
    /// The GOAWAY code, once one came.
    pub goaway: Option<u32>,
    /// RST_STREAM frames the server sent.
    pub resets: usize,
    /// DATA bytes the server sent.
    pub data_in: usize,
}

impl Stingy {
    /// Connects, sends the preface with SETTINGS `settings`, and waits for
    /// the server's SETTINGS (acknowledged: the server's windows count
    /// from there).
    pub(crate) async fn open(addr: SocketAddr, settings_out: &[(u16, u32)]) -> Option<Self> {
        let s = tokio::time::timeout(Duration::from_secs(2), TcpStream::connect(addr))
            .await
            .ok()?
            .ok()?;
        Self::from_stream(s, settings_out).await
    }

    /// [`Stingy::open`] on a connection already made.
    pub(crate) async fn from_stream(mut s: TcpStream, settings_out: &[(u16, u32)]) -> Option<Self> {
        let mut hello = PREFACE.to_vec();
        hello.extend(settings(settings_out));
        s.write_all(&hello).await.ok()?;
        let mut c = Stingy {
            s,
            conn_window: 65_535,
            initial_window: 65_535,
            stream_windows: HashMap::new(),
            goaway: None,
            resets: 0,
            data_in: 0,
        };
        loop {
            let f = c.pump(Duration::from_secs(10)).await?;
            if f.kind == SETTINGS && f.flags & ACK == 0 {
                return Some(c);
            }
        }
    }

    /// Reads one frame and keeps the books; `None` when the connection
    /// closed (or nothing came within `limit`).
    pub(crate) async fn pump(&mut self, limit: Duration) -> Option<Frame> {
        let f = read_frame(&mut self.s, limit).await?;
        match f.kind {
            WINDOW_UPDATE if f.payload.len() >= 4 => {
                let inc = i64::from(
                    u32::from_be_bytes([f.payload[0], f.payload[1], f.payload[2], f.payload[3]])
                        & 0x7fff_ffff,
                );
                if f.stream == 0 {
                    self.conn_window += inc;
                } else {
                    *self
                        .stream_windows
                        .entry(f.stream)
                        .or_insert(self.initial_window) += inc;
                }
            }
            SETTINGS if f.flags & ACK == 0 => {
                for p in f.payload.chunks_exact(6) {
                    if u16::from_be_bytes([p[0], p[1]]) == INITIAL_WINDOW_SIZE {
                        let v = i64::from(u32::from_be_bytes([p[2], p[3], p[4], p[5]]));
                        for w in self.stream_windows.values_mut() {
                            *w += v - self.initial_window;
                        }
                        self.initial_window = v;
                    }
                }
                let _ = self.s.write_all(&frame(SETTINGS, ACK, 0, &[])).await;
            }
            GOAWAY => self.goaway = f.goaway_code(),
            RST_STREAM => self.resets += 1,
            DATA => self.data_in += f.payload.len(),
            _ => {}
        }
        Some(f)
    }

    /// Opens stream `id` with a header block.
    pub(crate) async fn headers(&mut self, id: u32, block: &[u8], end_stream: bool) -> Option<()> {
        let flags = END_HEADERS | if end_stream { END_STREAM } else { 0 };
        self.s
            .write_all(&frame(HEADERS, flags, id, block))
            .await
            .ok()
    }

    /// Sends `data` on stream `id` as the windows allow (reading frames
    /// while they are shut); `None` when the connection closed first.
    pub(crate) async fn data(&mut self, id: u32, mut data: &[u8], end_stream: bool) -> Option<()> {
        loop {
            let window = self
                .conn_window
                .min(*self.stream_windows.entry(id).or_insert(self.initial_window));
            if window <= 0 && !data.is_empty() {
                self.pump(Duration::from_secs(3600)).await?;
                continue;
            }
            let n = data.len().min(window.max(0) as usize).min(16 * 1024);
            let last = n == data.len();
            let flags = if last && end_stream { END_STREAM } else { 0 };
            self.s
                .write_all(&frame(DATA, flags, id, &data[..n]))
                .await
                .ok()?;
            self.conn_window -= n as i64;
            if let Some(w) = self.stream_windows.get_mut(&id) {
                *w -= n as i64;
            }
            data = &data[n..];
            if last {
                return Some(());
            }
        }
    }
}

/// HTTP/2 error code names.
pub(crate) fn code_name(code: u32) -> String {
    match code {
        0x0 => "NO_ERROR".into(),
        0x1 => "PROTOCOL_ERROR".into(),
        0x2 => "INTERNAL_ERROR".into(),
        0x3 => "FLOW_CONTROL_ERROR".into(),
        0x6 => "FRAME_SIZE_ERROR".into(),
        0x9 => "COMPRESSION_ERROR".into(),
        0xb => "ENHANCE_YOUR_CALM".into(),
        c => format!("0x{c:x}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hpack_integers_follow_the_rfc_examples() {
        // RFC 7541 C.1.2: 1337 with a 5-bit prefix.
        let mut v = Vec::new();
        hpack_int(&mut v, 0, 5, 1337);
        assert_eq!(v, [31, 154, 10]);
        let mut v = Vec::new();
        hpack_int(&mut v, 0, 5, 10);
        assert_eq!(v, [10]);
    }
}
