//! A KITTI odometry sequence folder (`sequences/SS/`): `velodyne/NNNNNN.bin`,
//! `poses.txt` (per frame the 3x4 pose of camera 0 in the first frame's
//! camera-0 coordinates), `times.txt` (seconds) and `calib.txt` (`Tr`:
//! velodyne to rectified camera 0). The sweeps around a frame, moved into
//! its LiDAR coordinates by `inv(Tr) inv(T_i) T_j Tr` (SemanticKITTI's
//! chain), with lags `t_i - t_j`.

use std::path::{Path, PathBuf};

use crate::camera::{affine_3x4, invert_affine, mul4, Mat4};
use crate::error::{Error, Result};
use crate::kitti::{key_numbers, read_scan};
use crate::lidar::BeamFilter;
use crate::sweep::Sweep;

/// A sequence's poses, times and LiDAR-to-camera transform.
#[derive(Clone, Debug)]
pub struct Sequence {
    pub root: PathBuf,
    pub poses: Vec<Mat4>,
    pub times: Vec<f64>,
    /// Velodyne to rectified camera 0.
    pub tr: Mat4,
}

/// A pose line's twelve numbers as a 4x4 affine transform.
fn affine(source: &str, values: &[f64]) -> Result<Mat4> {
    let m: &[f64; 12] = values.try_into().map_err(|_| {
        Error::invalid(
            source,
            format!("{} numbers, expected 12 (a 3x4 matrix)", values.len()),
        )
    })?;
    Ok(affine_3x4(m))
}

fn numbers(source: &str, text: &str) -> Result<Vec<f64>> {
    text.split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| Error::invalid(source, format!("{t:?} is not a number")))
        })
        .collect()
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

