//! Whether a file changed since it was last read: its modification time
//! and size. A secret volume (Kubernetes) or a rename swaps a file whole,
//! which changes both or at least the time.

use std::path::Path;
use std::time::SystemTime;

/// A file's modification time and size (`(None, 0)` when unreadable).
pub type Stamp = (Option<SystemTime>, u64);

pub fn stamp(path: &Path) -> Stamp {
    std::fs::metadata(path)
        .map(|m| (m.modified().ok(), m.len()))
        .unwrap_or((None, 0))
}

/// What [`poll`] logs: after a reload, and after one that failed.
pub struct Messages {
    pub reloaded: &'static str,
    pub kept: &'static str,
}

/// Calls `reload` on `target` every `every` while `target` lives (the task
/// holds only a weak reference), logging a reload and a failed one.
pub fn poll<T: Send + Sync + 'static>(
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
