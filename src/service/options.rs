//! What a caller asks of a run: GDC, beam simulation, hold-out, outputs.
//! Field names are the ones callers use (`options.<name>` in errors).

use serde::{Deserialize, Serialize};

use super::decode::DepthFormat;
use crate::cloud::Frame;
use crate::cloud_filter::CloudFilter;
use crate::error::{Error, Result};
use crate::gdc::GdcOptions;

/// Which cloud and maps come back, and how.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct OutputOptions {
    /// Return the stereo depth map (model runs only: a caller's own map is
    /// not sent back).
    pub depth: bool,
    /// Return the corrected depth map (when GDC ran).
    pub corrected_depth: bool,
    /// Return the point cloud (from the corrected depth when GDC ran).
    pub points: bool,
    /// `png16` or `float32`.
    pub depth_format: DepthFormat,
    /// `lidar` or `camera`.
    pub cloud_frame: Frame,
    /// Colour each point from the left image.
    pub cloud_colour: bool,
    /// Sparsify the cloud to 64 lines x this many columns (512 or 1024 usual).
    pub sparsify_width: Option<usize>,
    /// Keep at most this many points (evenly strided).
    pub max_points: Option<usize>,
    /// Cloud range in metres.
    pub max_depth: f32,
    /// Points removed from the cloud (height cap, model range, tails);
    /// every test off by default.
    pub cloud_filter: CloudFilter,
}

impl Default for OutputOptions {
    fn default() -> Self {
        OutputOptions {
            depth: true,
            corrected_depth: true,
            points: false,
            depth_format: DepthFormat::Png16,
            cloud_frame: Frame::Lidar,
            cloud_colour: false,
            sparsify_width: None,
            max_points: None,
            max_depth: 80.0,
            cloud_filter: CloudFilter::default(),
        }
    }
}

/// Request options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Options {
    /// Run GDC when LiDAR is given (a given depth map is always corrected:
    /// that is what a run on a given map is for).
    pub gdc: bool,
    /// GDC settings (`plpp::gdc::GdcOptions`); defaults when absent.
    pub gdc_options: GdcOptions,
    /// Reduce a full scan to the 2- or 4-beam signal before use.
    pub simulate_beams: Option<u32>,
    /// Fraction of LiDAR pixels held out of GDC to measure it, in [0, 0.9].
    pub holdout_fraction: f64,
    pub holdout_seed: u64,
    pub outputs: OutputOptions,
    /// With GDC and landmarks, estimate the correction's error without
    /// ground truth: one more GDC run with some landmarks held out
    /// (`plpp::correction::self_check`; advisory).
    pub self_check: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            gdc: true,
            gdc_options: GdcOptions::default(),
            simulate_beams: None,
            holdout_fraction: 0.0,
            holdout_seed: 0,
            outputs: OutputOptions::default(),
            self_check: true,
        }
    }
}

/// Where a request's GDC settings stand in what its caller sent, so that
/// an error names the field as the caller wrote it.
pub const GDC_OPTIONS_FIELD: &str = "options.gdc_options";

/// Options that passed [`Options::check`]. The engine takes only these: a
/// request's options are checked once, at the front end that parsed them
/// and knows the caller's field names.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckedOptions(Options);

impl Default for CheckedOptions {
    /// The defaults, which are valid (a unit test checks them).
    fn default() -> Self {
        CheckedOptions(Options::default())
    }
}

impl std::ops::Deref for CheckedOptions {
    type Target = Options;
    fn deref(&self) -> &Options {
        &self.0
    }
}

impl Options {
    /// Checks ranges; errors name the option as `options.<name>`, the GDC
    /// settings as `<gdc_field>.<name>` (`gdc_field` is where the caller
    /// wrote them: [`GDC_OPTIONS_FIELD`] in a REST body).
    pub fn check(self, gdc_field: &str) -> Result<CheckedOptions> {
        self.gdc_options.validate_at(gdc_field)?;
        if let Some(b) = self.simulate_beams {
            crate::lidar::BeamFilter::preset(b)
                .map_err(|e| Error::invalid("options.simulate_beams", reason(&e)))?;
        }
        if !(0.0..=0.9).contains(&self.holdout_fraction) {
            return Err(Error::invalid(
                "options.holdout_fraction",
                format!("{} is outside [0, 0.9]", self.holdout_fraction),
            ));
        }
        self.outputs.check()?;
        Ok(CheckedOptions(self))
    }
}

impl OutputOptions {
    fn check(&self) -> Result<()> {
        if let Some(w) = self.sparsify_width {
            if w == 0 || w > 8192 {
                return Err(Error::invalid(
                    "options.outputs.sparsify_width",
                    format!("{w}: must be in 1..=8192 (512 or 1024 usual)"),
                ));
            }
        }
        if self.max_points == Some(0) {
            return Err(Error::invalid(
                "options.outputs.max_points",
                "must be at least 1",
            ));
        }
        if !(self.max_depth.is_finite() && self.max_depth > 0.0) {
            return Err(Error::invalid(
                "options.outputs.max_depth",
                format!("{} must be a positive number of metres", self.max_depth),
            ));
        }
        self.cloud_filter
            .validate("options.outputs.cloud_filter.")?;
        if self.depth_format == DepthFormat::Npy {
            return Err(Error::invalid(
                "options.outputs.depth_format",
                "npy is an input format: use png16 or float32",
            ));
        }
        Ok(())
    }
}

/// The reason of an `Invalid` error, without its field (re-labelled).
fn reason(e: &Error) -> String {
    match e {
        Error::Invalid { reason, .. } => reason.clone(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_parse_with_defaults_and_refuse_unknown_and_out_of_range() {
        let o: Options = serde_json::from_str(r#"{"simulate_beams": 4}"#).unwrap();
        assert_eq!(o.simulate_beams, Some(4));
        assert!(o.gdc && o.outputs.depth);
        assert_eq!(
            o.clone().check(GDC_OPTIONS_FIELD).unwrap().simulate_beams,
            Some(4)
        );
        assert_eq!(
            *CheckedOptions::default(),
            Options::default().check(GDC_OPTIONS_FIELD).unwrap().0
        );
        assert!(serde_json::from_str::<Options>(r#"{"simulate_beam": 4}"#).is_err());
        for (json, field) in [
            (r#"{"simulate_beams": 3}"#, "options.simulate_beams"),
            (r#"{"holdout_fraction": 1.5}"#, "options.holdout_fraction"),
            (
                r#"{"outputs": {"max_points": 0}}"#,
                "options.outputs.max_points",
            ),
            (
                r#"{"outputs": {"sparsify_width": 0}}"#,
                "options.outputs.sparsify_width",
            ),
            (
                r#"{"outputs": {"max_depth": -1}}"#,
                "options.outputs.max_depth",
            ),
            (r#"{"gdc_options": {"k": 0}}"#, "options.gdc_options.k"),
            (
                r#"{"outputs": {"cloud_filter": {"tail_disparity_jump": 0}}}"#,
                "options.outputs.cloud_filter.tail_disparity_jump",
            ),
        ] {
            let o: Options = serde_json::from_str(json).unwrap();
            match o.check(GDC_OPTIONS_FIELD) {
                Err(Error::Invalid { field: f, .. }) => assert_eq!(f, field, "{json}"),
                other => panic!("{json}: {other:?}"),
            }
        }
    }
}
