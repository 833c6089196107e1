//! The in-process engine: four stages, each on its own thread, joined by
//! bounded channels of one frame, so the model works on frame n+1 while
//! GDC corrects frame n and the writer encodes frame n-1 (and the reader
//! decodes frame n+2):
//!
//! ```text
//! read -> [1] -> model -> [1] -> GDC -> [1] -> write (caller's thread)
//! ```
//!
//! Every stage is one thread taking frames in order, so frames leave in the
//! order they came and each frame's outputs depend on that frame alone:
//! the results are the same as [`Pipelining::Sequential`]'s, which runs the
//! four stages one frame at a time on the caller's thread. A failed frame
//! passes through the later stages as its failure, and is reported in
//! order. Memory is bounded by a few frames in flight (with the remote
//! engine, by its window of calls).

use std::sync::mpsc::sync_channel;

use super::correct::correct;
use super::estimate::estimate;
use super::failures::FrameFailure;
use super::inputs::{load, LidarSource};
use super::remote::Remote;
use super::sequence::SequenceSource;
use super::timings::FrameTimings;
use super::write::{write_frame, WriteSettings};
use crate::gdc::GdcOptions;
use crate::kitti::Dataset;
use crate::stereo::StereoBackend;

/// What runs the model stage.
pub enum ModelStage<'a> {
    /// One model session in this process.
    Local(&'a mut dyn StereoBackend),
    /// `plpp serve` instances ([`super::remote`]).
    Remote(&'a Remote),
}

/// Whether stages overlap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pipelining {
    Pipelined,
    Sequential,
}

/// What the stages need, besides the model.
pub(crate) struct Stages<'a> {
    pub dataset: &'a Dataset,
    /// An odometry sequence's calibration and sweeps (`None`: object layout).
    pub sequence: Option<&'a SequenceSource>,
    pub lidar: &'a LidarSource,
    pub gdc: &'a GdcOptions,
    /// Whether each frame gets a self-check.
    pub self_check: bool,
    pub write: &'a WriteSettings,
}

/// A frame's end: written (with its timings), or failed.
pub(crate) type FrameOutcome = Result<(String, FrameTimings), FrameFailure>;

/// Frames in flight between two stages (beyond the one each stage holds).
const CHANNEL_FRAMES: usize = 1;

/// Runs every frame of `ids` through the stages; `done` sees each frame's
/// end, in the order of `ids`, on the caller's thread.
pub(crate) fn run(
    ids: &[String],
    stage: ModelStage<'_>,
    st: &Stages<'_>,
    mode: Pipelining,
    mut done: impl FnMut(FrameOutcome),
) {
    let write = |c: super::correct::CorrectedFrame| -> FrameOutcome {
        let t = write_frame(&c, st.write)?;
        Ok((c.id, t))
    };
    if mode == Pipelining::Sequential {
        let mut stage = stage;
        for id in ids {
            let r = load(st.dataset, st.sequence, id, st.lidar)
                .and_then(|l| match &mut stage {
                    ModelStage::Local(model) => estimate(*model, l),
                    ModelStage::Remote(remote) => remote.estimate(l),
                })
                .and_then(|e| correct(e, st.gdc, st.self_check))
                .and_then(write);
            done(r);
        }
        return;
    }
    std::thread::scope(|scope| {
        let (to_model, from_reader) = sync_channel(CHANNEL_FRAMES);
        let (to_gdc, from_model) = sync_channel(CHANNEL_FRAMES);
        let (to_writer, from_gdc) = sync_channel(CHANNEL_FRAMES);
        // A send fails only when the next stage is gone (it panicked):
        // then this stage stops too, and the scope re-raises the panic.
        scope.spawn(move || {
            for id in ids {
                if to_model
                    .send(load(st.dataset, st.sequence, id, st.lidar))
                    .is_err()
                {
                    break;
                }
            }
        });
        scope.spawn(move || match stage {
            ModelStage::Local(model) => {
                for item in from_reader {
                    if to_gdc.send(item.and_then(|l| estimate(model, l))).is_err() {
                        break;
                    }
                }
            }
            ModelStage::Remote(remote) => remote.stage(from_reader, to_gdc),
        });
        scope.spawn(move || {
            for item in from_model {
                if to_writer
                    .send(item.and_then(|e| correct(e, st.gdc, st.self_check)))
                    .is_err()
                {
                    break;
                }
            }
        });
        for item in from_gdc {
            done(item.and_then(write));
        }
    });
}
