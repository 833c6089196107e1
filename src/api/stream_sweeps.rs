//! Multi-sweep for streams: an `EstimateStream` whose frames carry poses
//! keeps the last few frames' LiDAR points with their poses, and gives each
//! later frame those as sweeps, moved into its LiDAR frame by
//! `inv(pose_now) pose_then` with lag `t_now - t_then`. Causal (only
//! the past) and bounded: at most [`STREAM_SWEEPS`] scans and
//! [`STREAM_SWEEP_BYTES`] are held per stream (a scan is held after the
//! request's beam simulation), and a frame that carries sweeps of its own
//! keeps them.

use std::collections::VecDeque;

use super::proto as pb;
use crate::camera::{invert_affine, mul4, row_major_4x4, Mat4};
use crate::error::{Error, Result};
use crate::kitti::{decode_scan, encode_scan};
use crate::lidar::BeamFilter;
use crate::sweep::check_rigid;

/// Scans a stream keeps: the default window of past sweeps
/// (`correction::sweeps::SweepSettings`).
pub(crate) const STREAM_SWEEPS: usize = 9;

/// The most bytes of scans a stream keeps; the oldest go first.
pub(crate) const STREAM_SWEEP_BYTES: usize = 16 << 20;

struct Past {
    to_world: Mat4,
    time: f64,
    points: Vec<u8>,
}

/// One stream's recent scans.
#[derive(Default)]
pub(crate) struct StreamSweeps {
    history: VecDeque<Past>,
}

impl StreamSweeps {
    /// Gives `r` the stream's earlier scans as sweeps (when it has a pose,
    /// LiDAR points and no sweeps of its own), then remembers its scan. A
    /// bad pose is an error naming `pose`; the history is left as it was.
    pub(crate) fn attach(&mut self, r: &mut pb::EstimateRequest) -> Result<()> {
        let Some(pose) = &r.pose else {
            return Ok(());
        };
        let to_world = row_major_4x4("pose.lidar_to_world", &pose.lidar_to_world)?;
        check_rigid("pose.lidar_to_world", &to_world)?;
        if !pose.time.is_finite() {
            return Err(Error::invalid("pose.time", "must be finite"));
        }
        let Some(pb::lidar::Kind::Points(points)) = r.lidar.as_ref().and_then(|l| l.kind.as_ref())
        else {
            return Ok(());
        };
        if let Some(last) = self.history.back() {
            if pose.time <= last.time {
                return Err(Error::invalid(
                    "pose.time",
                    format!(
                        "{} is not after the stream's previous frame ({})",
                        pose.time, last.time
                    ),
                ));
            }
        }
        let from_world = invert_affine(&to_world)
            .ok_or_else(|| Error::invalid("pose.lidar_to_world", "singular"))?;
        if r.sweeps.is_empty() {
            r.sweeps = self
                .history
                .iter()
                .rev()
                .map(|p| {
                    let mut m = mul4(&from_world, &p.to_world);
                    m[3] = [0.0, 0.0, 0.0, 1.0];
                    pb::Sweep {
                        points: p.points.clone(),
                        transform: m.iter().flatten().copied().collect(),
                        time_lag: pose.time - p.time,
                    }
                })
                .collect();
        }
        let beams = r.options.as_ref().map_or(0, |o| o.simulate_beams);
        let kept = match beams {
            0 => points.clone(),
            n => {
                let filter = BeamFilter::preset(n)?;
                let scan = decode_scan("lidar", points)?;
                encode_scan(&filter.apply(&scan).points)
            }
        };
        self.history.push_back(Past {
            to_world,
            time: pose.time,
            points: kept,
        });
        while self.history.len() > STREAM_SWEEPS
            || self.history.iter().map(|p| p.points.len()).sum::<usize>() > STREAM_SWEEP_BYTES
        {
            self.history.pop_front();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(x: f64, time: f64) -> pb::EstimateRequest {
        let mut m = crate::camera::identity();
        m[0][3] = x;
        pb::EstimateRequest {
            lidar: Some(pb::Lidar {
                kind: Some(pb::lidar::Kind::Points(vec![0; 16])),
            }),
            pose: Some(pb::Pose {
                lidar_to_world: m.iter().flatten().copied().collect(),
                time,
            }),
            ..Default::default()
        }
    }

    #[test]
    fn later_frames_get_the_last_scans_moved_and_lagged() {
        let mut s = StreamSweeps::default();
        for k in 0..6 {
            let mut r = request(k as f64, 0.1 * k as f64);
            s.attach(&mut r).unwrap();
            assert_eq!(r.sweeps.len(), k.min(STREAM_SWEEPS), "frame {k}");
            if k > 0 {
                // The previous frame, 1 m behind: x - 1, lag 0.1 s.
                let t = &r.sweeps[0].transform;
                assert!((t[3] + 1.0).abs() < 1e-12, "{t:?}");
                assert!((r.sweeps[0].time_lag - 0.1).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn bad_poses_are_named_and_own_sweeps_kept() {
        let mut s = StreamSweeps::default();
        let mut bad = request(0.0, 0.0);
        bad.pose.as_mut().unwrap().lidar_to_world[0] = 2.0;
        let e = s.attach(&mut bad).unwrap_err().to_string();
        assert!(e.contains("pose.lidar_to_world"), "{e}");
        s.attach(&mut request(0.0, 1.0)).unwrap();
        let e = s.attach(&mut request(1.0, 0.5)).unwrap_err().to_string();
        assert!(e.contains("pose.time"), "{e}");
        let mut own = request(1.0, 2.0);
        own.sweeps.push(pb::Sweep::default());
        s.attach(&mut own).unwrap();
        assert_eq!(own.sweeps.len(), 1);
    }
}
