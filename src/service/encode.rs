//! Outputs as bytes, the same for every protocol: depth maps as KITTI
//! 16-bit PNG or float32, clouds as float32 xyz (and RGB8), and the cloud
//! selection (frame, 64-line sparsification, size cap).

use super::decode::DepthFormat;
use super::options::OutputOptions;
use super::outcome::Outcome;
use crate::camera::Calibration;
use crate::cloud::{depth_to_cloud, Frame, PointCloud};
use crate::cloud_filter::Context;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::lidar::sparsify_64_lines;
use crate::rgb::RgbImage;

/// An encoded depth map.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct EncodedDepth {
    pub width: usize,
    pub height: usize,
    /// `Png16` or `Float32`.
    pub format: DepthFormat,
    pub data: Vec<u8>,
}

/// An encoded point cloud: float32 x, y, z per point, optional RGB8.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct EncodedCloud {
    pub frame: Frame,
    pub count: usize,
    pub xyz: Vec<u8>,
    pub rgb: Option<Vec<u8>>,
}

/// The payloads a caller asked for.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct Encoded {
    pub depth: Option<EncodedDepth>,
    pub corrected_depth: Option<EncodedDepth>,
    pub points: Option<EncodedCloud>,
}

impl Encoded {
    /// Bytes of payload (before any base64).
    pub(crate) fn bytes(&self) -> usize {
        let depth = |d: &Option<EncodedDepth>| d.as_ref().map_or(0, |d| d.data.len());
        depth(&self.depth)
            + depth(&self.corrected_depth)
            + self
                .points
                .as_ref()
                .map_or(0, |p| p.xyz.len() + p.rgb.as_ref().map_or(0, Vec::len))
    }
}

/// Encodes `d` as asked (`Npy`, refused by validation, falls back to PNG).
pub(crate) fn depth(d: &DepthMap, format: DepthFormat) -> Result<EncodedDepth> {
    let (format, data) = match format {
        DepthFormat::Float32 => (
            DepthFormat::Float32,
            d.data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ),
        DepthFormat::Png16 | DepthFormat::Npy => (DepthFormat::Png16, d.to_png16()?),
    };
    Ok(EncodedDepth {
        width: d.width,
        height: d.height,
        format,
        data,
    })
}

/// The cloud as asked: filter, frame, 64-line sparsification, size cap.
pub(crate) fn cloud(
    depth: &DepthMap,
    calib: &Calibration,
    o: &OutputOptions,
    ctx: &Context<'_>,
) -> Result<PointCloud> {
    let depth = o.cloud_filter.filtered(depth, calib, ctx)?;
    let depth = depth.as_ref();
    let lidar = depth_to_cloud(depth, calib, Frame::Lidar, o.max_depth);
    let mut idx: Vec<usize> = match o.sparsify_width {
        Some(w) => {
            let pts: Vec<[f32; 4]> = lidar.xyz.iter().map(|p| [p[0], p[1], p[2], 1.0]).collect();
            sparsify_64_lines(&pts, w).map_err(|e| match e {
                Error::Invalid { reason, .. } => {
                    Error::invalid("options.outputs.sparsify_width", reason)
                }
                other => other,
            })?
        }
        None => (0..lidar.len()).collect(),
    };
    if let Some(m) = o.max_points {
        if idx.len() > m {
            // Even stride keeps the cloud's coverage; truncation would keep
            // only the top of the image.
            idx = (0..m).map(|i| idx[i * idx.len() / m]).collect();
        }
    }
    Ok(match o.cloud_frame {
        Frame::Lidar => lidar.select(&idx),
        Frame::Camera => depth_to_cloud(depth, calib, Frame::Camera, o.max_depth).select(&idx),
    })
}

/// The cloud of a run's best depth, as its caller asked: the filter's
/// model range is the model's that made the depth (none for a caller's own
/// map), its spread map the run's.
pub(crate) fn outcome_cloud(outcome: &Outcome) -> Result<PointCloud> {
    let ctx = Context {
        model_range: outcome.model.as_ref().map(|m| m.depth_range),
        disparity_std: outcome.disparity_std.as_deref(),
    };
    cloud(outcome.best_depth(), &outcome.calib, &outcome.outputs, &ctx)
}

/// The colour image for a cloud, when the caller asked for colour.
pub(crate) fn colour(outcome: &Outcome) -> Option<&RgbImage> {
    outcome
        .left
        .as_deref()
        .filter(|_| outcome.outputs.cloud_colour)
}

fn encode_cloud(cloud: &PointCloud, colour: Option<&RgbImage>) -> EncodedCloud {
    let xyz = cloud
        .xyz
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let rgb = colour.map(|img| {
        cloud
            .pixel
            .iter()
            .flat_map(|&p| {
                let i = p as usize * 3;
                [img.data[i], img.data[i + 1], img.data[i + 2]]
            })
            .collect()
    });
    EncodedCloud {
        frame: cloud.frame,
        count: cloud.len(),
        xyz,
        rgb,
    }
}

/// Encodes what the caller asked for (`outcome.outputs`). The depth before
/// correction comes back only when the model made it (a caller's own map is
/// not sent back).
pub(crate) fn outputs(outcome: &Outcome) -> Result<Encoded> {
    let o = &outcome.outputs;
    let mut e = Encoded::default();
    if o.depth && outcome.model.is_some() {
        e.depth = Some(depth(&outcome.depth, o.depth_format)?);
    }
    if o.corrected_depth {
        e.corrected_depth = outcome
            .corrected
            .as_ref()
            .map(|d| depth(d, o.depth_format))
            .transpose()?;
    }
    if o.points {
        let c = outcome_cloud(outcome)?;
        e.points = Some(encode_cloud(&c, colour(outcome)));
    }
    Ok(e)
}
