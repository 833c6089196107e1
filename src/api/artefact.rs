//! REST's `?output=`: one binary artefact instead of the JSON body.

use crate::cloud::{to_kitti_bin, to_ply};
use crate::error::{Error, Result};
use crate::service::encode;
use crate::service::Outcome;

/// One binary output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum ArtefactKind {
    DepthPng,
    PointsBin,
    PointsPly,
}

impl ArtefactKind {
    /// The `output` query value: `None` for JSON.
    pub(crate) fn from_query(value: Option<&str>) -> Result<Option<Self>> {
        match value {
            None | Some("json") => Ok(None),
            Some("depth_png") => Ok(Some(ArtefactKind::DepthPng)),
            Some("points_bin") => Ok(Some(ArtefactKind::PointsBin)),
            Some("points_ply") => Ok(Some(ArtefactKind::PointsPly)),
            Some(s) => Err(Error::invalid(
                "output",
                format!("'{s}': use depth_png, points_bin or points_ply"),
            )),
        }
    }

    pub(crate) fn content_type(self) -> &'static str {
        match self {
            ArtefactKind::DepthPng => "image/png",
            ArtefactKind::PointsBin | ArtefactKind::PointsPly => "application/octet-stream",
        }
    }

    pub(crate) fn file_name(self) -> &'static str {
        match self {
            ArtefactKind::DepthPng => "depth.png",
            ArtefactKind::PointsBin => "points.bin",
            ArtefactKind::PointsPly => "points.ply",
        }
    }

    /// The artefact's bytes, from the best depth of the run (cloud settings
    /// from the run's output options).
    pub(crate) fn render(self, outcome: &Outcome) -> Result<Vec<u8>> {
        Ok(match self {
            ArtefactKind::DepthPng => outcome.best_depth().to_png16()?,
            ArtefactKind::PointsBin => to_kitti_bin(&encode::outcome_cloud(outcome)?),
            ArtefactKind::PointsPly => {
                to_ply(&encode::outcome_cloud(outcome)?, encode::colour(outcome))
            }
        })
    }
}
