//! `GetModelInfo` and `GET /v1/model`: one description, rendered as
//! protobuf by the gRPC front end and as JSON by REST.

use serde::Serialize;

use super::State;

/// The model, its backend, and the serving settings.
#[derive(Clone, Debug, Serialize)]
pub struct ModelDescription {
    pub name: String,
    pub version: String,
    pub kind: String,
    pub input_height: usize,
    pub input_width: usize,
    pub size_multiple: usize,
    pub dynamic_shape: bool,
    pub depth_min: f32,
    pub depth_max: f32,
    pub weights: String,
    pub license: String,
    pub backend: String,
    pub device: String,
    pub precision: String,
    pub max_batch_size: usize,
    pub max_queue_delay_ms: u64,
    pub queue_capacity: usize,
    pub gdc_workers: usize,
    pub stream_window: usize,
    pub max_message_bytes: usize,
}

impl ModelDescription {
    pub fn of(state: &State) -> Self {
        let b = &state.engine.batcher;
        let (i, be, s) = (b.info(), b.backend(), b.settings());
        ModelDescription {
            name: i.name.clone(),
            version: i.version.clone(),
            kind: i.kind.clone(),
            input_height: i.input_height,
            input_width: i.input_width,
            size_multiple: i.size_multiple,
            dynamic_shape: i.dynamic_shape,
            depth_min: i.depth_min,
            depth_max: i.depth_max,
            weights: i.weights.clone(),
            license: i.license.clone(),
            backend: be.backend.clone(),
            device: be.device.clone(),
            precision: be.precision.clone(),
            max_batch_size: s.max_batch_size,
            max_queue_delay_ms: s.max_queue_delay.as_millis() as u64,
            queue_capacity: s.capacity,
            gdc_workers: state.engine.gdc.size(),
            stream_window: state.settings.stream_window,
            max_message_bytes: state.settings.max_message_bytes,
        }
    }
}
