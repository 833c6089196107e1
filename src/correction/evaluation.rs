//! The evaluated pixels of one frame and their statistics. The protocol
//! (`../shared/reference/README.md`): the reference is the full scan's
//! depth, and a pixel is evaluated where the reference has a depth, there
//! is no landmark, and the stereo depth is positive ([`evaluated`]).
//!
//! [`Samples`] keeps a frame's evaluated pixels so that statistics pooled
//! over frames are exact: pooled medians need every error, not per-frame
//! medians. `plpp relabel` writes them to `stats/ID.samples.bin`, which holds, for each evaluated pixel in row-major
//! order, three little-endian float32 values: stereo depth, corrected depth,
//! full-scan depth (numpy: `np.fromfile(p, '<f4').reshape(-1, 3)`). The
//! pooled statistics add exactly the (prediction, reference) pairs, in the
//! same order and precision, that `eval-gdc` adds for the same maps, so the
//! two agree to the last bit.

use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::stats::{PairSink, RangeStats, StatsAccumulator};

/// Whether pixel `i` is evaluated: a reference depth, no landmark, a
/// positive stereo depth (all maps one size).
pub fn evaluated(i: usize, stereo: &DepthMap, landmarks: &DepthMap, reference: &DepthMap) -> bool {
    reference.data[i] > 0.0 && landmarks.data[i] == 0.0 && stereo.data[i] > 0.0
}

/// [`evaluated`] for every pixel; without landmarks (`None`: no LiDAR was
/// given) no pixel is a landmark.
pub fn evaluation_mask(
    stereo: &DepthMap,
    landmarks: Option<&DepthMap>,
    reference: &DepthMap,
) -> Vec<bool> {
    let n = stereo.data.len();
    match landmarks {
        Some(l) => (0..n).map(|i| evaluated(i, stereo, l, reference)).collect(),
        None => (0..n)
            .map(|i| reference.data[i] > 0.0 && stereo.data[i] > 0.0)
            .collect(),
    }
}

/// The evaluated pixels of a frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Samples {
    /// `[stereo, corrected, reference]` per evaluated pixel.
    pub rows: Vec<[f32; 3]>,
}

impl Samples {
    /// The evaluated pixels of a frame: its stereo depth, GDC's output
    /// `corrected` (the stereo map itself when GDC did not run), the
    /// landmarks (`None`: no LiDAR was given) and the reference depth, all
    /// one size.
    pub fn of(
        stereo: &DepthMap,
        corrected: &DepthMap,
        landmarks: Option<&DepthMap>,
        reference: &DepthMap,
    ) -> Result<Samples> {
        let size = (stereo.width, stereo.height);
        let maps = [
            Some((corrected, "corrected")),
            landmarks.map(|l| (l, "landmarks")),
            Some((reference, "reference")),
        ];
        for (m, name) in maps.into_iter().flatten() {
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
        let rows = evaluation_mask(stereo, landmarks, reference)
            .iter()
            .enumerate()
            .filter(|(_, &m)| m)
            .map(|(i, _)| [stereo.data[i], corrected.data[i], reference.data[i]])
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

    /// The stereo depths, corrected depths or reference depths, in pixel
    /// order (`column` 0, 1 or 2).
    pub fn column(&self, column: usize) -> Vec<f32> {
        self.rows.iter().map(|r| r[column]).collect()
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
        let rows = crate::records::decode_f32_records(field, bytes, "pixel")?;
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
        let s = Samples::of(&stereo, &stereo, Some(&sparse), &full).unwrap();
        assert_eq!(s.rows, vec![[5.0, 5.0, 5.5]]);
        assert!(Samples::of(&stereo, &DepthMap::zeros(1, 1), Some(&sparse), &full).is_err());
        // Without landmarks every pixel with both depths is evaluated.
        let all = Samples::of(&stereo, &stereo, None, &full).unwrap();
        assert_eq!(all.rows, vec![[5.0, 5.0, 5.5], [12.0, 12.0, 11.0]]);
        let back = Samples::decode("s", &s.encode()).unwrap();
        assert_eq!(back, s);
        assert!(Samples::decode("s", &[0; 13]).is_err());
        let (b, a) = s.stats();
        assert_eq!(b.bins[0].median, Some(0.5));
        assert_eq!(a, b);
    }
}
