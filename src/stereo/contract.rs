//! The plpp model contract, read from the ONNX `metadata_props`.
//!
//! A model that lacks any required key is refused at load with one message
//! naming every missing or malformed key, so a wrongly exported model fails
//! at start-up and not on the first request.

use serde::Serialize;

use crate::error::{Error, Result};

/// Keys every model must carry (see model/export.py, which writes them).
pub(crate) const REQUIRED_KEYS: [&str; 13] = [
    "plpp.contract",
    "name",
    "version",
    "kind",
    "input_height",
    "input_width",
    "size_multiple",
    "dynamic_shape",
    "padding",
    "depth_min",
    "depth_max",
    "weights",
    "license",
];

/// The newest contract version this code implements; every older one
/// (from 1) is read too.
pub(crate) const CONTRACT_VERSION: &str = "2";

/// Keys a contract-2 model carries besides [`REQUIRED_KEYS`]; one whose
/// `outputs` list the mode ([`DISPARITY_MODE`], [`DEPTH_MODE`]) carries
/// `mode_window` too.
pub(crate) const REQUIRED_KEYS_V2: [&str; 1] = ["outputs"];

/// Contract 2's outputs (besides `depth` and `disparity`), computed from the
/// distribution over disparities that the soft-argmin averages
/// (model/confidence.py):
/// the distribution's standard deviation, pixels at the input resolution.
pub(crate) const DISPARITY_STD: &str = "disparity_std";
/// The soft-argmin within `mode_window` px of the distribution's peak.
pub(crate) const DISPARITY_MODE: &str = "disparity_mode";
/// `DISPARITY_MODE` converted like `depth` (metres, same clamp).
pub(crate) const DEPTH_MODE: &str = "depth_mode";

/// How the caller pads images to the model size. The only convention in
/// use (and the one PSMNet's KITTI script uses) adds rows at the top and
/// columns on the right, filled with one RGB colour; the graph masks that
/// colour to exact zero after normalisation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct PadConvention {
    pub value: [u8; 3],
}

impl PadConvention {
    /// Parses `top,right;value=R,G,B`.
    pub fn parse(s: &str) -> std::result::Result<Self, String> {
        let (sides, value) = s
            .split_once(';')
            .ok_or_else(|| format!("expected 'top,right;value=R,G,B', got '{s}'"))?;
        if sides.trim() != "top,right" {
            return Err(format!(
                "padding sides '{sides}' not supported (only 'top,right')"
            ));
        }
        let rgb = value
            .trim()
            .strip_prefix("value=")
            .ok_or_else(|| format!("expected 'value=R,G,B', got '{value}'"))?;
        let parts: Vec<&str> = rgb.split(',').collect();
        if parts.len() != 3 {
            return Err(format!("pad value '{rgb}' is not three numbers"));
        }
        let mut v = [0u8; 3];
        for (slot, p) in v.iter_mut().zip(&parts) {
            *slot = p
                .trim()
                .parse()
                .map_err(|_| format!("pad value '{p}' is not a number in 0..=255"))?;
        }
        Ok(PadConvention { value: v })
    }
}

/// What the server knows about its model, from the contract metadata.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelInfo {
    /// The contract version, 1 or 2 (2: the outputs [`DISPARITY_STD`],
    /// [`DISPARITY_MODE`] and [`DEPTH_MODE`] exist).
    pub contract: u32,
    /// Contract 2: the mode-centred disparity's window, +- this many
    /// pixels (disparity planes) around the distribution's peak.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mode_window: Option<u32>,
    pub name: String,
    pub version: String,
    /// `psmnet` or `sdn`.
    pub kind: String,
    /// The size images are padded to (the export size).
    pub input_height: usize,
    pub input_width: usize,
    /// With a dynamic shape, larger images are padded up to a multiple of this.
    pub size_multiple: usize,
    pub dynamic_shape: bool,
    pub padding: PadConvention,
    pub depth_min: f32,
    pub depth_max: f32,
    pub weights: String,
    pub license: String,
}

