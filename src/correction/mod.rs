//! One frame's correction: the one path the service, `plpp relabel`,
//! `plpp eval-gdc` and the cross-validation all take.
//!
//! ```text
//! calibration + scan --[landmarks]--> landmark depth (the sparse LiDAR)
//!                                     reference depth (the full scan)
//! other sweeps --[sweeps]--> more landmarks, gated against the stereo
//! stereo + landmarks --[correct_frame]--> corrected depth, diagnostics, warnings
//!                    --[envelope]--> the correction bounded in elevation
//!                    --[column_carry]--> carried up vertical surfaces
//! stereo, corrected, landmarks, reference --[evaluation]--> evaluated pixels, statistics
//! ```
//!
//! The evaluated pixels are the protocol's (`../shared/reference`): a
//! reference depth, no landmark, a positive stereo depth. They do not
//! depend on whether GDC ran, so the stereo's figures of a frame are the
//! same with GDC on or off.
//!
//! Everything that changes how a frame is corrected enters here, once.

pub mod column_carry;
pub(crate) mod envelope;
pub(crate) mod evaluation;
mod frame;
pub mod landmarks;
mod maps;
pub mod rig;
pub mod self_check;
pub mod sweeps;
mod warning;

pub use evaluation::{evaluated, evaluation_mask, Samples};
pub use frame::{correct_frame, FrameCorrection, OnGdcError};
pub use maps::FrameMaps;
pub use warning::Warning;
