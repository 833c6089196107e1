//! Per-frame stage times: logged, and written to `timings/ID.json`, the
//! one per-frame file kept out of the outputs (its bytes differ between
//! runs; every other file is the same for the same inputs and settings).

use serde::Serialize;

/// Milliseconds per stage of one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FrameTimings {
    pub read_ms: f64,
    pub model_ms: f64,
    pub gdc_ms: f64,
    pub write_ms: f64,
}

/// Milliseconds since `t0`.
pub(crate) fn ms_since(t0: std::time::Instant) -> f64 {
    t0.elapsed().as_secs_f64() * 1e3
}