impl ModelInfo {
    /// Reads the contract from a metadata lookup (`key -> value`).
    /// `source` names the model file in errors.
    pub fn from_metadata(source: &str, get: impl Fn(&str) -> Option<String>) -> Result<Self> {
        let missing: Vec<&str> = REQUIRED_KEYS
            .iter()
            .copied()
            .filter(|k| get(k).is_none())
            .collect();
        if !missing.is_empty() {
            return Err(Error::Model(format!(
                "{source} is not a plpp stereo model: metadata_props lacks {} (see model/export.py)",
                missing.join(", ")
            )));
        }
        // Every key is present from here on.
        let val = |k: &str| get(k).unwrap_or_default();
        let mut bad = Vec::new();
        let contract = match val("plpp.contract").trim().parse::<u32>() {
            Ok(v @ 1..=2) => v,
            _ => {
                bad.push(format!(
                    "plpp.contract = '{}' (this server implements 1 to {CONTRACT_VERSION})",
                    val("plpp.contract")
                ));
                0
            }
        };
        let mode_window = if contract >= 2 {
            v2_keys(&get, &mut bad)
        } else {
            None
        };
        let num = |k: &str, bad: &mut Vec<String>| -> usize {
            match val(k).trim().parse::<usize>() {
                Ok(n) if n > 0 => n,
                _ => {
                    bad.push(format!("{k} = '{}' is not a positive integer", val(k)));
                    0
                }
            }
        };
        let input_height = num("input_height", &mut bad);
        let input_width = num("input_width", &mut bad);
        let size_multiple = num("size_multiple", &mut bad);
        let real = |k: &str, bad: &mut Vec<String>| -> f32 {
            match val(k).trim().parse::<f32>() {
                Ok(x) if x.is_finite() && x > 0.0 => x,
                _ => {
                    bad.push(format!("{k} = '{}' is not a positive number", val(k)));
                    0.0
                }
            }
        };
        let depth_min = real("depth_min", &mut bad);
        let depth_max = real("depth_max", &mut bad);
        if depth_min >= depth_max && depth_max > 0.0 {
            bad.push(format!("depth_min {depth_min} >= depth_max {depth_max}"));
        }
        let dynamic_shape = match val("dynamic_shape").as_str() {
            "true" => true,
            "false" => false,
            other => {
                bad.push(format!("dynamic_shape = '{other}' is not true or false"));
                false
            }
        };
        if size_multiple > 0
            && (input_height % size_multiple != 0 || input_width % size_multiple != 0)
        {
            bad.push(format!(
                "input_height x input_width = {input_height}x{input_width} is not a multiple of size_multiple {size_multiple}"
            ));
        }
        let padding = match PadConvention::parse(&val("padding")) {
            Ok(p) => p,
            Err(e) => {
                bad.push(format!("padding: {e}"));
                PadConvention { value: [0; 3] }
            }
        };
        let kind = val("kind");
        if kind != "psmnet" && kind != "sdn" {
            bad.push(format!("kind = '{kind}' is neither psmnet nor sdn"));
        }
        if !bad.is_empty() {
            return Err(Error::Model(format!(
                "{source}: malformed contract metadata: {}",
                bad.join("; ")
            )));
        }
        Ok(ModelInfo {
            contract,
            mode_window,
            name: val("name"),
            version: val("version"),
            kind,
            input_height,
            input_width,
            size_multiple,
            dynamic_shape,
            padding,
            depth_min,
            depth_max,
            weights: val("weights"),
            license: val("license"),
        })
    }

    /// Whether the model has contract 2's confidence output
    /// (`disparity_std`).
    pub fn has_confidence(&self) -> bool {
        self.contract >= 2
    }

    /// Whether the model has the mode-centred outputs too (a contract-2
    /// model with a `mode_window`).
    pub fn has_mode(&self) -> bool {
        self.has_confidence() && self.mode_window.is_some()
    }

