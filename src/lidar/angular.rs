//! 64-line sparsification of pseudo-LiDAR clouds for point-based detectors
//! (PointRCNN trains on 64-beam-like clouds): an angular map of 64 rows of
//! 0.4 degrees from +2 degrees down by `width` columns over the camera's 90
//! degree field of view, one point per cell.

use crate::error::{Error, Result};

/// Keeps one point per angular cell: the one nearest the sensor, like the
/// first return of a real beam (and deterministic, unlike "last written").
/// Points are LiDAR-frame `[x, y, z, r]`; returns the indices kept, in
/// input order.
pub fn sparsify_64_lines(points: &[[f32; 4]], width: usize) -> Result<Vec<usize>> {
    if width == 0 || width > 8192 {
        return Err(Error::invalid(
            "sparsify_width",
            format!("{width}: must be in 1..=8192 (512 or 1024 usual)"),
        ));
    }
    const ROWS: usize = 64;
    let mut best: Vec<(f32, usize)> = vec![(f32::INFINITY, usize::MAX); ROWS * width];
    for (i, p) in points.iter().enumerate() {
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        let planar = (x * x + y * y).sqrt();
        let theta = z.atan2(planar).to_degrees();
        let phi = y.atan2(x).to_degrees();
        let row = ((2.0 - theta) / 0.4).floor();
        let col = ((phi + 45.0) / 90.0 * width as f64).floor();
        if !(0.0..ROWS as f64).contains(&row) || !(0.0..width as f64).contains(&col) {
            continue;
        }
        let cell = row as usize * width + col as usize;
        let range = (planar * planar + z * z) as f32;
        if range < best[cell].0 {
            best[cell] = (range, i);
        }
    }
    let mut kept: Vec<usize> = best
        .into_iter()
        .filter(|c| c.1 != usize::MAX)
        .map(|c| c.1)
        .collect();
    kept.sort_unstable();
    Ok(kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_point_per_cell_nearest_kept() {
        let pts = vec![
            [10.0, 0.0, 0.0, 0.0],
            [20.0, 0.0, 0.0, 0.0],  // same cell, farther
            [10.0, 0.0, -1.0, 0.0], // about -5.7 degrees: another row
            [10.0, 20.0, 0.0, 0.0], // 63 degrees azimuth: outside the FOV
            [10.0, 0.0, 1.0, 0.0],  // +5.7 degrees: above the top row
        ];
        let kept = sparsify_64_lines(&pts, 512).unwrap();
        assert_eq!(kept, vec![0, 2]);
        assert!(sparsify_64_lines(&pts, 0).is_err());
    }
}
