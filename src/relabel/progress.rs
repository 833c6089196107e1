//! Progress of a job: a bar with rate and ETA on a terminal, else one log
//! line every `log_every` frames; and the final line (frames done, failed,
//! skipped, wall time, frames/s).

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use tracing::info;

/// How progress is shown.
#[derive(Clone, Copy, Debug)]
pub struct ProgressSettings {
    /// Draw a bar (on stderr; meant for a terminal).
    pub bar: bool,
    /// Without a bar: a log line every this many frames (0: none).
    pub log_every: usize,
}

/// Counts and shows the frames of one run.
pub struct Progress {
    bar: Option<ProgressBar>,
    settings: ProgressSettings,
    todo: usize,
    processed: usize,
    failed: usize,
    t0: Instant,
}

impl Progress {
    /// For a run of `todo` frames to process.
    pub fn new(todo: usize, settings: ProgressSettings) -> Progress {
        let bar = settings.bar.then(|| {
            let b = ProgressBar::with_draw_target(Some(todo as u64), ProgressDrawTarget::stderr());
            // The template is a constant, known to parse.
            if let Ok(style) = ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} frames, {per_sec}, ETA {eta} {msg}",
            ) {
                b.set_style(style.progress_chars("=> "));
            }
            b
        });
        Progress {
            bar,
            settings,
            todo,
            processed: 0,
            failed: 0,
            t0: Instant::now(),
        }
    }

    /// One frame processed (`ok`: written; else failed).
    pub fn frame(&mut self, ok: bool) {
        self.processed += 1;
        if !ok {
            self.failed += 1;
        }
        if let Some(b) = &self.bar {
            b.inc(1);
            if self.failed > 0 {
                b.set_message(format!("({} failed)", self.failed));
            }
            return;
        }
        let every = self.settings.log_every;
        if every > 0 && (self.processed % every == 0 || self.processed == self.todo) {
            let elapsed = self.t0.elapsed().as_secs_f64();
            let rate = self.processed as f64 / elapsed.max(1e-9);
            let eta = (self.todo - self.processed) as f64 / rate.max(1e-9);
            info!(
                processed = self.processed,
                todo = self.todo,
                failed = self.failed,
                frames_per_s = format!("{rate:.3}"),
                eta_s = format!("{eta:.0}"),
                "relabel progress"
            );
        }
    }

    /// Ends the bar; the wall time of the run so far.
    pub fn finish(&self) -> Duration {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
        self.t0.elapsed()
    }
}
