//! The OpenAPI document served at `/openapi.json` (utoipa). The request
//! options' schemas are derived from the option types themselves: every
//! field, described by its doc comment, with the default of the type's
//! `Default` (utoipa reads `#[serde(default)]`), so that neither the
//! fields nor the defaults have a second copy here. The multipart forms are
//! derived from the JSON bodies' schemas and the part table
//! [`MULTIPART_PARTS`], so each REST body is described once.

use utoipa::openapi::schema::{ArrayBuilder, KnownFormat, ObjectBuilder, SchemaFormat, Type};
use utoipa::openapi::{RefOr, Schema};
use utoipa::OpenApi;

use super::error::ErrorBody;
use super::rest_body::{
    CorrectJson, EstimateJson, ImageJson, PartKind, SweepJson, MULTIPART_PARTS,
};
use crate::correction::self_check::SelfCheck;
use crate::service::{Options, OutputOptions};

/// `{"error": {...}}`.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)]
pub(crate) struct ErrorEnvelope {
    error: ErrorBody,
}

/// `/v1/estimate` as multipart/form-data: its schema is derived from
/// `EstimateJson`'s in [`document`] ([`form_schema`]).
#[derive(utoipa::ToSchema)]
pub(crate) struct EstimateForm;

/// `/v1/correct` as multipart/form-data, derived from `CorrectJson`.
#[derive(utoipa::ToSchema)]
pub(crate) struct CorrectForm;

/// The multipart form of a JSON body's schema: each field as the part of
/// [`MULTIPART_PARTS`] it travels as (`sweeps` as `sweep_points` and
/// `sweep_poses`), required where the JSON field is. A field without a
/// part is left out, and a test fails on it.
fn form_schema(json: &RefOr<Schema>, description: &str) -> RefOr<Schema> {
    let mut form = ObjectBuilder::new()
        .schema_type(Type::Object)
        .description(Some(description));
    let RefOr::T(Schema::Object(body)) = json else {
        return RefOr::T(Schema::Object(form.build()));
    };
    for field in body.properties.keys() {
        let parts = match field.as_str() {
            "sweeps" => vec!["sweep_points", "sweep_poses"],
            other => vec![other],
        };
        for part in parts {
            let Some(&(name, kind, doc)) = MULTIPART_PARTS.iter().find(|p| p.0 == part) else {
                continue;
            };
            let binary = || {
                ObjectBuilder::new()
                    .schema_type(Type::String)
                    .format(Some(SchemaFormat::KnownFormat(KnownFormat::Binary)))
            };
            let schema: RefOr<Schema> = match kind {
                PartKind::File => binary().description(Some(doc)).into(),
                PartKind::Files => ArrayBuilder::new()
                    .items(binary())
                    .description(Some(doc))
                    .into(),
                PartKind::Text => ObjectBuilder::new()
                    .schema_type(Type::String)
                    .description(Some(doc))
                    .into(),
            };
            form = form.property(name, schema);
        }
    }
    for field in &body.required {
        form = form.required(field);
    }
    RefOr::T(Schema::Object(form.build()))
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
        OutputOptions,
        SelfCheck
    ))
)]
struct ApiDoc;

pub(crate) fn document() -> utoipa::openapi::OpenApi {
    let mut doc = ApiDoc::openapi();
    let components = doc.components.get_or_insert_with(Default::default);
    for (json, form, description) in [
        (
            "EstimateJson",
            "EstimateForm",
            "`/v1/estimate` as multipart/form-data: one part per field",
        ),
        (
            "CorrectJson",
            "CorrectForm",
            "`/v1/correct` as multipart/form-data: one part per field",
        ),
    ] {
        if let Some(body) = components.schemas.get(json) {
            let derived = form_schema(body, description);
            components.schemas.insert(form.to_string(), derived);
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

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use serde_json::Value;

    use super::*;
    use crate::cloud_filter::CloudFilter;
    use crate::correction::column_carry::ColumnCarry;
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
                column_carry: Some(ColumnCarry::default()),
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
        let read: BTreeSet<String> = MULTIPART_PARTS.iter().map(|p| p.0.to_string()).collect();
        assert_eq!(read, parts, "the parts read_parts accepts");
        // how the parts travel, and which the forms require
        let form = &doc["components"]["schemas"]["EstimateForm"];
        assert_eq!(form["properties"]["left"]["format"], "binary");
        assert_eq!(form["properties"]["sweep_points"]["type"], "array");
        assert_eq!(
            form["properties"]["sweep_points"]["items"]["format"],
            "binary"
        );
        assert_eq!(form["properties"]["calib"]["type"], "string");
        assert!(form["properties"]["calib"]["format"].is_null());
        let required = |name: &str| doc["components"]["schemas"][name]["required"].clone();
        assert_eq!(required("EstimateForm"), required("EstimateJson"));
        assert_eq!(required("CorrectForm"), required("CorrectJson"));
        assert_eq!(
            required("CorrectForm"),
            serde_json::json!(["depth", "calib"])
        );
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
            (
                "ColumnCarry",
                serde_json::to_value(ColumnCarry::default()).unwrap(),
            ),
            ("Region", serde_json::to_value(Region::default()).unwrap()),
            (
                "SelfCheckBin",
                serde_json::to_value(crate::correction::self_check::SelfCheckBin {
                    lo: 0.0,
                    hi: 10.0,
                    points: 0,
                    stereo_median: None,
                    corrected_median: None,
                    change: None,
                    change_low: None,
                    change_high: None,
                    band_share: None,
                    pixel_change: None,
                    harm: false,
                })
                .unwrap(),
            ),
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
