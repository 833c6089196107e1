//! Whether a file changed since it was last read: its modification time
//! and size. A secret volume (Kubernetes) or a rename swaps a file whole,
//! which changes both or at least the time.

use std::path::Path;
use std::sync::RwLock;
use std::time::SystemTime;

/// A file's modification time and size (`(None, 0)` when unreadable).
type Stamp = (Option<SystemTime>, u64);

fn stamp(path: &Path) -> Stamp {
    std::fs::metadata(path)
        .map(|m| (m.modified().ok(), m.len()))
        .unwrap_or((None, 0))
}

/// The stamps of some files when they were last read.
#[derive(Debug)]
pub(crate) struct Seen(RwLock<Vec<Stamp>>);

impl Seen {
    /// The files' stamps now: take them before reading the files, so that a
    /// change during the read is seen next time.
    pub(crate) fn of(paths: &[&Path]) -> Seen {
        Seen(RwLock::new(paths.iter().map(|p| stamp(p)).collect()))
    }

    /// Whether any of `paths` (the same files, in the same order) changed
    /// since last seen; a change is recorded as seen, so a file that then
    /// fails to load is tried again only when it changes again.
    pub(crate) fn changed(&self, paths: &[&Path]) -> bool {
        let now: Vec<Stamp> = paths.iter().map(|p| stamp(p)).collect();
        if *self.0.read().unwrap_or_else(|p| p.into_inner()) == now {
            return false;
        }
        *self.0.write().unwrap_or_else(|p| p.into_inner()) = now;
        true
    }
}

/// What [`poll`] logs: after a reload, and after one that failed.
pub(crate) struct Messages {
    pub reloaded: &'static str,
    pub kept: &'static str,
}

/// Calls `reload` on `target` every `every` while `target` lives (the task
/// holds only a weak reference), logging a reload and a failed one.
pub(crate) fn poll<T: Send + Sync + 'static>(
    target: &std::sync::Arc<T>,
    every: std::time::Duration,
    reload: fn(&T) -> crate::error::Result<bool>,
    messages: Messages,
) {
    let weak = std::sync::Arc::downgrade(target);
    tokio::spawn(async move {
        loop {
            tokio::time::sleep(every).await;
            let Some(target) = weak.upgrade() else { return };
            match reload(&target) {
                Ok(true) => tracing::info!("{}", messages.reloaded),
                Ok(false) => {}
                Err(e) => tracing::warn!(error = %e, "{}", messages.kept),
            }
        }
    });
}
