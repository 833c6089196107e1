//! Model contract 2 (the confidence outputs) on both backends, with the tiny
//! v2 model (model/tiny_v2.py), whose softmax input is an extra output
//! `logits`: every confidence map the backends return is recomputed here,
//! independently of the graph, from that distribution. A contract-2 model
//! without the mode (`tiny_v2_std.onnx`) returns the std alone; a
//! contract-1 model keeps loading and running, without confidence maps.

mod support;

use ort::session::Session;
use ort::value::Tensor;
use plpp::depth::DepthMap;
use plpp::rgb::RgbImage;
use plpp::stereo::{pad_batch, OrtBackend, Precision, StereoBackend, StereoOutput, StereoPair};

fn tiny_v2() -> std::path::PathBuf {
    support::root().join("models/tiny_v2.onnx")
}

/// What the contract says of one pixel's distribution: the soft-argmin
/// (mean), the standard deviation, and the soft-argmin within +-k planes of
/// the first argmax, in f64.
fn moments(logits: &[f64], k: usize) -> (f64, f64, f64) {
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let peak = logits.iter().position(|&c| c == max).unwrap();
    let e: Vec<f64> = logits.iter().map(|c| (c - max).exp()).collect();
    let s: f64 = e.iter().sum();
    let mean = e.iter().enumerate().map(|(d, w)| d as f64 * w).sum::<f64>() / s;
    let var = e
        .iter()
        .enumerate()
        .map(|(d, w)| (d as f64 - mean).powi(2) * w)
        .sum::<f64>()
        / s;
    let window = peak.saturating_sub(k)..(peak + k + 1).min(e.len());
    let (sw, swd) = window.fold((0.0, 0.0), |(a, b), d| (a + e[d], b + e[d] * d as f64));
    (mean, var.sqrt(), swd / sw)
}

/// The reference maps of one batch, cropped like the backends crop:
/// (depth, depth from the mode, disparity std) per pair.
fn reference(pairs: &[StereoPair<'_>], k: usize) -> Vec<(DepthMap, DepthMap, DepthMap)> {
    let info = OrtBackend::load(&tiny_v2(), &support::one_thread())
        .unwrap()
        .info()
        .clone();
    let b = pad_batch(pairs, &info).unwrap();
    let env = plpp::stereo::runtime::environment().unwrap();
    let mut session = Session::builder(env)
        .unwrap()
        .commit_from_file(tiny_v2())
        .unwrap();
    let shape = [b.n, 3, b.height, b.width];
    let out = session
        .run(ort::inputs! {
            "left" => Tensor::from_array((shape, b.left.clone())).unwrap(),
            "right" => Tensor::from_array((shape, b.right.clone())).unwrap(),
            "fb" => Tensor::from_array(([b.n], b.fb.clone())).unwrap(),
        })
        .unwrap();
    let (lshape, logits) = out["logits"].try_extract_tensor::<f32>().unwrap();
    let planes = lshape[1] as usize;
    let plane = b.width * b.height;
    let to_depth = |fb: f32, d: f64| {
        (fb as f64 / d.max(1e-3)).clamp(info.depth_min as f64, info.depth_max as f64) as f32
    };
    b.sizes
        .iter()
        .enumerate()
        .map(|(i, &(w, h))| {
            let (mut depth, mut mode, mut std) = (vec![], vec![], vec![]);
            for v in b.height - h..b.height {
                for u in 0..w {
                    let px: Vec<f64> = (0..planes)
                        .map(|d| logits[(i * planes + d) * plane + v * b.width + u] as f64)
                        .collect();
                    let (m, s, md) = moments(&px, k);
                    depth.push(to_depth(b.fb[i], m));
                    mode.push(to_depth(b.fb[i], md));
                    std.push(s as f32);
                }
            }
            let map = |d| DepthMap::from_vec(w, h, d).unwrap();
            (map(depth), map(mode), map(std))
        })
        .collect()
}

fn max_abs_difference(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len());
    got.iter()
        .zip(want)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max)
}

fn pairs<'a>(images: &'a [(RgbImage, RgbImage)]) -> Vec<StereoPair<'a>> {
    images
        .iter()
        .zip([380.0, 390.0])
        .map(|((l, r), fb)| StereoPair {
            left: l,
            right: r,
            fb,
        })
        .collect()
}

fn images() -> Vec<(RgbImage, RgbImage)> {
    vec![
        (
            support::textured(1241, 376, 1),
            support::textured(1241, 376, 3),
        ),
        (
            support::textured(1226, 370, 2),
            support::textured(1226, 370, 4),
        ),
    ]
}

