//! Camera geometry with the KITTI devkit conventions.
//!
//! Frames: LiDAR (Velodyne) -> reference camera (cam 0) -> rectified camera
//! (`R0_rect`) -> image of camera 2 (`P2`). Depth means the rectified-camera
//! `z`. The projection rectified -> image is the full 3x4 matrix `P2`:
//! `u = (fu x + cu z + p03) / (z + p23)`, `v = (fv y + cv z + p13) / (z + p23)`.
//! Back-projection is its exact inverse for a given depth, which reduces to the
//! paper's `x = (u - cu) z / fu + b_x` with `b_x = -p03 / fu` when `p23 = 0`
//! (KITTI's `p23` is a few millimetres; keeping it makes round trips exact).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A 4x4 homogeneous transform, row-major.
pub type Mat4 = [[f64; 4]; 4];

/// Intrinsics of the left (camera 2) image, the stereo baseline and the
/// LiDAR-to-rectified-camera transform: everything the pipeline needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub fu: f64,
    pub fv: f64,
    pub cu: f64,
    pub cv: f64,
    /// `P2[0,3]`, `P2[1,3]`, `P2[2,3]`: the camera-2 offset terms of `P2`.
    pub p03: f64,
    pub p13: f64,
    pub p23: f64,
    /// Stereo baseline in metres, `(P3[0,3] - P2[0,3]) / -fu`.
    pub baseline: f64,
    /// LiDAR -> rectified camera (`R0_rect * Tr_velo_to_cam`).
    pub velo_to_rect: Mat4,
    /// Rectified camera -> LiDAR, the exact inverse of `velo_to_rect`.
    pub rect_to_velo: Mat4,
}

/// The structured form of a calibration, as an API caller sends it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StructuredCalibration {
    pub fu: f64,
    pub fv: f64,
    pub cu: f64,
    pub cv: f64,
    /// Camera-2 offset from the reference camera along x (m), `P2[0,3] / -fu`.
    #[serde(default)]
    pub bx: f64,
    /// Camera-2 offset along y (m), `P2[1,3] / -fv`.
    #[serde(default)]
    pub by: f64,
    pub baseline: f64,
    /// LiDAR -> rectified camera, 4x4 row-major (16 numbers).
    pub velo_to_rect: Vec<f64>,
}

impl Calibration {
    /// Builds a calibration from the matrices of a KITTI calibration file,
    /// checking the values. `source` names the file in error messages.
    pub fn from_matrices(
        source: &str,
        p2: &[f64; 12],
        p3: &[f64; 12],
        r0_rect: &[f64; 9],
        tr_velo_to_cam: &[f64; 12],
    ) -> Result<Self> {
        let fu = p2[0];
        let p3_fu = p3[0];
        if !(fu > 0.0) {
            return Err(Error::invalid(
                format!("{source}: P2"),
                format!("focal length fu = P2[0,0] must be > 0, got {fu}"),
            ));
        }
        if !(p3_fu > 0.0) {
            return Err(Error::invalid(
                format!("{source}: P3"),
                format!("focal length P3[0,0] must be > 0, got {p3_fu}"),
            ));
        }
        let baseline = (p3[3] - p2[3]) / -fu;
        if !(baseline > 0.0) {
            return Err(Error::invalid(
                format!("{source}: P3"),
                format!("stereo baseline (P3[0,3] - P2[0,3]) / -fu must be > 0, got {baseline}"),
            ));
        }
        let mut r0 = identity();
        for i in 0..3 {
            for j in 0..3 {
                r0[i][j] = r0_rect[3 * i + j];
            }
        }
        let velo_to_rect = mul4(&r0, &affine_3x4(tr_velo_to_cam));
        let rect_to_velo = invert_affine(&velo_to_rect).ok_or_else(|| {
            Error::invalid(
                format!("{source}: Tr_velo_to_cam"),
                "R0_rect * Tr_velo_to_cam is singular",
            )
        })?;
        let cal = Calibration {
            fu,
            fv: p2[5],
            cu: p2[2],
            cv: p2[6],
            p03: p2[3],
            p13: p2[7],
            p23: p2[11],
            baseline,
            velo_to_rect,
            rect_to_velo,
        };
        cal.check(source)?;
        Ok(cal)
    }

