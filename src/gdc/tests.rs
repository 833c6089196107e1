//! GDC checks against independent computations: dense direct solves in
//! f64, the paper's toy property, a synthetic scene with known depth, and
//! determinism across thread counts.

use faer::linalg::solvers::Solve;
use faer::Mat;
use proptest::prelude::*;

use super::graph::{incoming, knn_graph};
use super::problem::{DiffusionSystem, FreeSet, PaperSystem};
use super::solve::{conjugate_gradient, CgSettings};
use super::test_rng;
use super::weights::reconstruction_weights;
use super::*;
use crate::camera::tests::object_calib;
use crate::camera::Calibration;
use crate::error::Error;

/// A small wavy surface with distinct depths and a few landmarks.
fn small_problem() -> (Vec<[f32; 3]>, Vec<f64>, Vec<Option<f64>>) {
    surface_problem(12, 10)
}

/// A wavy `nx x ny` surface with distinct depths and a few landmarks.
fn surface_problem(nx: usize, ny: usize) -> (Vec<[f32; 3]>, Vec<f64>, Vec<Option<f64>>) {
    let mut pts = Vec::new();
    let mut landmark = Vec::new();
    for i in 0..nx {
        for j in 0..ny {
            let x = i as f32 * 0.3;
            let y = j as f32 * 0.2;
            let z = 8.0 + 0.4 * x + 0.2 * (3.0 * y).sin();
            pts.push([x, y, z]);
            landmark.push(if j % 4 == 1 && i % 3 == 0 {
                Some(z as f64 + 0.3 + 0.05 * i as f64)
            } else {
                None
            });
        }
    }
    let depth = pts.iter().map(|p| p[2] as f64).collect();
    (pts, depth, landmark)
}

fn dense_solve(m: &Mat<f64>, b: &[f64]) -> Vec<f64> {
    let rhs = Mat::from_fn(b.len(), 1, |i, _| b[i]);
    let x = m.full_piv_lu().solve(&rhs);
    (0..b.len()).map(|i| x[(i, 0)]).collect()
}

fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt();
    let den: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
    num / den
}

#[test]
fn paper_cg_matches_dense_direct_solve() {
    let (pts, depth, landmark) = small_problem();
    let n = pts.len();
    let g = knn_graph(&pts, 10);
    let inc = incoming(&g, n);
    let w = reconstruction_weights(&g, &depth, 1e-12);
    let free = FreeSet::new(&landmark.iter().map(|l| l.is_none()).collect::<Vec<_>>());
    let fixed: Vec<f64> = (0..n).map(|i| landmark[i].unwrap_or(depth[i])).collect();
    let sys = PaperSystem {
        graph: &g,
        incoming: &inc,
        weights: &w,
        free: &free,
    };
    let b = sys.rhs(&fixed);
    let x0: Vec<f64> = free.nodes.iter().map(|&m| depth[m as usize]).collect();
    let out = conjugate_gradient(
        &|x: &[f64], y: &mut [f64]| sys.apply(x, y),
        &b,
        x0,
        None,
        &CgSettings {
            tolerance: 1e-14,
            max_iterations: 100_000,
        },
        &|| false,
    );

    // Independent: assemble A = I - W densely, M = A_U^T A_U, b = -A_U^T A_L g.
    let mut a = Mat::<f64>::zeros(n, n);
    for i in 0..n {
        a[(i, i)] += 1.0;
        for (slot, j) in g.neighbours[i * 10..(i + 1) * 10].iter().enumerate() {
            a[(i, *j as usize)] -= w[i * 10 + slot];
        }
    }
    let u: Vec<usize> = free.nodes.iter().map(|&m| m as usize).collect();
    let m = Mat::from_fn(u.len(), u.len(), |p, q| {
        (0..n).map(|r| a[(r, u[p])] * a[(r, u[q])]).sum()
    });
    let bd: Vec<f64> = u
        .iter()
        .map(|&p| {
            -(0..n)
                .map(|r| {
                    let af: f64 = (0..n)
                        .filter(|c| landmark[*c].is_some())
                        .map(|c| a[(r, c)] * fixed[c])
                        .sum();
                    a[(r, p)] * af
                })
                .sum::<f64>()
        })
        .collect();
    let direct = dense_solve(&m, &bd);
    // The true residual, computed here, not taken from the solver.
    let mut mx = vec![0.0; u.len()];
    sys.apply(&out.x, &mut mx);
    let true_res = rel_diff(&mx, &b);
    assert!(true_res < 1e-9, "true residual {true_res}");
    let d = rel_diff(&out.x, &direct);
    assert!(d <= 1e-8, "CG vs direct: {d}");
}