/// Worst differences of `got` to the reference: depth and depth_mode
/// relative, disparity_std in pixels.
fn worst(got: &[StereoOutput], want: &[(DepthMap, DepthMap, DepthMap)]) -> (f32, f32, f32) {
    assert_eq!(got.len(), want.len());
    got.iter()
        .zip(want)
        .fold((0f32, 0f32, 0f32), |acc, (g, w)| {
            let mode = g.depth_mode.as_ref().expect("contract 2: depth_mode");
            let std = g.disparity_std.as_ref().expect("contract 2: disparity_std");
            assert_eq!((g.depth.width, g.depth.height), (w.0.width, w.0.height));
            assert_eq!(
                (mode.width, mode.height, std.width),
                (w.1.width, w.1.height, w.2.width)
            );
            (
                acc.0
                    .max(support::max_relative_difference(&g.depth.data, &w.0.data)),
                acc.1
                    .max(support::max_relative_difference(&mode.data, &w.1.data)),
                acc.2.max(max_abs_difference(&std.data, &w.2.data)),
            )
        })
}

#[test]
fn contract_2_outputs_match_the_distribution_on_onnx_runtime() {
    if !support::ort("contract_2_outputs_match_the_distribution_on_onnx_runtime") {
        return;
    }
    let mut model = OrtBackend::load(&tiny_v2(), &support::one_thread()).unwrap();
    let info = model.info().clone();
    assert_eq!((info.contract, info.mode_window), (2, Some(4)));
    let images = images();
    let pairs = pairs(&images);
    let got = model.infer_outputs(&pairs, &|| false).unwrap();
    let want = reference(&pairs, 4);
    let (depth, mode, std) = worst(&got, &want);
    assert!(depth < 1e-5, "depth vs the distribution's mean: {depth}");
    assert!(mode < 1e-5, "depth_mode vs the windowed mean: {mode}");
    assert!(
        std < 1e-3,
        "disparity_std vs the distribution's (px): {std}"
    );
    // the maps are not trivially equal: the window cuts some distributions
    // (mode and mean apart by more than 1 px) and the spread varies
    let g = &got[0];
    let (mode, std) = (
        g.depth_mode.as_ref().unwrap(),
        g.disparity_std.as_ref().unwrap(),
    );
    let apart = g
        .depth
        .data
        .iter()
        .zip(&mode.data)
        .filter(|(a, b)| ((380.0 / *a) - (380.0 / *b)).abs() > 1.0)
        .count();
    assert!(
        apart * 20 > mode.data.len(),
        "{apart} of {} pixels",
        mode.data.len()
    );
    let (lo, hi) = std
        .data
        .iter()
        .fold((f32::MAX, 0f32), |(l, h), &s| (l.min(s), h.max(s)));
    assert!(hi - lo > 2.0, "std from {lo} to {hi}");
    // infer returns the same depth
    assert_eq!(model.infer(&pairs).unwrap()[1], got[1].depth);
}

#[test]
fn a_contract_1_model_still_loads_and_runs_without_confidence_maps() {
    let test = "a_contract_1_model_still_loads_and_runs_without_confidence_maps";
    if !support::ort(test) {
        return;
    }
    let mut model = OrtBackend::load(&support::tiny_model(), &support::one_thread()).unwrap();
    assert_eq!((model.info().contract, model.info().mode_window), (1, None));
    let images = images();
    let pairs = pairs(&images);
    let got = model.infer_outputs(&pairs, &|| false).unwrap();
    let depth = model.infer(&pairs).unwrap();
    assert_eq!(got.len(), 2);
    for (g, d) in got.iter().zip(&depth) {
        assert_eq!(&g.depth, d);
        assert!(g.depth_mode.is_none() && g.disparity_std.is_none());
    }
    if !support::openvino(test) {
        return;
    }
    let mut ov = support::openvino_flags(Precision::F32)
        .load(&support::tiny_model())
        .unwrap();
    let got = ov.infer_outputs(&pairs, &|| false).unwrap();
    assert!(got
        .iter()
        .all(|g| g.depth_mode.is_none() && g.disparity_std.is_none()));
}

#[test]
fn a_contract_2_model_without_its_outputs_is_refused_at_load() {
    let test = "a_contract_2_model_without_its_outputs_is_refused_at_load";
    if !support::ort(test) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let fake_v2 = support::tiny_model_with(
        dir.path(),
        "v2.onnx",
        &[
            ("plpp.contract", "2"),
            (
                "outputs",
                "depth,disparity,disparity_std,disparity_mode,depth_mode",
            ),
            ("mode_window", "4"),
        ],
    );
    let e = OrtBackend::load(&fake_v2, &support::one_thread())
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("no output 'disparity_std'"), "{e}");
    if !support::openvino(test) {
        return;
    }
    let e = support::openvino_flags(Precision::F32)
        .load(&fake_v2)
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("disparity_std"), "{e}");
}

