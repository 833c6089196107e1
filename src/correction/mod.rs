//! One frame's correction: the one path the service, `plpp relabel`,
//! `plpp eval-gdc` and the cross-validation all take.
//!
//! ```text
//! calibration + scan --[landmarks]--> landmark depth (the sparse LiDAR)
//!                                     reference depth (the full scan)
//! stereo + landmarks --[correct_frame]--> corrected depth, diagnostics, warnings
//! stereo, corrected, landmarks, reference --[evaluation]--> evaluated pixels, statistics
//! ```
//!
//! The evaluated pixels are the protocol's (`../shared/reference`): a
//! reference depth, no landmark, a positive stereo depth. They do not
//! depend on whether GDC ran, so the stereo's figures of a frame are the
//! same with GDC on or off.
//!
//! Everything that changes how a frame is corrected enters here, once.

pub mod evaluation;
mod frame;
pub mod landmarks;
pub mod rig;
mod warning;

pub use evaluation::{evaluated, evaluation_mask, Samples};
pub use frame::{correct_frame, Frame, FrameCorrection, OnGdcError};
pub use warning::Warning;
