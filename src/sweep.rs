//! Other LiDAR sweeps of the frame's own sensor, with the vehicle's motion
//! between them: each sweep's points in its own LiDAR coordinates, one
//! rigid transform into the frame's LiDAR coordinates, and a time lag (the
//! conventions of nuScenes and OpenPCDet: `lag = t_frame - t_sweep`,
//! positive for past sweeps, negative for future ones).
//!
//! The transform is f64 and relative to the frame: global coordinates in
//! f32 would lose centimetres.

use crate::camera::{apply, det3, Mat4};
use crate::error::{Error, Result};

/// The most sweeps one frame may carry.
pub(crate) const MAX_SWEEPS: usize = 32;

/// How far `RᵀR` may be from the identity, elementwise, for a transform
/// to count as rigid.
pub(crate) const RIGID_TOLERANCE: f64 = 1e-3;

/// One other sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct Sweep {
    /// x, y, z (m) and reflectance, in the sweep's own LiDAR frame.
    pub points: Vec<[f32; 4]>,
    /// Row-major rigid transform from the sweep's LiDAR frame into the
    /// frame's (last row `0 0 0 1`).
    pub to_frame: Mat4,
    /// `t_frame - t_sweep` (s): positive in the past, negative in the
    /// future.
    pub lag: f64,
}

impl Sweep {
    /// Refuses a transform that is not finite or not rigid (`RᵀR = I`
    /// within [`RIGID_TOLERANCE`], `det R = +1`, last row `0 0 0 1`), a
    /// lag that is not finite, and a non-finite point, naming
    /// `sweeps[index]`.
    pub fn validate(&self, index: usize) -> Result<()> {
        let field = |part: &str| format!("sweeps[{index}].{part}");
        check_rigid(&field("transform"), &self.to_frame)?;
        if !self.lag.is_finite() {
            return Err(Error::invalid(field("time_lag"), "must be finite"));
        }
        if let Some(i) = self
            .points
            .iter()
            .position(|p| p.iter().any(|v| !v.is_finite()))
        {
            return Err(Error::invalid(
                field("points"),
                format!("point {i} has a non-finite coordinate"),
            ));
        }
        Ok(())
    }

    /// The points moved into the frame's LiDAR coordinates (reflectance
    /// kept), in their order.
    pub fn moved(&self) -> Vec<[f32; 4]> {
        self.points
            .iter()
            .map(|p| {
                let q = apply(
                    &self.to_frame,
                    [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])],
                );
                [q[0] as f32, q[1] as f32, q[2] as f32, p[3]]
            })
            .collect()
    }
}

/// Refuses a transform that is not finite, not affine or not rigid
/// (`RᵀR = I` within [`RIGID_TOLERANCE`], `det R = +1`), naming `field`.
pub(crate) fn check_rigid(field: &str, m: &Mat4) -> Result<()> {
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err(Error::invalid(field, "every element must be finite"));
    }
    if m[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(Error::invalid(
            field,
            format!("last row is {:?}, not [0, 0, 0, 1]", m[3]),
        ));
    }
    let worst = rigidity_error(m);
    if worst > RIGID_TOLERANCE {
        return Err(Error::invalid(
            field,
            format!("not a rotation: R^T R differs from I by {worst:.2e} (at most {RIGID_TOLERANCE:.0e})"),
        ));
    }
    let det = det3(m);
    if det <= 0.0 {
        return Err(Error::invalid(
            field,
            format!("det R is {det:.3}: a reflection, not a rotation"),
        ));
    }
    Ok(())
}

/// Validates every sweep and their count.
pub(crate) fn validate_all(sweeps: &[Sweep]) -> Result<()> {
    if sweeps.len() > MAX_SWEEPS {
        return Err(Error::invalid(
            "sweeps",
            format!("{} sweeps, at most {MAX_SWEEPS}", sweeps.len()),
        ));
    }
    sweeps
        .iter()
        .enumerate()
        .try_for_each(|(i, s)| s.validate(i))
}

/// `max |RᵀR - I|` over the elements of the 3x3 linear part.
fn rigidity_error(m: &Mat4) -> f64 {
    let mut worst = 0.0f64;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| m[k][i] * m[k][j]).sum();
            let target = if i == j { 1.0 } else { 0.0 };
            worst = worst.max((dot - target).abs());
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::identity;

    fn sweep(to_frame: Mat4) -> Sweep {
        Sweep {
            points: vec![[10.0, 1.0, -1.0, 0.5]],
            to_frame,
            lag: 0.1,
        }
    }

    fn rotation_z(deg: f64, t: [f64; 3]) -> Mat4 {
        let (s, c) = deg.to_radians().sin_cos();
        [
            [c, -s, 0.0, t[0]],
            [s, c, 0.0, t[1]],
            [0.0, 0.0, 1.0, t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    #[test]
    fn a_rigid_transform_moves_points_exactly() {
        let s = sweep(rotation_z(90.0, [1.0, 2.0, 3.0]));
        s.validate(0).unwrap();
        let p = s.moved()[0];
        // (10, 1, -1) rotated 90 degrees about z is (-1, 10, -1).
        for (got, want) in p.iter().zip([0.0, 12.0, 2.0, 0.5]) {
            assert!((got - want).abs() < 1e-5, "{p:?}");
        }
    }

    #[test]
    fn bad_transforms_are_refused_naming_the_sweep() {
        let field_of = |m: Mat4, index: usize| match sweep(m).validate(index) {
            Err(Error::Invalid { field, reason }) => (field, reason),
            other => panic!("{other:?}"),
        };
        let mut nan = identity();
        nan[0][3] = f64::NAN;
        assert_eq!(field_of(nan, 3).0, "sweeps[3].transform");
        let mut scaled = identity();
        scaled[0][0] = 1.01;
        assert!(field_of(scaled, 0).1.contains("not a rotation"));
        let mut mirror = identity();
        mirror[2][2] = -1.0;
        assert!(field_of(mirror, 1).1.contains("reflection"));
        let mut projective = identity();
        projective[3][0] = 0.5;
        assert!(field_of(projective, 2).1.contains("last row"));
        // Within the tolerance is rigid (a pose rounded to 6 digits).
        let mut rounded = rotation_z(30.0, [0.0; 3]);
        rounded[0][0] += 4e-4;
        sweep(rounded).validate(0).unwrap();
    }

    #[test]
    fn lags_points_and_counts_are_checked() {
        let mut s = sweep(identity());
        s.lag = f64::INFINITY;
        assert!(
            matches!(s.validate(0), Err(Error::Invalid { field, .. }) if field == "sweeps[0].time_lag")
        );
        let mut s = sweep(identity());
        s.points.push([1.0, f32::NAN, 0.0, 0.0]);
        assert!(
            matches!(s.validate(5), Err(Error::Invalid { field, reason }) if field == "sweeps[5].points" && reason.contains("point 1"))
        );
        let many = vec![sweep(identity()); MAX_SWEEPS + 1];
        assert!(
            matches!(validate_all(&many), Err(Error::Invalid { field, .. }) if field == "sweeps")
        );
        validate_all(&many[..MAX_SWEEPS]).unwrap();
    }
}
