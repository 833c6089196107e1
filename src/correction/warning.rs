//! What a frame's correction tells its caller without failing.

use std::fmt;

/// A condition a response or a relabelled frame reports beside its
/// results. The texts are part of the wire and file formats.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Warning {
    /// The LiDAR given with the frame has no point in the image.
    NoLidarInImage,
    /// GDC was asked for, but no landmark falls in the image.
    NoLandmarkInImage,
    /// GDC ran, but every landmark lies outside its region or gate.
    NoLandmarkInRange,
    /// GDC failed for a reason that is not the caller's; the stereo depth
    /// is returned uncorrected.
    GdcFailed(String),
    /// The self-check's GDC run failed; the correction stands without it.
    SelfCheckFailed(String),
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Warning::NoLidarInImage => f.write_str("no LiDAR point falls inside the image"),
            Warning::NoLandmarkInImage => {
                f.write_str("GDC skipped: no LiDAR landmark in the image")
            }
            Warning::NoLandmarkInRange => f.write_str("GDC: no landmark in range: depth unchanged"),
            Warning::GdcFailed(e) => write!(f, "GDC skipped: {e}"),
            Warning::SelfCheckFailed(e) => write!(f, "self-check left out: {e}"),
        }
    }
}