impl Sequence {
    /// Reads `root`'s poses, times and calibration.
    pub fn open(root: &Path) -> Result<Sequence> {
        let src = |name: &str| root.join(name).display().to_string();
        let poses = read_text(&root.join("poses.txt"))?
            .lines()
            .filter(|l| !l.trim().is_empty())
            .enumerate()
            .map(|(i, l)| {
                let s = format!("{} line {}", src("poses.txt"), i + 1);
                affine(&s, &numbers(&s, l)?)
            })
            .collect::<Result<Vec<_>>>()?;
        let times = read_text(&root.join("times.txt"))?
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| numbers(&src("times.txt"), l).map(|v| v.first().copied().unwrap_or(0.0)))
            .collect::<Result<Vec<_>>>()?;
        if times.len() != poses.len() {
            return Err(Error::invalid(
                src("times.txt"),
                format!("{} times for {} poses", times.len(), poses.len()),
            ));
        }
        let calib = read_text(&root.join("calib.txt"))?;
        let tr = affine_3x4(&key_numbers::<12>(&src("calib.txt"), &calib, "Tr")?);
        Ok(Sequence {
            root: root.to_path_buf(),
            poses,
            times,
            tr,
        })
    }

    /// The transform moving sweep `j` into frame `i`'s LiDAR coordinates.
    pub fn transform(&self, i: usize, j: usize) -> Result<Mat4> {
        let pose = |k: usize| {
            self.poses.get(k).ok_or_else(|| {
                Error::invalid(
                    "frame",
                    format!("frame {k}: the sequence has {} poses", self.poses.len()),
                )
            })
        };
        let singular = || Error::invalid("poses", "a pose or Tr is singular");
        let ti_inv = invert_affine(pose(i)?).ok_or_else(singular)?;
        let tr_inv = invert_affine(&self.tr).ok_or_else(singular)?;
        let m = mul4(&tr_inv, &mul4(&ti_inv, &mul4(pose(j)?, &self.tr)));
        Ok(m)
    }

    /// The scan file of frame `j`.
    pub fn velodyne(&self, j: usize) -> PathBuf {
        self.root.join("velodyne").join(format!("{j:06}.bin"))
    }

    /// The sweeps within `window` frames of frame `i` (not `i` itself)
    /// that the sequence has, `beams` applied to each in its own frame.
    pub fn sweeps_around(
        &self,
        i: usize,
        window: usize,
        beams: Option<&BeamFilter>,
    ) -> Result<Vec<Sweep>> {
        self.sweeps_in(&self.root.join("velodyne"), i, window, beams)
    }

    /// [`Self::sweeps_around`] with the scans read from `dir/NNNNNN.bin`
    /// (a caller's own sparse scans of the sequence) instead of
    /// `velodyne/`.
    pub fn sweeps_in(
        &self,
        dir: &Path,
        i: usize,
        window: usize,
        beams: Option<&BeamFilter>,
    ) -> Result<Vec<Sweep>> {
        let lo = i.saturating_sub(window);
        let hi = (i + window).min(self.poses.len().saturating_sub(1));
        let mut out = Vec::new();
        for j in lo..=hi {
            let path = dir.join(format!("{j:06}.bin"));
            if j == i || !path.exists() {
                continue;
            }
            let scan = read_scan(&path)?;
            let scan = match beams {
                Some(b) => b.apply(&scan),
                None => scan,
            };
            let mut to_frame = self.transform(i, j)?;
            // The chain's last row is 0 0 0 1 up to rounding.
            to_frame[3] = [0.0, 0.0, 0.0, 1.0];
            out.push(Sweep {
                points: scan.points,
                to_frame,
                lag: self.times[i] - self.times[j],
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_sequence(dir: &Path) {
        let pose = |x: f64| format!("1 0 0 0 0 1 0 0 0 0 1 {x}\n");
        std::fs::write(dir.join("poses.txt"), pose(0.0) + &pose(1.0) + &pose(2.5)).unwrap();
        std::fs::write(dir.join("times.txt"), "0.0\n0.1\n0.2\n").unwrap();
        // Tr maps velodyne (x forward, y left, z up) to camera (x right,
        // y down, z forward).
        std::fs::write(
            dir.join("calib.txt"),
            "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n",
        )
        .unwrap();
        std::fs::create_dir_all(dir.join("velodyne")).unwrap();
        for j in 0..3 {
            let p: [f32; 4] = [10.0, 0.0, 0.0, 0.0];
            crate::kitti::write_scan(&dir.join("velodyne").join(format!("{j:06}.bin")), &[p])
                .unwrap();
        }
    }

    #[test]
    fn a_static_point_seen_from_an_earlier_pose_lands_where_it_is_now() {
        let dir = tempfile::tempdir().unwrap();
        write_sequence(dir.path());
        let s = Sequence::open(dir.path()).unwrap();
        // The car drives 1 m forward (camera z) per frame: a point 10 m
        // ahead at frame 0 is 9 m ahead at frame 1.
        let sweeps = s.sweeps_around(1, 1, None).unwrap();
        assert_eq!(sweeps.len(), 2);
        let past = &sweeps[0];
        assert!((past.lag - 0.1).abs() < 1e-12);
        past.validate(0).unwrap();
        let p = past.moved()[0];
        assert!((p[0] - 9.0).abs() < 1e-5 && p[1].abs() < 1e-5, "{p:?}");
        let future = &sweeps[1];
        assert!((future.lag + 0.1).abs() < 1e-12);
        let q = future.moved()[0];
        assert!((q[0] - 11.5).abs() < 1e-5, "{q:?}");
        // The frame itself is not among its sweeps; the window is clipped.
        assert_eq!(s.sweeps_around(0, 5, None).unwrap().len(), 2);
    }

    #[test]
    fn malformed_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        write_sequence(dir.path());
        std::fs::write(dir.path().join("times.txt"), "0.0\n").unwrap();
        let e = Sequence::open(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("times.txt") && e.contains("1 times for 3 poses"),
            "{e}"
        );
        write_sequence(dir.path());
        std::fs::write(dir.path().join("poses.txt"), "1 0 0\n").unwrap();
        let e = Sequence::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("poses.txt line 1"), "{e}");
    }
}
