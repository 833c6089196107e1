//! The OpenAPI document served at `/openapi.json` (utoipa).

use utoipa::OpenApi;

use super::error::ErrorBody;
use super::rest::{CorrectJson, EstimateJson, ImageJson};
use crate::service::request::{Options, OutputOptions};

/// `{"error": {...}}`.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)]
pub struct ErrorEnvelope {
    error: ErrorBody,
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "plpp",
        description = "Pseudo-LiDAR++ as a service: stereo depth, GDC with sparse LiDAR, per-range statistics"
    ),
    paths(
        super::rest::estimate,
        super::rest::correct,
        super::rest::model,
        super::rest::healthz,
        super::rest::readyz,
        super::rest::metrics
    ),
    components(schemas(
        EstimateJson,
        CorrectJson,
        ImageJson,
        Options,
        OutputOptions,
        ErrorBody,
        ErrorEnvelope
    ))
)]
struct ApiDoc;

pub fn document() -> utoipa::openapi::OpenApi {
    ApiDoc::openapi()
}
