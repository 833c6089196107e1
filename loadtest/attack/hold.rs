//! Holding many connections open, each doing what its class does, until
//! the attack ends: a connection the server closes is counted, and opened
//! again when the attacker is persistent.

use std::future::Future;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::io::{AsyncRead, AsyncReadExt};
use tokio::net::TcpStream;

/// What the held connections saw.
#[derive(Default)]
pub(crate) struct Held {
    pub opened: AtomicUsize,
    pub closed_by_server: AtomicUsize,
    pub connect_failed: AtomicUsize,
}

impl Held {
    pub(crate) fn notes(&self, notes: &mut super::Notes) {
        for (k, v) in [
            ("connections opened", &self.opened),
            ("closed by the server", &self.closed_by_server),
            ("connects that failed", &self.connect_failed),
        ] {
            notes.insert(k.into(), v.load(Ordering::Relaxed).into());
        }
    }
}

/// Reads and drops whatever the server sends until it closes the
/// connection (EOF or an error).
pub(crate) async fn until_closed<R: AsyncRead + Unpin>(s: &mut R) {
    let mut buf = vec![0u8; 16 * 1024];
    while let Ok(n) = s.read(&mut buf).await {
        if n == 0 {
            return;
        }
    }
}

/// Holds `n` connections to `addr` until `until`, each running `behave`
/// (which returns when the server has closed it); one the server closes is
/// opened again when `reopen`.
pub(crate) async fn hold<F, Fut>(
    addr: SocketAddr,
    n: usize,
    until: Instant,
    reopen: bool,
    behave: F,
) -> Arc<Held>
where
    F: Fn(TcpStream) -> Fut + Clone + Send + Sync + 'static,
    Fut: Future<Output = ()> + Send + 'static,
{
    let held = Arc::new(Held::default());
    let mut tasks = Vec::new();
    for _ in 0..n {
        let held = held.clone();
        let behave = behave.clone();
        tasks.push(tokio::spawn(async move {
            while Instant::now() < until {
                let connect =
                    tokio::time::timeout(Duration::from_secs(2), TcpStream::connect(addr));
                let s = match connect.await {
                    Ok(Ok(s)) => s,
                    _ => {
                        held.connect_failed.fetch_add(1, Ordering::Relaxed);
                        tokio::time::sleep(Duration::from_millis(100)).await;
                        continue;
                    }
                };
                held.opened.fetch_add(1, Ordering::Relaxed);
                tokio::select! {
                    _ = behave(s) => {
                        held.closed_by_server.fetch_add(1, Ordering::Relaxed);
                    }
                    _ = tokio::time::sleep_until(until.into()) => return,
                }
                if !reopen {
                    tokio::time::sleep_until(until.into()).await;
                    return;
                }
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    held
}

/// [`hold`], as a class's outcome: what the held connections saw.
pub(crate) async fn held<F, Fut>(
    addr: SocketAddr,
    n: usize,
    ctx: &super::Ctx,
    behave: F,
) -> super::Outcome
where
    F: Fn(TcpStream) -> Fut + Clone + Send + Sync + 'static,
    Fut: Future<Output = ()> + Send + 'static,
{
    let held = hold(addr, n, ctx.until, ctx.scale.reopen, behave).await;
    let mut notes = super::Notes::new();
    held.notes(&mut notes);
    super::Outcome::observed(notes)
}