    /// Builds a calibration from structured values (the API form).
    pub fn from_structured(s: &StructuredCalibration) -> Result<Self> {
        let m = row_major_4x4("calibration.velo_to_rect", &s.velo_to_rect)?;
        if m[3] != [0.0, 0.0, 0.0, 1.0] {
            return Err(Error::invalid(
                "calibration.velo_to_rect",
                "last row must be 0 0 0 1",
            ));
        }
        let rect_to_velo = invert_affine(&m)
            .ok_or_else(|| Error::invalid("calibration.velo_to_rect", "matrix is singular"))?;
        let cal = Calibration {
            fu: s.fu,
            fv: s.fv,
            cu: s.cu,
            cv: s.cv,
            p03: -s.fu * s.bx,
            p13: -s.fv * s.by,
            p23: 0.0,
            baseline: s.baseline,
            velo_to_rect: m,
            rect_to_velo,
        };
        cal.check("calibration")?;
        Ok(cal)
    }

    fn check(&self, source: &str) -> Result<()> {
        // Focal lengths first: `bx` and `by` are derived by dividing by them.
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(positive(self.fu) && positive(self.fv)) {
            return Err(Error::invalid(
                format!("{source}: fu"),
                format!(
                    "focal lengths must be finite and > 0, got fu={} fv={}",
                    self.fu, self.fv
                ),
            ));
        }
        let named = [
            ("fu", self.fu),
            ("fv", self.fv),
            ("cu", self.cu),
            ("cv", self.cv),
            ("bx", self.bx()),
            ("by", self.by()),
            ("baseline", self.baseline),
        ];
        for (name, v) in named {
            if !v.is_finite() {
                return Err(Error::invalid(
                    format!("{source}: {name}"),
                    format!("must be finite, got {v}"),
                ));
            }
        }
        if !(self.fu > 0.0) || !(self.fv > 0.0) {
            return Err(Error::invalid(
                format!("{source}: fu"),
                format!(
                    "focal lengths must be > 0, got fu={} fv={}",
                    self.fu, self.fv
                ),
            ));
        }
        if !(self.baseline > 0.0) {
            return Err(Error::invalid(
                format!("{source}: baseline"),
                format!("must be > 0, got {}", self.baseline),
            ));
        }
        if self.velo_to_rect.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::invalid(
                format!("{source}: Tr_velo_to_cam"),
                "must be finite",
            ));
        }
        Ok(())
    }

    /// Camera-2 offset along x, `P2[0,3] / -fu` (m).
    pub fn bx(&self) -> f64 {
        self.p03 / -self.fu
    }

    /// Camera-2 offset along y, `P2[1,3] / -fv` (m).
    pub fn by(&self) -> f64 {
        self.p13 / -self.fv
    }

    /// Focal length times baseline (pixel-metres): depth = fb / disparity.
    pub fn fb(&self) -> f64 {
        self.fu * self.baseline
    }

    /// LiDAR point -> rectified camera point.
    #[inline]
    pub fn velo_to_rect(&self, p: [f64; 3]) -> [f64; 3] {
        apply(&self.velo_to_rect, p)
    }

    /// Rectified camera point -> LiDAR point.
    #[inline]
    pub fn rect_to_velo(&self, p: [f64; 3]) -> [f64; 3] {
        apply(&self.rect_to_velo, p)
    }

    /// Rectified camera point -> image (u, v), continuous pixel coordinates.
    /// `None` when the point is not in front of the camera.
    #[inline]
    pub fn rect_to_image(&self, p: [f64; 3]) -> Option<(f64, f64)> {
        let w = p[2] + self.p23;
        if !(w > 0.0) {
            return None;
        }
        let u = (self.fu * p[0] + self.cu * p[2] + self.p03) / w;
        let v = (self.fv * p[1] + self.cv * p[2] + self.p13) / w;
        Some((u, v))
    }

    /// Image pixel (u, v) with depth z -> rectified camera point: the exact
    /// inverse of [`Calibration::rect_to_image`].
    #[inline]
    pub fn image_to_rect(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        let w = z + self.p23;
        let x = (u * w - self.cu * z - self.p03) / self.fu;
        let y = (v * w - self.cv * z - self.p13) / self.fv;
        [x, y, z]
    }

    /// The same calibration for an image scaled by `s` (both axes).
    pub fn scaled(&self, s: f64) -> Calibration {
        Calibration {
            fu: self.fu * s,
            fv: self.fv * s,
            cu: self.cu * s,
            cv: self.cv * s,
            p03: self.p03 * s,
            p13: self.p13 * s,
            ..self.clone()
        }
    }
}