#[test]
fn diffusion_cg_matches_dense_direct_solve() {
    // 120 points: the preconditioner is one exact coarse solve; 1,500
    // points: it is an f32 V-cycle with smoothing levels, which CG must
    // converge through to the same f64 answer. Fixed landmarks and soft
    // data terms both.
    diffusion_against_direct(12, 10, 1);
    diffusion_against_direct(50, 30, 2);
}

fn diffusion_against_direct(nx: usize, ny: usize, min_levels: usize) {
    let (pts, depth, landmark) = surface_problem(nx, ny);
    let n = pts.len();
    let g = knn_graph(&pts, 10);
    let inc = incoming(&g, n);
    let free = FreeSet::new(&landmark.iter().map(|l| l.is_none()).collect::<Vec<_>>());
    let c_fixed: Vec<f64> = (0..n)
        .map(|i| landmark[i].map_or(0.0, |l| 1.0 / l - 1.0 / depth[i]))
        .collect();
    let lambda = 0.01;
    let extra = [(0u32, 57u32), (3, 90), (11, 12)];
    let mut sys = DiffusionSystem::new(&g, &inc, &extra, &free, lambda);
    let levels = super::multigrid::Multigrid::new(&sys.matrix).level_sizes();
    assert!(levels.len() >= min_levels, "{levels:?}");
    let mut b = sys.rhs(&c_fixed);
    // Soft data terms on a few unknowns (as soft landmarks add them).
    let soft: Vec<(usize, f64, f64)> = (0..free.nodes.len())
        .step_by(17)
        .map(|u| (u, 0.5 + 0.1 * (u % 5) as f64, 0.01 * (u % 3) as f64 - 0.01))
        .collect();
    for &(u, omega, target) in &soft {
        sys.add_data_term(&mut b, u, omega, target);
    }
    let mg = super::multigrid::Multigrid::new(&sys.matrix);
    let out = conjugate_gradient(
        &sys.matrix,
        &b,
        vec![0.0; b.len()],
        Some(&mg),
        &CgSettings {
            tolerance: 1e-14,
            max_iterations: 100_000,
        },
        &|| false,
    );
    // Independent: weighted adjacency from the directed edges, both ways.
    let mut adj = Mat::<f64>::zeros(n, n);
    for i in 0..n {
        for j in g.row(i) {
            adj[(i, j)] += 1.0;
            adj[(j, i)] += 1.0;
        }
    }
    for &(i, j) in &extra {
        adj[(i as usize, j as usize)] += 1.0;
        adj[(j as usize, i as usize)] += 1.0;
    }
    let deg: Vec<f64> = (0..n).map(|i| (0..n).map(|j| adj[(i, j)]).sum()).collect();
    let u: Vec<usize> = free.nodes.iter().map(|&m| m as usize).collect();
    let mut m = Mat::from_fn(u.len(), u.len(), |p, q| {
        let (i, j) = (u[p], u[q]);
        if i == j {
            deg[i] * (1.0 + lambda) - adj[(i, i)]
        } else {
            -adj[(i, j)]
        }
    });
    let mut bd: Vec<f64> = u
        .iter()
        .map(|&i| (0..n).map(|j| adj[(i, j)] * c_fixed[j]).sum())
        .collect();
    for &(p, omega, target) in &soft {
        m[(p, p)] += omega;
        bd[p] += omega * target;
    }
    let direct = dense_solve(&m, &bd);
    let d = rel_diff(&out.x, &direct);
    assert!(d <= 1e-8, "CG vs direct ({n} points): {d}");
    let mut mx = vec![0.0; b.len()];
    sys.apply(&out.x, &mut mx);
    assert!(rel_diff(&mx, &b) < 1e-12, "true residual");
}

