//! The OpenAPI document served at `/openapi.json` (utoipa). The request
//! options' schemas are derived from the option types themselves: every
//! field, described by its doc comment, with the default of the type's
//! `Default` (utoipa reads `#[serde(default)]`), so that neither the
//! fields nor the defaults have a second copy here.

use utoipa::OpenApi;

use super::error::ErrorBody;
use super::rest_body::{CorrectJson, EstimateJson, ImageJson, SweepJson};
use crate::service::{Options, OutputOptions};

/// `{"error": {...}}`.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)]
pub(crate) struct ErrorEnvelope {
    error: ErrorBody,
}

/// `/v1/estimate` as multipart/form-data: one part per field.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)]
pub(crate) struct EstimateForm {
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
pub(crate) struct CorrectForm {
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
        ErrorEnvelope,
        Options,
        OutputOptions
    ))
)]
struct ApiDoc;

pub(crate) fn document() -> utoipa::openapi::OpenApi {
    let mut doc = ApiDoc::openapi();
    let components = doc.components.get_or_insert_with(Default::default);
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

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use serde_json::Value;

    use super::*;
    use crate::cloud_filter::CloudFilter;
    use crate::correction::envelope::ElevationBound;
    use crate::gdc::confidence::Confidence;
    use crate::gdc::visibility::Visibility;
    use crate::gdc::{GdcOptions, Region};

    /// The options of a request with every optional field set, so that
    /// serde writes every field a caller can send.
    fn every_option_set() -> Options {
        let d = Options::default();
        Options {
            simulate_beams: Some(4),
            gdc_options: GdcOptions {
                confidence: Some(Confidence {
                    threshold: 1.0,
                    slope: 0.5,
                }),
                visibility: Some(Visibility {
                    half_rows: 2,
                    half_cols: 3,
                    relative: 0.1,
                }),
                self_calibrate: true,
                extrapolation: Some(ElevationBound::default()),
                ..d.gdc_options
            },
            outputs: OutputOptions {
                sparsify_width: Some(512),
                max_points: Some(1000),
                cloud_filter: CloudFilter {
                    max_height: Some(1.0),
                    ..CloudFilter::default()
                },
                ..d.outputs
            },
            ..d
        }
    }

    fn keys(v: &Value) -> BTreeSet<String> {
        v.as_object().unwrap().keys().cloned().collect()
    }

    /// Every field of each REST body, JSON and multipart, is in the served
    /// document: the multipart form has the JSON body's fields (the JSON
    /// `sweeps` array being the form's `sweep_points` parts with their
    /// `sweep_poses`), and the parts the server reads are the forms'.
    #[test]
    fn every_rest_field_json_and_multipart_is_in_the_document() {
        let doc = serde_json::to_value(document()).unwrap();
        let props = |name: &str| {
            let p = &doc["components"]["schemas"][name]["properties"];
            assert!(
                p.is_object(),
                "{name}: {}",
                doc["components"]["schemas"][name]
            );
            keys(p)
        };
        let mut parts = BTreeSet::new();
        for (json, form) in [
            ("EstimateJson", "EstimateForm"),
            ("CorrectJson", "CorrectForm"),
        ] {
            let mut want = props(json);
            assert!(want.remove("sweeps"), "{json}: {want:?}");
            want.extend(["sweep_points".to_string(), "sweep_poses".to_string()]);
            assert_eq!(props(form), want, "{form} against {json}");
            parts.extend(props(form));
        }
        let read: BTreeSet<String> = super::super::rest_body::MULTIPART_PARTS
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(read, parts, "the parts read_parts accepts");
        // the JSON bodies' nested types are in the document too
        for name in ["SweepJson", "Options"] {
            assert!(!props(name).is_empty(), "{name}");
        }
        assert!(doc["components"]["schemas"]["ImageJson"]["oneOf"].is_array());
    }

    /// Every field a REST caller can send in `options` (as serde reads and
    /// writes it) is in the served document, in the schema of its type,
    /// and every serialised default is that field's `default` there.
    #[test]
    fn every_rest_option_is_in_the_document_with_its_default() {
        let doc = serde_json::to_value(document()).unwrap();
        let schema = |name: &str| doc["components"]["schemas"][name]["properties"].clone();
        let full = every_option_set();
        let sweeps = full.gdc_options.sweeps.unwrap();
        for (name, value) in [
            ("Options", serde_json::to_value(&full).unwrap()),
            (
                "GdcOptions",
                serde_json::to_value(&full.gdc_options).unwrap(),
            ),
            (
                "OutputOptions",
                serde_json::to_value(&full.outputs).unwrap(),
            ),
            (
                "CloudFilter",
                serde_json::to_value(full.outputs.cloud_filter).unwrap(),
            ),
            ("SweepSettings", serde_json::to_value(sweeps).unwrap()),
            (
                "ElevationBound",
                serde_json::to_value(ElevationBound::default()).unwrap(),
            ),
            ("Region", serde_json::to_value(Region::default()).unwrap()),
        ] {
            let props = schema(name);
            assert!(
                props.is_object(),
                "{name} has no schema: {}",
                doc["components"]
            );
            assert_eq!(keys(&props), keys(&value), "{name}");
        }
        // the defaults, from each type's Default
        let gdc = serde_json::to_value(GdcOptions::default()).unwrap();
        let props = schema("GdcOptions");
        for (field, default) in gdc.as_object().unwrap() {
            assert_eq!(&props[field]["default"], default, "GdcOptions.{field}");
        }
        assert_eq!(props["k"]["default"], 10);
        // a field that serde skips when off still says what it is
        assert_eq!(props["self_calibrate"]["default"], false);
        assert!(props["self_calibrate"]["description"]
            .as_str()
            .is_some_and(|d| d.contains("rig estimate")));
        assert_eq!(schema("OutputOptions")["max_depth"]["default"], 80.0);
    }
}