    /// The outputs a backend reads, in the order [`StereoOutput::from_maps`]
    /// takes them: `depth`, then for contract 2 `disparity_std`, then
    /// `depth_mode` where the model has it.
    ///
    /// [`StereoOutput::from_maps`]: super::backend::StereoOutput::from_maps
    pub fn output_names(&self) -> Vec<&'static str> {
        let mut names = vec!["depth"];
        if self.has_confidence() {
            names.push(DISPARITY_STD);
        }
        if self.has_mode() {
            names.push(DEPTH_MODE);
        }
        names
    }

    /// The common padded size of a batch of images of sizes `(w, h)`: the
    /// model size, or for a dynamic model and a larger image the next
    /// multiple of `size_multiple` above it. A fixed-size model refuses
    /// images larger than its size (cropping would lose the image's content).
    pub fn padded_size(&self, sizes: &[(usize, usize)]) -> Result<(usize, usize)> {
        let round = |x: usize| x.div_ceil(self.size_multiple) * self.size_multiple;
        let (mut w, mut h) = (self.input_width, self.input_height);
        for &(iw, ih) in sizes {
            if !self.dynamic_shape && (iw > self.input_width || ih > self.input_height) {
                return Err(Error::invalid(
                    "left",
                    format!(
                        "image {iw}x{ih} is larger than the model's fixed input {}x{}",
                        self.input_width, self.input_height
                    ),
                ));
            }
            w = w.max(round(iw));
            h = h.max(round(ih));
        }
        Ok((w, h))
    }
}