/// A ground plane and a box seen by camera `c` (`plpp::synthetic`), with
/// the stereo depth biased by a constant disparity offset.
fn synthetic_scene(c: &Calibration, w: usize, h: usize) -> (DepthMap, DepthMap, DepthMap) {
    let truth = crate::synthetic::plane_and_box_depth(c, w, h);
    let stereo = crate::synthetic::disparity_biased(&truth, c.fb(), 0.4);
    // Landmarks: every 7th row, every 2nd column, like LiDAR beams.
    let mut lidar = DepthMap::zeros(w, h);
    for v in (0..h).step_by(7) {
        for u in (0..w).step_by(2) {
            lidar.data[v * w + u] = truth.data[v * w + u];
        }
    }
    (truth, stereo, lidar)
}

fn mean_abs_error(a: &DepthMap, truth: &DepthMap, skip: &DepthMap) -> f64 {
    let mut s = 0.0;
    let mut n = 0;
    for i in 0..a.data.len() {
        // Inside the region GDC works in (1 < z < 80), away from its edge.
        if truth.data[i] > 1.5 && truth.data[i] < 75.0 && skip.data[i] == 0.0 && a.data[i] > 0.0 {
            s += (a.data[i] - truth.data[i]).abs() as f64;
            n += 1;
        }
    }
    s / n as f64
}

#[test]
fn both_modes_correct_a_disparity_bias() {
    let c = object_calib();
    let (truth, stereo, lidar) = synthetic_scene(&c, 1242, 375);
    let opts_for = |mode| GdcOptions {
        mode,
        band: None,
        gate: 10.0,
        ..GdcOptions::default()
    };
    let before = mean_abs_error(&stereo, &truth, &lidar);
    for mode in [Mode::Diffuse, Mode::Paper] {
        let out = correct(&stereo, &c, &lidar, &opts_for(mode)).unwrap();
        let after = mean_abs_error(&out.depth, &truth, &lidar);
        let d = &out.diagnostics;
        assert!(d.landmarks_used > 1000, "{d:?}");
        match mode {
            // Not all of it: the decay term and the default 1e-2 tolerance
            // leave a little of the bias far from the beams.
            Mode::Diffuse => assert!(after < 0.15 * before, "diffuse: {before} -> {after} {d:?}"),
            // The paper's k-NN graph on a noise-free surface links points
            // within image rows only, so rows without a beam keep their bias
            // (measured 0.44 -> 0.33 m); it must still help.
            Mode::Paper => assert!(after < 0.85 * before, "paper: {before} -> {after}"),
        }
    }
}

/// Mean absolute error over pixels with `lo <= truth < hi` and no LiDAR.
fn band_error(a: &DepthMap, truth: &DepthMap, lidar: &DepthMap, lo: f32, hi: f32) -> f64 {
    let mut s = 0.0;
    let mut n = 0;
    for i in 0..a.data.len() {
        let t = truth.data[i];
        if t >= lo && t < hi && lidar.data[i] == 0.0 && a.data[i] > 0.0 {
            s += (a.data[i] - t).abs() as f64;
            n += 1;
        }
    }
    assert!(n > 100, "{n} pixels in {lo}..{hi} m");
    s / n as f64
}

