//! Step 1: per-point weights that reconstruct a point's depth from its
//! neighbours (eq. 10): minimise `||w||^2` subject to `sum w = 1` and
//! `sum w_j z_j = z_i`.
//!
//! The closed form `w = A^T (A A^T)^-1 b` with `A = [1 ... 1; z_1 ... z_k]`
//! is computed in centred form, which is the same solution with better
//! conditioning: with `m = mean z_j`, `d_j = z_j - m`, `S = sum d_j^2`,
//! `w_j = 1/k + d_j (z_i - m) / (S + eps)`. Rows sum to 1 exactly; the
//! depth is reproduced to a relative `eps / S`. When all neighbours share
//! one depth (`S = 0`, where the 2x2 system is singular and the published
//! code raises "Singular matrix"), the weights become uniform: finite, and
//! the best reconstruction that exists.

use rayon::prelude::*;

use super::graph::KnnGraph;

/// Weights aligned with the graph's slots (0 in unused slots).
pub(crate) fn reconstruction_weights(graph: &KnnGraph, depth: &[f64], eps: f64) -> Vec<f64> {
    let k = graph.k;
    let mut w = vec![0.0; graph.neighbours.len()];
    if k == 0 {
        return w;
    }
    w.par_chunks_mut(k)
        .enumerate()
        .with_min_len(1024)
        .for_each(|(i, row)| {
            let slots = &graph.neighbours[i * k..(i + 1) * k];
            let m = slots.iter().filter(|&&j| j != u32::MAX).count();
            if m == 0 {
                return;
            }
            let mean = slots
                .iter()
                .filter(|&&j| j != u32::MAX)
                .map(|&j| depth[j as usize])
                .sum::<f64>()
                / m as f64;
            let s: f64 = slots
                .iter()
                .filter(|&&j| j != u32::MAX)
                .map(|&j| (depth[j as usize] - mean).powi(2))
                .sum();
            let scale = (depth[i] - mean) / (s + eps);
            let scale = if scale.is_finite() { scale } else { 0.0 };
            for (wj, &j) in row.iter_mut().zip(slots) {
                if j != u32::MAX {
                    *wj = 1.0 / m as f64 + (depth[j as usize] - mean) * scale;
                }
            }
        });
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gdc::graph::knn_graph;
    use proptest::prelude::*;

    #[test]
    fn rows_sum_to_one_and_reproduce_depth() {
        // A tilted plane with spread in depth: well conditioned.
        let pts: Vec<[f32; 3]> = (0..400)
            .map(|i| {
                let (x, y) = ((i % 20) as f32 * 0.1, (i / 20) as f32 * 0.1);
                [x, y, 10.0 + 0.7 * x + 0.3 * y]
            })
            .collect();
        let depth: Vec<f64> = pts.iter().map(|p| p[2] as f64).collect();
        let g = knn_graph(&pts, 10);
        let w = reconstruction_weights(&g, &depth, 1e-12);
        for i in 0..pts.len() {
            let row = &w[i * 10..(i + 1) * 10];
            let sum: f64 = row.iter().sum();
            let rec: f64 = g.row(i).zip(row).map(|(j, wj)| wj * depth[j]).sum();
            assert!((sum - 1.0).abs() < 1e-12, "row {i} sums to {sum}");
            assert!(
                (rec - depth[i]).abs() / depth[i] < 1e-9,
                "row {i}: {rec} vs {}",
                depth[i]
            );
        }
    }

    #[test]
    fn equal_neighbour_depths_give_finite_uniform_weights() {
        let pts: Vec<[f32; 3]> = (0..30).map(|i| [i as f32 * 0.01, 0.0, 5.0]).collect();
        let mut depth = vec![5.0; 30];
        depth[7] = 5.5;
        let g = knn_graph(&pts, 10);
        let w = reconstruction_weights(&g, &depth, 1e-12);
        assert!(w.iter().all(|v| v.is_finite()));
        // Point 29's ten neighbours are points 19..=28, all at depth 5 like
        // itself: every reconstruction is exact, and the minimum-norm one
        // is uniform.
        assert!(g.row(29).all(|j| (19..=28).contains(&j)));
        let row = &w[29 * 10..30 * 10];
        assert!(row.iter().all(|&v| (v - 0.1).abs() < 1e-12), "{row:?}");
        // Point 0 sees the odd depth at point 7: weights still sum to 1.
        assert!(g.row(0).any(|j| j == 7));
        assert!((w[0..10].iter().sum::<f64>() - 1.0).abs() < 1e-9);
    }

    proptest! {
        #[test]
        fn never_nan_or_infinite(
            vals in proptest::collection::vec(prop_oneof![
                Just(0.0f64), Just(7.0), Just(1e-30), 0.5f64..80.0, Just(1e12)
            ], 12..60)
        ) {
            let pts: Vec<[f32; 3]> = vals.iter().enumerate().map(|(i, &z)| [i as f32, 0.0, z as f32]).collect();
            let g = knn_graph(&pts, 10);
            let w = reconstruction_weights(&g, &vals, 1e-12);
            prop_assert!(w.iter().all(|v| v.is_finite()));
            for i in 0..vals.len() {
                let s: f64 = w[i * 10..(i + 1) * 10].iter().sum();
                if vals.iter().all(|v| *v < 1e3) {
                    prop_assert!((s - 1.0).abs() < 1e-9 || g.row(i).count() == 0);
                }
            }
        }
    }
}
