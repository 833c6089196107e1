//! Foundation checks on the real KITTI frames in `../shared/kitti`.

mod support;

use plpp::depth::DepthMap;
use plpp::kitti::{read_object_calib, read_scan, Dataset};
use plpp::lidar::{elevation_deg, project_to_depth, BeamFilter, ProjectionOptions};
use plpp::rgb::RgbImage;
use plpp::stats::{range_stats, DEFAULT_EDGES};

fn frames(test: &str) -> Option<Vec<plpp::kitti::FramePaths>> {
    let root = support::kitti(test)?;
    let mut out = Vec::new();
    for sub in ["object", "odometry"] {
        let ds = Dataset::new(root.join(sub));
        for id in ds.frame_ids().ok()? {
            out.push(ds.frame(&id));
        }
    }
    Some(out)
}

#[test]
fn calibrations_parse_with_the_documented_baselines() {
    let Some(frames) = frames("calibrations_parse_with_the_documented_baselines") else {
        return;
    };
    assert_eq!(frames.len(), 41);
    for f in &frames {
        let c = read_object_calib(&f.calib).unwrap();
        let ok = [0.532, 0.538, 0.537]
            .iter()
            .any(|b| (c.baseline - b).abs() < 1e-3);
        assert!(ok, "{}: baseline {}", f.id, c.baseline);
        assert!(
            [718.9, 707.1, 721.5]
                .iter()
                .any(|fu| (c.fu - fu).abs() < 0.1),
            "{}",
            c.fu
        );
    }
}

#[test]
fn four_beam_scan_has_points_in_exactly_four_bands() {
    let Some(frames) = frames("four_beam_scan_has_points_in_exactly_four_bands") else {
        return;
    };
    for f in frames.iter().step_by(4) {
        let scan = read_scan(&f.velodyne).unwrap();
        for (filter, bands) in [(BeamFilter::four_beam(), 4), (BeamFilter::two_beam(), 2)] {
            let sparse = filter.apply(&scan);
            let mut occupied = std::collections::BTreeSet::new();
            for p in &sparse.points {
                // 0.4-degree bins from -24.8 degrees: each kept band is one bin.
                occupied.insert(((elevation_deg(p) + 24.8) / 0.4).floor() as i64);
            }
            assert_eq!(occupied.len(), bands, "{}: bins {occupied:?}", f.id);
            assert!(sparse.points.len() * 10 < scan.points.len(), "{}", f.id);
        }
    }
}

/// Grey value of pixel (u, v).
fn grey(img: &RgbImage, u: usize, v: usize) -> f32 {
    let p = img.pixel(u, v);
    0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32
}