#[test]
fn contract_2_outputs_match_the_distribution_on_openvino() {
    let test = "contract_2_outputs_match_the_distribution_on_openvino";
    if !support::ort(test) || !support::openvino(test) {
        return;
    }
    let images = images();
    let pairs = pairs(&images);
    let want = reference(&pairs, 4);
    let mut f32 = support::openvino_flags(Precision::F32)
        .load(&tiny_v2())
        .unwrap();
    assert_eq!(f32.info().contract, 2);
    let got32 = f32.infer_outputs(&pairs, &|| false).unwrap();
    let (depth, _, std) = worst(&got32, &want);
    assert!(depth < 1e-4, "OpenVINO f32 depth: {depth}");
    assert!(std < 1e-2, "OpenVINO f32 disparity_std (px): {std}");
    // the peak is an argmax: where two planes' logits tie to rounding, the
    // other runtime's rounding may pick the other (measured: 5 of 920,236
    // pixels); everywhere else the windowed mean is the reference's
    let (mut apart, mut total) = (0, 0);
    for (g, w) in got32.iter().zip(&want) {
        let m = g.depth_mode.as_ref().unwrap();
        total += m.data.len();
        apart += m
            .data
            .iter()
            .zip(&w.1.data)
            .filter(|(a, b)| ((*a - *b) / *b).abs() > 1e-4)
            .count();
    }
    assert!(
        apart * 10_000 < total,
        "OpenVINO f32 depth_mode: {apart} of {total} pixels apart"
    );
    // bf16 runs the same outputs; its convolution moves the logits, so only
    // the bulk is compared (the peak of a flat distribution may move)
    let mut bf16 = support::openvino_flags(Precision::Bf16)
        .load(&tiny_v2())
        .unwrap();
    let got = bf16.infer_outputs(&pairs, &|| false).unwrap();
    let g = &got[1];
    let std = g.disparity_std.as_ref().unwrap();
    let mut d: Vec<f32> = std
        .data
        .iter()
        .zip(&want[1].2.data)
        .map(|(a, b)| (a - b).abs())
        .collect();
    d.sort_by(f32::total_cmp);
    assert!(
        d[d.len() / 2] < 0.1,
        "bf16 std median difference {}",
        d[d.len() / 2]
    );
}

/// A contract-2 model without the mode (model/confidence.py --no-mode):
/// both backends return `disparity_std`, matching the distribution, and no
/// `depth_mode`. `tiny_v2_std.onnx` is `tiny_v2.onnx` less the mode, so the
/// reference comes from the latter's logits.
#[test]
fn a_contract_2_model_without_the_mode_gives_disparity_std_on_both_backends() {
    let test = "a_contract_2_model_without_the_mode_gives_disparity_std_on_both_backends";
    if !support::ort(test) {
        return;
    }
    let path = support::root().join("models/tiny_v2_std.onnx");
    let mut model = OrtBackend::load(&path, &support::one_thread()).unwrap();
    assert_eq!((model.info().contract, model.info().mode_window), (2, None));
    assert!(model.info().has_confidence() && !model.info().has_mode());
    let images = images();
    let pairs = pairs(&images);
    let want = reference(&pairs, 4);
    let check = |got: &[StereoOutput], depth_tol: f32, std_tol: f32| {
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert!(g.depth_mode.is_none(), "a depth_mode without the mode");
            let std = g.disparity_std.as_ref().expect("disparity_std");
            let d = support::max_relative_difference(&g.depth.data, &w.0.data);
            assert!(d < depth_tol, "depth vs the distribution's mean: {d}");
            let s = max_abs_difference(&std.data, &w.2.data);
            assert!(s < std_tol, "disparity_std vs the distribution's (px): {s}");
        }
    };
    check(&model.infer_outputs(&pairs, &|| false).unwrap(), 1e-5, 1e-3);
    if !support::openvino(test) {
        return;
    }
    let mut ov = support::openvino_flags(Precision::F32).load(&path).unwrap();
    check(&ov.infer_outputs(&pairs, &|| false).unwrap(), 1e-4, 1e-2);
}

#[test]
fn the_contract_2_psmnet_pair_reads_as_one_contract_with_its_variant() {
    use plpp::stereo::ModelFile;
    let file = ModelFile::read(&support::root().join("models/psmnet_kitti2015_v2.onnx")).unwrap();
    let info = file.contract().unwrap();
    assert_eq!((info.contract, info.mode_window), (2, Some(4)));
    let variant = file.openvino_variant().unwrap();
    assert_eq!(variant.file_name(), "psmnet_kitti2015_v2_conv3d.onnx");
    assert_eq!(variant.contract().unwrap(), info);
}
