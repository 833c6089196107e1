//! The OpenAPI document served at `/openapi.json` (utoipa). The request
//! options' schemas are derived from their serialised defaults, so the
//! document lists every option, with its default, without a second copy of
//! the option types.

use utoipa::openapi::schema::{ObjectBuilder, Schema, Type};
use utoipa::openapi::{RefOr, SchemaFormat};
use utoipa::OpenApi;

use super::error::ErrorBody;
use super::rest_body::{CorrectJson, EstimateJson, ImageJson, SweepJson};
use crate::service::{Options, OutputOptions};

/// `{"error": {...}}`.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)]
pub struct ErrorEnvelope {
    error: ErrorBody,
}

/// `/v1/estimate` as multipart/form-data: one part per field.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)]
pub struct EstimateForm {
    /// Left (camera 2) image, PNG or JPEG.
    #[schema(value_type = String, format = Binary)]
    left: Vec<u8>,
    /// Right (camera 3) image, the same size.
    #[schema(value_type = String, format = Binary)]
    right: Vec<u8>,
    /// KITTI object-format calibration text, or the structured form as a
    /// JSON object.
    calib: String,
    /// LiDAR scan, float32 x, y, z, r per point (KITTI .bin).
    #[schema(value_type = Option<String>, format = Binary)]
    lidar: Option<Vec<u8>>,
    /// Sparse LiDAR already projected: 16-bit PNG (depth x 256) or .npy.
    #[schema(value_type = Option<String>, format = Binary)]
    lidar_depth: Option<Vec<u8>>,
    /// A full scan (.bin) to measure against.
    #[schema(value_type = Option<String>, format = Binary)]
    ground_truth: Option<Vec<u8>>,
    /// Other sweeps of the LiDAR: one part per sweep, KITTI .bin in the
    /// sweep's own frame (repeat the part).
    #[schema(value_type = Option<Vec<String>>, format = Binary)]
    sweep_points: Option<Vec<Vec<u8>>>,
    /// With `sweep_points`: a JSON array, one `{"transform": [16 numbers,
    /// row-major, sweep frame -> request frame], "time_lag": s}` per part,
    /// in order.
    sweep_poses: Option<String>,
    /// Options as JSON (the `Options` schema).
    options: Option<String>,
    request_id: Option<String>,
}

/// `/v1/correct` as multipart/form-data: one part per field.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)]
pub struct CorrectForm {
    /// The depth map to correct: .npy (float32 m) or 16-bit PNG.
    #[schema(value_type = String, format = Binary)]
    depth: Vec<u8>,
    /// KITTI object-format calibration text, or the structured form as a
    /// JSON object.
    calib: String,
    /// LiDAR scan, float32 x, y, z, r per point (KITTI .bin).
    #[schema(value_type = Option<String>, format = Binary)]
    lidar: Option<Vec<u8>>,
    /// Sparse LiDAR already projected: 16-bit PNG (depth x 256) or .npy.
    #[schema(value_type = Option<String>, format = Binary)]
    lidar_depth: Option<Vec<u8>>,
    /// A full scan (.bin) to measure against.
    #[schema(value_type = Option<String>, format = Binary)]
    ground_truth: Option<Vec<u8>>,
    /// Left image, for a coloured cloud.
    #[schema(value_type = Option<String>, format = Binary)]
    left: Option<Vec<u8>>,
    /// The stereo network's disparity spread map (px; .npy or 16-bit
    /// PNG), the depth map's size, for confidence-aware GDC.
    #[schema(value_type = Option<String>, format = Binary)]
    disparity_std: Option<Vec<u8>>,
    /// Other sweeps of the LiDAR: one part per sweep, KITTI .bin in the
    /// sweep's own frame (repeat the part).
    #[schema(value_type = Option<Vec<String>>, format = Binary)]
    sweep_points: Option<Vec<Vec<u8>>>,
    /// With `sweep_points`: a JSON array, one `{"transform": [16 numbers,
    /// row-major, sweep frame -> request frame], "time_lag": s}` per part,
    /// in order.
    sweep_poses: Option<String>,
    /// Options as JSON (the `Options` schema).
    options: Option<String>,
    request_id: Option<String>,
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
        EstimateForm,
        CorrectForm,
        ImageJson,
        SweepJson,
        ErrorBody,
        ErrorEnvelope
    ))
)]
struct ApiDoc;

/// A schema for a JSON value: its type and, for leaves, its default.
fn schema_of(v: &serde_json::Value) -> Schema {
    use serde_json::Value as V;
    let b = ObjectBuilder::new();
    let b = match v {
        V::Null => b.description(Some("optional; absent by default")),
        V::Bool(_) => b.schema_type(Type::Boolean).default(Some(v.clone())),
        V::Number(n) if n.is_f64() => b
            .schema_type(Type::Number)
            .format(Some(SchemaFormat::Custom("double".into())))
            .default(Some(v.clone())),
        V::Number(_) => b.schema_type(Type::Integer).default(Some(v.clone())),
        V::String(_) => b.schema_type(Type::String).default(Some(v.clone())),
        V::Array(_) => b.schema_type(Type::Array).default(Some(v.clone())),
        V::Object(map) => {
            let mut b = b.schema_type(Type::Object);
            for (k, child) in map {
                b = b.property(k, RefOr::T(schema_of(child)));
            }
            b
        }
    };
    Schema::Object(b.build())
}

pub fn document() -> utoipa::openapi::OpenApi {
    let mut doc = ApiDoc::openapi();
    let components = doc.components.get_or_insert_with(Default::default);
    for (name, value) in [
        ("Options", serde_json::to_value(Options::default())),
        (
            "OutputOptions",
            serde_json::to_value(OutputOptions::default()),
        ),
    ] {
        if let Ok(v) = value {
            components
                .schemas
                .insert(name.to_string(), RefOr::T(schema_of(&v)));
        }
    }
    // Servers started with --auth-token-file want `authorization: Bearer`
    // on every route but the health ones (401 otherwise).
    use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
    components.add_security_scheme(
        "bearer",
        SecurityScheme::Http(
            HttpBuilder::new()
                .scheme(HttpAuthScheme::Bearer)
                .description(Some(
                    "only when the server runs with --auth-token-file or PLPP_AUTH_TOKEN",
                ))
                .build(),
        ),
    );
    doc
}
