//! `GetModelInfo` and `GET /v1/model`: one description, rendered as
//! protobuf by the gRPC front end and as JSON by REST.

use serde::Serialize;

use super::State;
use crate::stereo::{BackendInfo, ModelInfo};

/// The model, its backend, and the serving settings. REST's JSON has the
/// model's and the backend's fields at the top level.
#[derive(Clone, Debug, Serialize)]
pub(crate) struct ModelDescription {
    #[serde(flatten)]
    pub model: ModelInfo,
    #[serde(flatten)]
    pub backend: BackendInfo,
    pub max_batch_size: usize,
    pub max_queue_delay_ms: u64,
    pub queue_capacity: usize,
    pub gdc_workers: usize,
    pub gdc_queue_capacity: usize,
    pub stream_window: usize,
    pub max_message_bytes: usize,
}

impl ModelDescription {
    pub(crate) fn of(state: &State) -> Self {
        let e = state.engine.description();
        ModelDescription {
            model: e.model,
            backend: e.backend,
            max_batch_size: e.batch.max_batch_size,
            max_queue_delay_ms: e.batch.max_queue_delay.as_millis() as u64,
            queue_capacity: e.batch.capacity,
            gdc_workers: e.gdc_workers,
            gdc_queue_capacity: e.gdc_capacity,
            stream_window: state.settings.stream_window,
            max_message_bytes: state.settings.max_message_bytes,
        }
    }
}