#[test]
fn soft_landmarks_leave_good_near_stereo_alone_and_still_correct_far() {
    let c = object_calib();
    let (w, h) = (1242, 375);
    let truth = crate::synthetic::plane_and_box_depth(&c, w, h);
    // LiDAR with range noise, uniform +-0.1 m (sd 5.8 cm), on beam-like rows.
    let mut rng = test_rng::Lcg::new(7);
    let mut lidar = DepthMap::zeros(w, h);
    for v in (0..h).step_by(7) {
        for u in (0..w).step_by(2) {
            let t = truth.data[v * w + u];
            if t > 0.0 {
                lidar.data[v * w + u] = t + 0.2 * (rng.f32() - 0.5);
            }
        }
    }
    let hard = GdcOptions {
        band: None,
        gate: 10.0,
        lidar_noise: None,
        ..GdcOptions::default()
    };
    let soft = GdcOptions {
        lidar_noise: Some(0.058),
        disparity_noise: 0.3,
        ..hard.clone()
    };
    let run = |stereo: &DepthMap, o: &GdcOptions| correct(stereo, &c, &lidar, o).unwrap().depth;
    // Exact stereo: hard landmarks import the LiDAR's noise near the
    // camera, where stereo is the better measurement; soft ones mostly not.
    let exact = truth.clone();
    let near_hard = band_error(&run(&exact, &hard), &truth, &lidar, 2.0, 10.0);
    let near_soft = band_error(&run(&exact, &soft), &truth, &lidar, 2.0, 10.0);
    assert!(
        near_soft < 0.6 * near_hard,
        "near error with exact stereo: hard {near_hard}, soft {near_soft}"
    );
    // A disparity bias: far away the LiDAR is the better measurement and
    // soft landmarks correct as hard ones do.
    let biased = crate::synthetic::disparity_biased(&truth, c.fb(), 0.4);
    let far_before = band_error(&biased, &truth, &lidar, 20.0, 60.0);
    let far_hard = band_error(&run(&biased, &hard), &truth, &lidar, 20.0, 60.0);
    let far_soft = band_error(&run(&biased, &soft), &truth, &lidar, 20.0, 60.0);
    assert!(
        far_soft < 0.3 * far_before && far_soft < 1.2 * far_hard,
        "far error with biased stereo: before {far_before}, hard {far_hard}, soft {far_soft}"
    );
}

#[test]
fn landmark_pixels_take_lidar_depth_and_outside_pixels_keep_stereo() {
    let c = object_calib().scaled(300.0 / 1242.0);
    let (_, stereo, lidar) = synthetic_scene(&c, 300, 90);
    let opts = GdcOptions {
        band: None,
        gate: 10.0,
        ..GdcOptions::default()
    };
    let out = correct(&stereo, &c, &lidar, &opts).unwrap();
    let mut landmarks_checked = 0;
    for i in 0..stereo.data.len() {
        let z = stereo.data[i];
        let kept = z > 1.0 && z < 80.0;
        if lidar.data[i] > 0.0 && kept && (z - lidar.data[i]).abs() < 10.0 {
            let (u, v) = ((i % 300) as f64, (i / 300) as f64);
            let p = c.image_to_rect(u, v, z as f64);
            if p[1] >= -1.0 && p[1] < 2.5 && p[0] >= -40.0 && p[0] < 40.0 {
                assert_eq!(out.depth.data[i], lidar.data[i]);
                landmarks_checked += 1;
            }
        }
        if z >= 80.0 || z == 0.0 {
            assert_eq!(out.depth.data[i].to_bits(), z.to_bits());
        }
    }
    assert!(landmarks_checked > 100);
}