#[test]
fn projected_lidar_agrees_with_stereo_block_matching() {
    let Some(frames) = frames("projected_lidar_agrees_with_stereo_block_matching") else {
        return;
    };
    let mut pooled = Vec::new();
    for f in frames.iter().step_by(10) {
        let calib = read_object_calib(&f.calib).unwrap();
        let left = RgbImage::read(&f.left).unwrap();
        let right = RgbImage::read(&f.right).unwrap();
        let scan = read_scan(&f.velodyne).unwrap();
        let depth = project_to_depth(
            &scan,
            &calib,
            left.width,
            left.height,
            ProjectionOptions::default(),
        );
        // Every projected pixel is in front of the camera.
        assert!(depth.data.iter().all(|&d| d == 0.0 || d > 0.1));
        assert!(
            depth.count_valid() > 10_000,
            "{}: {}",
            f.id,
            depth.count_valid()
        );
        let r = 4usize; // 9x9 patches
        let mut errors = Vec::new();
        for (i, &z) in depth.data.iter().enumerate().step_by(37) {
            let (u, v) = (i % left.width, i / left.width);
            if z <= 0.0 || v < r || v + r >= left.height || u < 200 || u + r >= left.width {
                continue;
            }
            let d_lidar = calib.fb() / z as f64;
            let patch: Vec<f32> = (0..=2 * r)
                .flat_map(|dv| (0..=2 * r).map(move |du| (du, dv)))
                .map(|(du, dv)| grey(&left, u + du - r, v + dv - r))
                .collect();
            let mean = patch.iter().sum::<f32>() / patch.len() as f32;
            let var = patch.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / patch.len() as f32;
            if var < 100.0 {
                continue; // untextured: block matching is meaningless there
            }
            let costs: Vec<f32> = (0..(u - r).min(190))
                .map(|d| {
                    (0..=2 * r)
                        .flat_map(|dv| (0..=2 * r).map(move |du| (du, dv)))
                        .zip(&patch)
                        .map(|((du, dv), &a)| (a - grey(&right, u + du - r - d, v + dv - r)).abs())
                        .sum()
                })
                .collect();
            let best = (0..costs.len())
                .min_by(|&a, &b| costs[a].total_cmp(&costs[b]))
                .unwrap();
            // Sub-pixel refinement by a parabola through the three costs.
            let mut d_bm = best as f64;
            if best > 0 && best + 1 < costs.len() {
                let (a, b, c) = (
                    costs[best - 1] as f64,
                    costs[best] as f64,
                    costs[best + 1] as f64,
                );
                let den = a - 2.0 * b + c;
                if den > 0.0 {
                    d_bm += 0.5 * (a - c) / den;
                }
            }
            errors.push(d_bm - d_lidar);
        }
        // Block matching has a heavy tail (repetitive texture, occlusions,
        // the LiDAR's parallax), so check the centre: no disparity bias and
        // a good share of matches within a pixel of the LiDAR's disparity.
        assert!(
            errors.len() > 100,
            "{}: only {} textured LiDAR pixels",
            f.id,
            errors.len()
        );
        pooled.extend(errors);
    }
    pooled.sort_by(f64::total_cmp);
    let median = pooled[pooled.len() / 2];
    let mut abs: Vec<f64> = pooled.iter().map(|e| e.abs()).collect();
    abs.sort_by(f64::total_cmp);
    let abs_median = abs[abs.len() / 2];
    eprintln!(
        "{} matches: signed median {median:.2} px, median |error| {abs_median:.2} px",
        pooled.len()
    );
    // Measured: signed median -0.1 px, median |error| 1.2 px.
    assert!(
        median.abs() < 0.5 && abs_median < 2.0,
        "signed median {median}, |error| median {abs_median}"
    );
}

#[test]
fn statistics_match_a_straightforward_computation() {
    let test = "statistics_match_a_straightforward_computation";
    let (Some(kitti), Some(reference)) = (support::kitti(test), support::reference(test)) else {
        return;
    };
    let ds = Dataset::new(kitti.join("odometry"));
    for id in ["000000", "050004"] {
        let f = ds.frame(id);
        let pred =
            DepthMap::read(&reference.join("psmnet_depth").join(format!("{id}.npy"))).unwrap();
        let calib = read_object_calib(&f.calib).unwrap();
        let scan = read_scan(&f.velodyne).unwrap();
        let refd = project_to_depth(
            &scan,
            &calib,
            pred.width,
            pred.height,
            ProjectionOptions::default(),
        );
        let s = range_stats(&pred, &refd, None, &DEFAULT_EDGES).unwrap();
        for (b, bin) in s.bins.iter().enumerate() {
            let (lo, hi) = (b as f64 * 10.0, b as f64 * 10.0 + 10.0);
            let mut e: Vec<f64> = Vec::new();
            let mut signed = 0.0;
            for (p, r) in pred.data.iter().zip(&refd.data) {
                let (p, r) = (*p as f64, *r as f64);
                if p > 0.0 && r > 0.0 && r >= lo && r < hi {
                    e.push((p - r).abs());
                    signed += p - r;
                }
            }
            assert_eq!(bin.count, e.len());
            if e.is_empty() {
                continue;
            }
            e.sort_by(f64::total_cmp);
            let n = e.len();
            let median = if n % 2 == 1 {
                e[n / 2]
            } else {
                0.5 * (e[n / 2 - 1] + e[n / 2])
            };
            let mae = e.iter().sum::<f64>() / n as f64;
            let rmse = (e.iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt();
            assert!((bin.median.unwrap() - median).abs() < 1e-9);
            assert!((bin.mae.unwrap() - mae).abs() < 1e-9);
            assert!((bin.rmse.unwrap() - rmse).abs() < 1e-9);
            assert!((bin.bias.unwrap() - signed / n as f64).abs() < 1e-9);
        }
    }
}
