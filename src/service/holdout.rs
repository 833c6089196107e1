//! Seeded hold-out of LiDAR pixels: a fraction of the sparse LiDAR is kept
//! out of GDC so the correction can be measured on points it never saw.
//!
//! Each pixel's fate is a hash of (seed, pixel index), not a draw from a
//! stream: the split does not depend on the order pixels are visited or on
//! how many other pixels have LiDAR, so one seed gives one split.

use crate::depth::DepthMap;

/// SplitMix64 finaliser: a well-mixed 64-bit hash.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Splits `lidar` into (landmarks for GDC, held-out pixels).
pub(crate) fn split(lidar: &DepthMap, fraction: f64, seed: u64) -> (DepthMap, DepthMap) {
    let mut keep = lidar.clone();
    let mut held = DepthMap::zeros(lidar.width, lidar.height);
    if fraction <= 0.0 {
        return (keep, held);
    }
    let threshold = (fraction * u64::MAX as f64) as u64;
    let salt = mix(seed);
    for (i, d) in lidar.data.iter().enumerate() {
        if *d > 0.0 && mix(salt ^ i as u64) < threshold {
            held.data[i] = *d;
            keep.data[i] = 0.0;
        }
    }
    (keep, held)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_seeded_disjoint_and_near_the_fraction() {
        let lidar =
            DepthMap::from_vec(100, 100, (0..10_000).map(|i| (i % 7) as f32).collect()).unwrap();
        let (keep, held) = split(&lidar, 0.25, 7);
        let (nk, nh) = (keep.count_valid(), held.count_valid());
        assert_eq!(nk + nh, lidar.count_valid());
        let frac = nh as f64 / lidar.count_valid() as f64;
        assert!((frac - 0.25).abs() < 0.03, "{frac}");
        for i in 0..lidar.data.len() {
            assert!(!(keep.data[i] > 0.0 && held.data[i] > 0.0));
        }
        assert_eq!(split(&lidar, 0.25, 7).1, held);
        assert_ne!(split(&lidar, 0.25, 8).1, held);
        assert_eq!(split(&lidar, 0.0, 7).0, lidar);
    }
}