#[test]
fn paper_mode_moves_a_component_with_its_single_landmark() {
    // The paper's toy: a fronto-parallel patch (constant depth) with one
    // landmark; moving the landmark by delta moves every point by delta.
    let (w, h) = (40, 30);
    let c = object_calib();
    let stereo = DepthMap::from_vec(w, h, vec![10.0; w * h]).unwrap();
    let mut lidar = DepthMap::zeros(w, h);
    let opts = GdcOptions {
        mode: Mode::Paper,
        band: None,
        region: Region {
            z: [1.0, 80.0],
            x: [-1e3, 1e3],
            y: [-1e3, 1e3],
        },
        paper_tolerance: 1e-12,
        max_iterations: 100_000,
        ..GdcOptions::default()
    };
    lidar.data[15 * w + 20] = 10.5;
    let a = correct(&stereo, &c, &lidar, &opts).unwrap();
    lidar.data[15 * w + 20] = 10.8;
    let b = correct(&stereo, &c, &lidar, &opts).unwrap();
    assert_eq!(a.diagnostics.components, 1);
    for i in 0..w * h {
        let moved = (b.depth.data[i] - a.depth.data[i]) as f64;
        assert!((moved - 0.3).abs() < 1e-4, "pixel {i} moved {moved}");
    }
}

