//! The GDC settings a cross-validation chooses among ([`super::cv`]): a
//! candidate is a named [`GdcOptions`]; candidates come from a JSON file or
//! from the built-in grid around a base setting.

use serde::Serialize;

use crate::error::{Error, Result};
use crate::gdc::GdcOptions;

/// One setting tried.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    pub name: String,
    pub options: GdcOptions,
}

/// Candidates from JSON: `[{"name": ..., "options": {...}}]`, each
/// `options` object overriding `base`'s fields.
pub fn parse_candidates(base: &GdcOptions, text: &str) -> Result<Vec<Candidate>> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Entry {
        name: String,
        #[serde(default)]
        options: serde_json::Map<String, serde_json::Value>,
    }
    let entries: Vec<Entry> = serde_json::from_str(text).map_err(|e| {
        Error::invalid("candidates", format!("not a JSON array of candidates: {e}"))
    })?;
    entries
        .into_iter()
        .map(|e| {
            Ok(Candidate {
                options: base
                    .overridden(e.options)
                    .map_err(|err| Error::invalid("candidates", format!("{}: {err}", e.name)))?,
                name: e.name,
            })
        })
        .collect()
}

/// The built-in grid: soft landmarks (off or three LiDAR noise levels),
/// three elevation bands, three depth-dependent and three fixed gate
/// terms around `base` (108 settings). Names list each setting.
pub fn default_candidates(base: &GdcOptions) -> Vec<Candidate> {
    let mut out = Vec::new();
    for noise in [None, Some(0.01), Some(0.02), Some(0.05)] {
        for band in [[-1.0, 6.0], [-2.0, 8.0], [-2.0, 12.0]] {
            for gate_quadratic in [0.002, 0.003, 0.004] {
                for gate in [0.25, 0.5, 1.0] {
                    let options = GdcOptions {
                        lidar_noise: noise,
                        band: Some(band),
                        gate_quadratic,
                        gate,
                        ..base.clone()
                    };
                    let noise = noise.map_or("off".to_string(), |v| format!("{v}"));
                    out.push(Candidate {
                        name: format!(
                            "lidar_noise={noise} band={:?} gate={gate}+{gate_quadratic}G^2",
                            band
                        ),
                        options,
                    });
                }
            }
        }
    }
    out
}