/// Checks contract 2's keys: `outputs` names the three confidence outputs
/// beside `depth`, `mode_window` is a positive integer (returned).
fn v2_keys(get: &impl Fn(&str) -> Option<String>, bad: &mut Vec<String>) -> Option<u32> {
    let missing: Vec<&str> = REQUIRED_KEYS_V2
        .iter()
        .copied()
        .filter(|k| get(k).is_none())
        .collect();
    if !missing.is_empty() {
        bad.push(format!("plpp.contract 2 needs {}", missing.join(", ")));
        return None;
    }
    let outputs = get("outputs").unwrap_or_default();
    let listed: Vec<&str> = outputs.split(',').map(str::trim).collect();
    // The mode is optional, but both its maps or neither.
    let with_mode = listed.contains(&DISPARITY_MODE) || listed.contains(&DEPTH_MODE);
    let needed: &[&str] = if with_mode {
        &["depth", DISPARITY_STD, DISPARITY_MODE, DEPTH_MODE]
    } else {
        &["depth", DISPARITY_STD]
    };
    let absent: Vec<&str> = needed
        .iter()
        .copied()
        .filter(|o| !listed.contains(o))
        .collect();
    if !absent.is_empty() {
        bad.push(format!(
            "outputs = '{outputs}' lacks {} (plpp.contract 2)",
            absent.join(", ")
        ));
    }
    if !with_mode {
        return None;
    }
    let Some(window) = get("mode_window") else {
        bad.push(format!(
            "plpp.contract 2 with {DISPARITY_MODE} needs mode_window"
        ));
        return None;
    };
    match window.trim().parse::<u32>() {
        Ok(k) if k > 0 => Some(k),
        _ => {
            bad.push(format!(
                "mode_window = '{window}' is not a positive integer"
            ));
            None
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::collections::HashMap;

    pub(crate) fn psmnet_metadata() -> HashMap<String, String> {
        [
            ("plpp.contract", "1"),
            ("name", "psmnet-kitti2015"),
            ("version", "1"),
            ("kind", "psmnet"),
            ("input_height", "384"),
            ("input_width", "1248"),
            ("size_multiple", "16"),
            ("dynamic_shape", "true"),
            ("padding", "top,right;value=124,116,104"),
            ("depth_min", "1.0"),
            ("depth_max", "400.0"),
            ("weights", "official"),
            ("license", "MIT"),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
    }

    pub(crate) fn v2_metadata() -> HashMap<String, String> {
        let mut md = psmnet_metadata();
        md.insert("plpp.contract".into(), "2".into());
        md.insert(
            "outputs".into(),
            "depth,disparity,disparity_std,disparity_mode,depth_mode".into(),
        );
        md.insert("mode_window".into(), "4".into());
        md
    }

    fn parse(md: &HashMap<String, String>) -> Result<ModelInfo> {
        ModelInfo::from_metadata("m.onnx", |k| md.get(k).cloned())
    }

    #[test]
    fn reads_a_complete_contract() {
        let info = parse(&psmnet_metadata()).unwrap();
        assert_eq!((info.input_width, info.input_height), (1248, 384));
        assert_eq!(info.padding.value, [124, 116, 104]);
        assert!(info.dynamic_shape);
        assert_eq!(info.depth_max, 400.0);
        assert_eq!((info.contract, info.mode_window), (1, None));
        assert!(!info.has_confidence());
        // a v1 model's description (`/v1/model`) has no mode_window key
        let json = serde_json::to_value(&info).unwrap();
        assert!(json.get("mode_window").is_none(), "{json}");
    }

    #[test]
    fn reads_contract_2() {
        let info = parse(&v2_metadata()).unwrap();
        assert_eq!((info.contract, info.mode_window), (2, Some(4)));
        assert!(info.has_confidence());
    }

    pub(crate) fn v2_std_only_metadata() -> HashMap<String, String> {
        let mut md = psmnet_metadata();
        md.insert("plpp.contract".into(), "2".into());
        md.insert("outputs".into(), "depth,disparity,disparity_std".into());
        md
    }

    #[test]
    fn reads_contract_2_without_the_mode() {
        let info = parse(&v2_std_only_metadata()).unwrap();
        assert_eq!((info.contract, info.mode_window), (2, None));
        assert!(info.has_confidence() && !info.has_mode());
        assert_eq!(info.output_names(), ["depth", DISPARITY_STD]);
        let full = parse(&v2_metadata()).unwrap();
        assert_eq!(full.output_names(), ["depth", DISPARITY_STD, DEPTH_MODE]);
    }

    #[test]
    fn contract_2_needs_its_keys() {
        for (k, v) in [
            ("outputs", None),
            ("mode_window", None),
            ("outputs", Some("depth,disparity")),
            (
                "outputs",
                Some("depth,disparity,disparity_std,disparity_mode"),
            ),
            ("mode_window", Some("0")),
            ("mode_window", Some("four")),
        ] {
            let mut md = v2_metadata();
            match v {
                None => md.remove(k),
                Some(v) => md.insert(k.into(), v.into()),
            };
            let e = parse(&md).unwrap_err().to_string();
            assert!(e.contains(k), "{k}={v:?}: {e}");
        }
        // the same keys on a v1 model are ignored
        let mut md = psmnet_metadata();
        md.insert("mode_window".into(), "zero".into());
        assert_eq!(parse(&md).unwrap().mode_window, None);
    }

    #[test]
    fn names_every_missing_key() {
        let mut md = psmnet_metadata();
        md.remove("padding");
        md.remove("license");
        let e = parse(&md).unwrap_err().to_string();
        assert!(e.contains("padding") && e.contains("license"), "{e}");
        assert!(!e.contains("depth_min"), "{e}");
        let e = parse(&HashMap::new()).unwrap_err().to_string();
        for k in REQUIRED_KEYS {
            assert!(e.contains(k), "{k} not named in {e}");
        }
    }

    #[test]
    fn refuses_malformed_values() {
        for (k, v) in [
            ("plpp.contract", "3"),
            ("plpp.contract", "0"),
            ("input_height", "abc"),
            ("input_width", "1000"),
            ("dynamic_shape", "yes"),
            ("padding", "bottom,left;value=0,0,0"),
            ("padding", "top,right;value=1,2"),
            ("depth_min", "500"),
            ("kind", "monodepth"),
        ] {
            let mut md = psmnet_metadata();
            md.insert(k.into(), v.into());
            let e = parse(&md).unwrap_err().to_string();
            assert!(e.contains(k), "{k}={v}: {e}");
        }
    }

    #[test]
    fn padded_size_is_model_size_or_next_multiple() {
        let info = parse(&psmnet_metadata()).unwrap();
        assert_eq!(
            info.padded_size(&[(1241, 376), (1226, 370)]).unwrap(),
            (1248, 384)
        );
        assert_eq!(info.padded_size(&[(1250, 400)]).unwrap(), (1264, 400));
        let mut md = psmnet_metadata();
        md.insert("dynamic_shape".into(), "false".into());
        let fixed = parse(&md).unwrap();
        let e = fixed.padded_size(&[(1250, 375)]).unwrap_err();
        assert!(matches!(e, Error::Invalid { .. }), "{e}");
    }
}