#[test]
fn bit_identical_for_any_thread_count_and_voxels_carry_corrections() {
    let c = object_calib().scaled(0.5);
    let (truth, stereo, lidar) = synthetic_scene(&c, 621, 188);
    for voxel in [None, Some(0.1)] {
        let mut results = Vec::new();
        for threads in [1, 2, 3] {
            let opts = GdcOptions {
                band: None,
                gate: 10.0,
                voxel,
                ..GdcOptions::default()
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            results.push(pool.install(|| correct(&stereo, &c, &lidar, &opts).unwrap()));
        }
        for r in &results[1..] {
            assert!(r
                .depth
                .data
                .iter()
                .zip(&results[0].depth.data)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
        }
        let d = &results[0].diagnostics;
        if voxel.is_some() {
            assert!(d.points < d.kept_pixels, "{d:?}");
        }
        let before = mean_abs_error(&stereo, &truth, &lidar);
        let after = mean_abs_error(&results[0].depth, &truth, &lidar);
        // Measured at half resolution: 0.91 -> 0.29 m without voxels.
        assert!(after < 0.4 * before, "voxel {voxel:?}: {before} -> {after}");
    }
}

#[test]
fn rejects_bad_options_and_sizes() {
    let d = DepthMap::zeros(10, 10);
    let c = object_calib();
    let e = correct(&d, &c, &DepthMap::zeros(9, 10), &GdcOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("lidar") && e.contains("9x10"), "{e}");
    for (opts, field) in [
        (
            GdcOptions {
                k: 0,
                ..Default::default()
            },
            "gdc.k",
        ),
        (
            GdcOptions {
                band: Some([3.0, 1.0]),
                ..Default::default()
            },
            "gdc.band",
        ),
        (
            GdcOptions {
                voxel: Some(-1.0),
                ..Default::default()
            },
            "gdc.voxel",
        ),
        (
            GdcOptions {
                gate: f64::NAN,
                ..Default::default()
            },
            "gdc.gate",
        ),
        (
            GdcOptions {
                tolerance: 0.0,
                ..Default::default()
            },
            "gdc.tolerance",
        ),
        // Work bounds: a tolerance no residual reaches, endless iterations,
        // voxels that keep every point, a region past any sensor.
        (
            GdcOptions {
                paper_tolerance: 1e-300,
                ..Default::default()
            },
            "gdc.paper_tolerance",
        ),
        (
            GdcOptions {
                max_iterations: 1_000_000,
                ..Default::default()
            },
            "gdc.max_iterations",
        ),
        (
            GdcOptions {
                voxel: Some(1e-6),
                ..Default::default()
            },
            "gdc.voxel",
        ),
        (
            GdcOptions {
                region: Region {
                    z: [1.0, 1e9],
                    ..Default::default()
                },
                ..Default::default()
            },
            "gdc.region.z",
        ),
        (
            GdcOptions {
                lidar_noise: Some(0.0),
                ..Default::default()
            },
            "gdc.lidar_noise",
        ),
        (
            GdcOptions {
                column_carry: Some(crate::correction::column_carry::ColumnCarry {
                    rows: 0,
                    ..Default::default()
                }),
                ..Default::default()
            },
            "gdc.column_carry",
        ),
    ] {
        let e = correct(&d, &c, &d, &opts).unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
    let out = correct(&d, &c, &d, &GdcOptions::default()).unwrap();
    assert_eq!(out.diagnostics.points, 0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn any_depth_map_gives_finite_positive_output(
        cells in proptest::collection::vec(prop_oneof![
            Just(0.0f32), Just(f32::NAN), Just(f32::INFINITY), Just(-3.0), Just(12.0), 2.0f32..70.0
        ], 48),
        lidar_cells in proptest::collection::vec(prop_oneof![Just(0.0f32), 2.0f32..70.0, Just(f32::NAN)], 48),
        mode in prop_oneof![Just(Mode::Diffuse), Just(Mode::Paper)],
    ) {
        // 48 cells upsampled to 96x64 patches: constant patches, holes, junk.
        let (w, h) = (96, 64);
        let data: Vec<f32> = (0..w * h).map(|i| cells[((i / w) / 11) * 8 + (i % w) / 12]).collect();
        let ldata: Vec<f32> = (0..w * h).map(|i| if i % 5 == 0 { lidar_cells[(i * 7) % 48] } else { 0.0 }).collect();
        let depth = DepthMap::from_vec(w, h, data).unwrap();
        let lidar = DepthMap::from_vec(w, h, ldata).unwrap();
        let c = object_calib().scaled(0.1);
        let opts = GdcOptions { mode, band: None, region: Region { z: [1.0, 80.0], x: [-1e3, 1e3], y: [-1e3, 1e3] }, ..Default::default() };
        let out = correct(&depth, &c, &lidar, &opts).unwrap();
        for (a, b) in out.depth.data.iter().zip(&depth.data) {
            if DepthMap::valid(*b) {
                prop_assert!(a.is_finite() && *a > 0.0, "{b} -> {a}");
            }
        }
        prop_assert!(out.diagnostics.true_relative_residual.is_finite());
    }
}

#[test]
fn a_stop_request_ends_the_correction_between_stages_or_within_cg() {
    let c = object_calib().scaled(0.5);
    let (_, stereo, lidar) = synthetic_scene(&c, 621, 188);
    let opts = GdcOptions {
        band: None,
        gate: 10.0,
        ..GdcOptions::paper()
    };
    // Stop at once: refused after the first stage.
    let e = correct_until(&stereo, &c, &lidar, &opts, &|| true).unwrap_err();
    assert!(matches!(e, Error::DeadlineExceeded(_)), "{e}");
    // Stop after a few polls: inside CG (polled once an iteration), so the
    // correction ends well before its iteration limit.
    let polls = std::sync::atomic::AtomicUsize::new(0);
    let slow = GdcOptions {
        paper_tolerance: 1e-12,
        max_iterations: 100_000,
        ..opts.clone()
    };
    let t0 = std::time::Instant::now();
    let e = correct_until(&stereo, &c, &lidar, &slow, &|| {
        polls.fetch_add(1, std::sync::atomic::Ordering::Relaxed) >= 10
    })
    .unwrap_err();
    assert!(matches!(e, Error::DeadlineExceeded(_)), "{e}");
    let n = polls.load(std::sync::atomic::Ordering::Relaxed);
    assert!((11..20).contains(&n), "polled {n} times");
    assert!(t0.elapsed() < std::time::Duration::from_secs(10));
    // Never stopping gives the same answer as `correct`.
    let a = correct(&stereo, &c, &lidar, &opts).unwrap();
    let b = correct_until(&stereo, &c, &lidar, &opts, &|| false).unwrap();
    assert_eq!(a.depth, b.depth);
}
