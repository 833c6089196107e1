//! The evaluated pixels of one frame, kept so that the dataset summary is
//! exact: pooled medians need every error, not per-frame medians. The
//! evaluation protocol is `plpp eval-gdc`'s ([`crate::gdc::eval`]): the
//! reference is the full scan's depth, and a pixel is evaluated where the
//! full scan has a depth, there is no landmark, and the stereo depth is
//! positive.
//!
//! `stats/ID.samples.bin` holds, for each evaluated pixel in row-major
//! order, three little-endian float32 values: stereo depth, corrected depth,
//! full-scan depth (numpy: `np.fromfile(p, '<f4').reshape(-1, 3)`). The
//! pooled statistics add exactly the (prediction, reference) pairs, in the
//! same order and precision, that `eval-gdc` adds for the same maps, so the
//! two agree to the last bit.

use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::stats::{PairSink, RangeStats, StatsAccumulator};

/// The evaluated pixels of a frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Samples {
    /// `[stereo, corrected, reference]` per evaluated pixel.
    pub rows: Vec<[f32; 3]>,
}

impl Samples {
    /// The evaluated pixels of a frame: its model depth `stereo`, GDC's
    /// output `corrected` (the stereo map itself when GDC did not run), the
    /// landmarks `sparse` and the full scan's depth `full`, all one size.
    pub fn of(
        stereo: &DepthMap,
        corrected: &DepthMap,
        sparse: &DepthMap,
        full: &DepthMap,
    ) -> Result<Samples> {
        let size = (stereo.width, stereo.height);
        for (m, name) in [(corrected, "corrected"), (sparse, "sparse"), (full, "full")] {
            if (m.width, m.height) != size {
                return Err(Error::invalid(
                    name,
                    format!(
                        "{}x{} map, the stereo depth is {}x{}",
                        m.width, m.height, size.0, size.1
                    ),
                ));
            }
        }
        let rows = (0..stereo.data.len())
            .filter(|&i| crate::gdc::eval::evaluated(i, stereo, sparse, full))
            .map(|i| [stereo.data[i], corrected.data[i], full.data[i]])
            .collect();
        Ok(Samples { rows })
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Adds the pixels to the before and after accumulators.
    pub fn add_to<S: PairSink>(&self, before: &mut S, after: &mut S) {
        for r in &self.rows {
            before.add_pair(r[0], r[2]);
            after.add_pair(r[1], r[2]);
        }
    }

    /// This frame's own before/after statistics.
    pub fn stats(&self) -> (RangeStats, RangeStats) {
        let mut before = StatsAccumulator::with_default_edges();
        let mut after = StatsAccumulator::with_default_edges();
        self.add_to(&mut before, &mut after);
        (before.finish(), after.finish())
    }

    pub fn encode(&self) -> Vec<u8> {
        self.rows
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect()
    }

    /// Decodes the file format; `field` names the file in errors.
    pub fn decode(field: &str, bytes: &[u8]) -> Result<Samples> {
        if bytes.len() % 12 != 0 {
            return Err(Error::invalid(
                field,
                format!(
                    "{} bytes is not a multiple of 12 (3 float32 per pixel)",
                    bytes.len()
                ),
            ));
        }
        let f = |c: &[u8]| f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        let rows = bytes
            .chunks_exact(12)
            .map(|c| [f(&c[0..4]), f(&c[4..8]), f(&c[8..12])])
            .collect();
        Ok(Samples { rows })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mask_round_trip_and_stats() {
        let stereo = DepthMap::from_vec(2, 2, vec![5.0, 0.0, 12.0, 30.0]).unwrap();
        let full = DepthMap::from_vec(2, 2, vec![5.5, 8.0, 11.0, 0.0]).unwrap();
        let sparse = DepthMap::from_vec(2, 2, vec![0.0, 0.0, 11.0, 0.0]).unwrap();
        let s = Samples::of(&stereo, &stereo, &sparse, &full).unwrap();
        assert_eq!(s.rows, vec![[5.0, 5.0, 5.5]]);
        assert!(Samples::of(&stereo, &DepthMap::zeros(1, 1), &sparse, &full).is_err());
        let back = Samples::decode("s", &s.encode()).unwrap();
        assert_eq!(back, s);
        assert!(Samples::decode("s", &[0; 13]).is_err());
        let (b, a) = s.stats();
        assert_eq!(b.bins[0].median, Some(0.5));
        assert_eq!(a, b);
    }
}
