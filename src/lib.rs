//! plpp: Pseudo-LiDAR++ as a library and a service.
//!
//! Stereo depth (SDN or PSMNet as ONNX models), pseudo-LiDAR point clouds,
//! graph-based depth correction (GDC) with a sparse LiDAR, and per-range
//! error statistics. The numerics (camera, kitti, lidar, depth, cloud, gdc,
//! stats) know nothing of the service and serve the CLI and tests alike.

pub mod api;
pub mod camera;
pub mod cloud;
pub mod depth;
pub mod error;
pub mod gdc;
pub mod kitti;
pub mod lidar;
pub mod rgb;
pub mod service;
pub mod stats;
pub mod stereo;

pub use error::{Error, Result};
