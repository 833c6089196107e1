//! plpp: Pseudo-LiDAR++ as a library and a service.
//!
//! Stereo depth (SDN or PSMNet as ONNX models), pseudo-LiDAR point clouds,
//! graph-based depth correction (GDC) with a sparse LiDAR, and per-range
//! error statistics. The numerics (camera, kitti, lidar, depth, cloud, gdc,
//! stats) know nothing of the service and serve the CLI and tests alike.

// `!(x > 0.0)` is how validation rejects NaN along with non-positive
// values; clippy's suggested `partial_cmp` form hides that intent.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Small fixed-size matrix code reads best with explicit indices.
#![allow(clippy::needless_range_loop)]

pub mod api;
pub mod camera;
pub mod cloud;
pub mod cloud_filter;
pub mod correction;
pub mod depth;
pub mod error;
#[cfg(feature = "testing")]
pub mod fuzz;
pub mod gdc;
pub mod kitti;
pub mod kitti_sequence;
pub mod lidar;
pub(crate) mod npy;
pub mod picture;
pub mod protocol;
pub(crate) mod records;
pub mod relabel;
pub mod rgb;
pub mod server;
pub mod service;
pub mod stats;
pub mod stereo;
pub(crate) mod sweep;
pub mod synthetic;

pub use error::{Error, Result};