/// The 4x4 identity.
pub fn identity() -> Mat4 {
    let mut m = [[0.0; 4]; 4];
    for (i, row) in m.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    m
}

/// Matrix product `a * b`.
pub fn mul4(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut c = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            c[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// Applies an affine 4x4 transform to a point.
#[inline]
pub fn apply(m: &Mat4, p: [f64; 3]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for (i, o) in out.iter_mut().enumerate() {
        *o = m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3];
    }
    out
}

/// The determinant of the linear (top-left 3x3) part of `m`.
pub fn det3(m: &Mat4) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// A 3x4 row-major matrix (KITTI's `Tr`, poses) as the top of a 4x4
/// affine transform.
pub fn affine_3x4(m: &[f64; 12]) -> Mat4 {
    let mut out = identity();
    for i in 0..3 {
        for j in 0..4 {
            out[i][j] = m[4 * i + j];
        }
    }
    out
}

/// Sixteen row-major numbers as a 4x4 matrix; another count is refused
/// naming `field`.
pub fn row_major_4x4(field: &str, values: &[f64]) -> Result<Mat4> {
    if values.len() != 16 {
        return Err(Error::invalid(
            field,
            format!("expected 16 numbers (4x4 row-major), got {}", values.len()),
        ));
    }
    let mut m = [[0.0; 4]; 4];
    for (k, v) in values.iter().enumerate() {
        m[k / 4][k % 4] = *v;
    }
    Ok(m)
}

/// Inverse of an affine transform (last row 0 0 0 1) by the 3x3 adjugate;
/// `None` if the linear part is singular.
pub fn invert_affine(m: &Mat4) -> Option<Mat4> {
    let a = |i: usize, j: usize| m[i][j];
    let det = det3(m);
    if !det.is_finite() || det.abs() < 1e-12 {
        return None;
    }
    let mut inv = identity();
    inv[0][0] = (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1)) / det;
    inv[0][1] = (a(0, 2) * a(2, 1) - a(0, 1) * a(2, 2)) / det;
    inv[0][2] = (a(0, 1) * a(1, 2) - a(0, 2) * a(1, 1)) / det;
    inv[1][0] = (a(1, 2) * a(2, 0) - a(1, 0) * a(2, 2)) / det;
    inv[1][1] = (a(0, 0) * a(2, 2) - a(0, 2) * a(2, 0)) / det;
    inv[1][2] = (a(0, 2) * a(1, 0) - a(0, 0) * a(1, 2)) / det;
    inv[2][0] = (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0)) / det;
    inv[2][1] = (a(0, 1) * a(2, 0) - a(0, 0) * a(2, 1)) / det;
    inv[2][2] = (a(0, 0) * a(1, 1) - a(0, 1) * a(1, 0)) / det;
    for i in 0..3 {
        inv[i][3] = -(0..3).map(|k| inv[i][k] * m[k][3]).sum::<f64>();
    }
    Some(inv)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The KITTI object demo frame's calibration (000000.txt).
    pub(crate) fn object_calib() -> Calibration {
        let p2 = [
            721.5377,
            0.0,
            609.5593,
            44.85728,
            0.0,
            721.5377,
            172.854,
            0.2163791,
            0.0,
            0.0,
            1.0,
            0.002745884,
        ];
        let p3 = [
            721.5377,
            0.0,
            609.5593,
            -339.5242,
            0.0,
            721.5377,
            172.854,
            2.199936,
            0.0,
            0.0,
            1.0,
            0.002729905,
        ];
        let r0 = [
            0.9999239,
            0.00983776,
            -0.007445048,
            -0.009869795,
            0.9999421,
            -0.004278459,
            0.007402527,
            0.004351614,
            0.9999631,
        ];
        let tr = [
            0.007533745,
            -0.9999714,
            -0.000616602,
            -0.004069766,
            0.01480249,
            0.0007280733,
            -0.9998902,
            -0.07631618,
            0.9998621,
            0.00752379,
            0.01480755,
            -0.2717806,
        ];
        Calibration::from_matrices("test", &p2, &p3, &r0, &tr).expect("valid calibration")
    }

    #[test]
    fn derived_values() {
        let c = object_calib();
        assert!((c.baseline - 0.5327).abs() < 1e-3, "{}", c.baseline);
        assert!((c.bx() - (-0.06217)).abs() < 1e-4, "{}", c.bx());
        assert_eq!(c.fu, 721.5377);
    }

    #[test]
    fn structured_rejects_bad_values() {
        let mut s = StructuredCalibration {
            fu: 700.0,
            fv: 700.0,
            cu: 600.0,
            cv: 180.0,
            bx: 0.0,
            by: 0.0,
            baseline: 0.54,
            velo_to_rect: identity().iter().flatten().copied().collect(),
        };
        assert!(Calibration::from_structured(&s).is_ok());
        s.baseline = -1.0;
        let e = Calibration::from_structured(&s).unwrap_err().to_string();
        assert!(e.contains("baseline"), "{e}");
        s.baseline = 0.5;
        s.fu = f64::NAN;
        let e = Calibration::from_structured(&s).unwrap_err().to_string();
        assert!(e.contains("fu"), "{e}");
        // fu = 0 is the focal length's fault, not the derived bx's.
        s.fu = 0.0;
        let e = Calibration::from_structured(&s).unwrap_err().to_string();
        assert!(e.contains("fu") && !e.contains("bx"), "{e}");
        s.fu = 700.0;
        s.velo_to_rect.pop();
        let e = Calibration::from_structured(&s).unwrap_err().to_string();
        assert!(e.contains("velo_to_rect") && e.contains("16"), "{e}");
    }

    proptest! {
        #[test]
        fn image_rect_image_round_trip(u in -100.0f64..1400.0, v in -100.0f64..500.0, z in 0.5f64..120.0) {
            let c = object_calib();
            let p = c.image_to_rect(u, v, z);
            let (u2, v2) = c.rect_to_image(p).unwrap();
            prop_assert!((u - u2).abs() < 1e-9 && (v - v2).abs() < 1e-9);
            prop_assert!((p[2] - z).abs() < 1e-12);
        }

        #[test]
        fn lidar_rect_lidar_round_trip(x in -80.0f64..80.0, y in -80.0f64..80.0, z in -5.0f64..5.0) {
            let c = object_calib();
            let q = c.rect_to_velo(c.velo_to_rect([x, y, z]));
            prop_assert!((q[0] - x).abs() < 1e-9 && (q[1] - y).abs() < 1e-9 && (q[2] - z).abs() < 1e-9);
        }
    }
}
