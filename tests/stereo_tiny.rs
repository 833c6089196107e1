//! The stereo session with the tiny committed model: contract check at load,
//! batches of different image sizes, batching does not change results.

mod support;

use plpp::stereo::{OrtBackend, StereoBackend, StereoPair};

#[test]
fn refuses_a_model_without_its_contract_naming_the_missing_keys() {
    if !support::ort("refuses_a_model_without_its_contract") {
        return;
    }
    let path = support::root().join("tests/data/tiny_missing_metadata.onnx");
    let e = OrtBackend::load(&path, &support::one_thread())
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("padding") && e.contains("license"), "{e}");
    assert!(
        !e.contains("depth_max"),
        "only the missing keys are named: {e}"
    );
    let e = OrtBackend::load(
        &support::root().join("models/none.onnx"),
        &support::one_thread(),
    )
    .err()
    .expect("refused")
    .to_string();
    assert!(e.contains("not found"), "{e}");
}

#[test]
fn batch_of_two_sizes_matches_single_runs() {
    if !support::ort("batch_of_two_sizes_matches_single_runs") {
        return;
    }
    let mut model = OrtBackend::load(&support::tiny_model(), &support::one_thread()).unwrap();
    assert_eq!(model.info().name, "tiny-random");
    let (a, b) = (
        support::textured(1241, 376, 1),
        support::textured(1226, 370, 2),
    );
    let pa = StereoPair {
        left: &a,
        right: &b.clone(),
        fb: 380.0,
    };
    // a pair must be one size: use the same image shifted for the right view
    let ar = support::textured(1241, 376, 3);
    let br = support::textured(1226, 370, 4);
    let pa = StereoPair { right: &ar, ..pa };
    let pb = StereoPair {
        left: &b,
        right: &br,
        fb: 390.0,
    };
    let both = model.infer(&[pa, pb]).unwrap();
    assert_eq!((both[0].width, both[0].height), (1241, 376));
    assert_eq!((both[1].width, both[1].height), (1226, 370));
    let alone_a = model.infer(&[pa]).unwrap().remove(0);
    let alone_b = model.infer(&[pb]).unwrap().remove(0);
    for (batched, alone) in [(&both[0], &alone_a), (&both[1], &alone_b)] {
        let worst = support::max_relative_difference(&batched.data, &alone.data);
        assert!(worst < 1e-5, "batched vs alone: {worst}");
        assert!(alone
            .data
            .iter()
            .all(|d| d.is_finite() && *d >= 1.0 && *d <= 400.0));
    }
    // fb enters the depth: the same pair with twice the fb gives twice the depth
    let doubled = model
        .infer(&[StereoPair { fb: 760.0, ..pa }])
        .unwrap()
        .remove(0);
    let ratio = doubled.data[1000] / alone_a.data[1000];
    assert!((ratio - 2.0).abs() < 1e-3, "{ratio}");
}

#[test]
fn mismatched_pair_is_refused_naming_right() {
    if !support::ort("mismatched_pair_is_refused_naming_right") {
        return;
    }
    let mut model = OrtBackend::load(&support::tiny_model(), &support::one_thread()).unwrap();
    let (a, b) = (
        support::textured(640, 300, 1),
        support::textured(600, 300, 2),
    );
    let e = model
        .infer(&[StereoPair {
            left: &a,
            right: &b,
            fb: 380.0,
        }])
        .unwrap_err()
        .to_string();
    assert!(e.contains("right"), "{e}");
}

/// `plpp estimate` with the tiny model on the committed KITTI frame
/// (odometry 05, frame 4), its calibration file given as `calib`.
fn estimate_command(calib: &std::path::Path, out: &std::path::Path) -> std::process::Command {
    estimate_command_with(&support::tiny_model(), calib, out)
}

/// `plpp estimate` on the bundled frame with the model at `model`.
fn estimate_command_with(
    model: &std::path::Path,
    calib: &std::path::Path,
    out: &std::path::Path,
) -> std::process::Command {
    let d = support::root().join("tests/data/kitti");
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_plpp"));
    cmd.args(["estimate", "--left"])
        .arg(d.join("image_2/050004.png"))
        .arg("--right")
        .arg(d.join("image_3/050004.png"))
        .arg("--calib")
        .arg(calib)
        .arg("--out")
        .arg(out)
        .arg("--model")
        .arg(model);
    cmd
}

#[test]
fn estimate_cli_writes_npy_and_png_of_the_image_size() {
    if !support::ort("estimate_cli") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // the KITTI frame committed with the project (odometry 05, frame 4)
    let d = support::root().join("tests/data/kitti");
    for out in ["depth.npy", "depth.png"] {
        let out = dir.path().join(out);
        let status = estimate_command(&d.join("calib/050004.txt"), &out)
            .args(["--intra-op-threads", "1"])
            .status()
            .unwrap();
        assert!(status.success());
        let map = plpp::depth::DepthMap::read(&out).unwrap();
        assert_eq!((map.width, map.height), (1226, 370));
        assert!(
            map.count_valid() == 1226 * 370,
            "the model gives every pixel a depth"
        );
    }
    // a bad calibration is an error exit naming the file
    let out = estimate_command(&d.join("image_2/050004.png"), &dir.path().join("x.npy"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("050004.png"));
}

#[test]
fn openvino_runs_the_same_model_contract_and_batches_as_onnx_runtime() {
    let test = "openvino_runs_the_same_model_contract_and_batches_as_onnx_runtime";
    if !support::ort(test) || !support::openvino(test) {
        return;
    }
    use plpp::stereo::Precision;
    let mut ort = OrtBackend::load(&support::tiny_model(), &support::one_thread()).unwrap();
    let mut f32 = support::openvino_flags(Precision::F32)
        .load(&support::tiny_model())
        .unwrap();
    let mut bf16 = support::openvino_flags(Precision::Bf16)
        .load(&support::tiny_model())
        .unwrap();
    assert_eq!(
        f32.info(),
        ort.info(),
        "one contract, read without a runtime"
    );
    assert_eq!(
        (
            f32.backend().backend.as_str(),
            f32.backend().precision.as_str()
        ),
        ("openvino", "fp32")
    );
    assert_eq!(bf16.backend().precision, "bf16");
    let (a, ar) = (
        support::textured(1241, 376, 1),
        support::textured(1241, 376, 3),
    );
    let (b, br) = (
        support::textured(1226, 370, 2),
        support::textured(1226, 370, 4),
    );
    let pa = StereoPair {
        left: &a,
        right: &ar,
        fb: 380.0,
    };
    let pb = StereoPair {
        left: &b,
        right: &br,
        fb: 390.0,
    };
    let want = ort.infer(&[pa, pb]).unwrap();
    let worst = |got: &[plpp::depth::DepthMap]| {
        got.iter()
            .zip(&want)
            .map(|(g, w)| {
                assert_eq!((g.width, g.height), (w.width, w.height));
                support::max_relative_difference(&g.data, &w.data)
            })
            .fold(0f32, f32::max)
    };
    // f32 is the same arithmetic up to kernel order; bf16 keeps 8 bits of
    // mantissa through the network.
    let e32 = worst(&f32.infer(&[pa, pb]).unwrap());
    assert!(e32 < 1e-3, "OpenVINO f32 vs ONNX Runtime: {e32}");
    let e16 = worst(&bf16.infer(&[pa, pb]).unwrap());
    assert!(e16 < 0.1, "OpenVINO bf16 vs ONNX Runtime: {e16}");
    // a batch runs as its pairs alone would
    let alone = f32.infer(&[pb]).unwrap().remove(0);
    let again = f32.infer(&[pa, pb]).unwrap().remove(1);
    assert_eq!(alone, again);
    // two streams: the batch's pairs run as concurrent batch-1 requests,
    // with the answers of the one-stream batch, in order (three pairs: a
    // full round of two, then one)
    let mut streams = plpp::stereo::BackendFlags {
        ov_streams: 2,
        ..support::openvino_flags(Precision::F32)
    }
    .load(&support::tiny_model())
    .unwrap();
    let one_stream = f32.infer(&[pa, pb, pa]).unwrap();
    let two_streams = streams.infer(&[pa, pb, pa]).unwrap();
    assert_eq!(two_streams.len(), 3);
    for (x, y) in one_stream.iter().zip(&two_streams) {
        assert_eq!((x.width, x.height), (y.width, y.height));
        let worst = support::max_relative_difference(&x.data, &y.data);
        assert!(worst < 1e-5, "two streams vs one: {worst}");
    }
    // the contract check refuses the model without its metadata
    let e = support::openvino_flags(Precision::F32)
        .load(&support::root().join("tests/data/tiny_missing_metadata.onnx"))
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("padding") && e.contains("license"), "{e}");
}

/// `plpp estimate --backend auto` logs and prints what it chose and why,
/// and falls back to ONNX Runtime fp32 when OpenVINO does not load. The
/// tiny model is copied under the default model's name, so that the f32
/// timing recorded for the default model on this CPU class applies (on
/// AVX2 it names OpenVINO f32 the faster), with passed gates on its
/// variant.
#[test]
fn auto_backend_says_what_it_chose_and_falls_back_without_openvino() {
    let test = "auto_backend_says_what_it_chose_and_falls_back_without_openvino";
    if !support::ort(test) {
        return;
    }
    use plpp::stereo::{BF16_GATE_KEY, F32_GATE_KEY, OPENVINO_VARIANT_KEY};
    let dir = tempfile::tempdir().unwrap();
    let model = support::tiny_model_with(
        dir.path(),
        "psmnet_kitti2015.onnx",
        &[(OPENVINO_VARIANT_KEY, "variant.onnx")],
    );
    support::tiny_model_with(
        dir.path(),
        "variant.onnx",
        &[(BF16_GATE_KEY, "met: test"), (F32_GATE_KEY, "met: test")],
    );
    let d = support::root().join("tests/data/kitti");
    let run = |lib: Option<&str>| {
        let mut cmd = estimate_command_with(
            &model,
            &d.join("calib/050004.txt"),
            &dir.path().join("d.npy"),
        );
        cmd.args(["--backend", "auto"]);
        if let Some(lib) = lib {
            cmd.env("PLPP_OPENVINO_LIB", lib);
        }
        let out = cmd.output().unwrap();
        let log = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{log}");
        (log, String::from_utf8_lossy(&out.stdout).into_owned())
    };
    let cpu = plpp::stereo::CpuClass::detect();
    // Where auto plans OpenVINO here: bf16 hardware, or a CPU class with
    // a recorded f32 timing that names OpenVINO the faster.
    let plans_openvino = cpu == plpp::stereo::CpuClass::Bf16
        || plpp::stereo::f32_record::timing(cpu, "psmnet_kitti2015.onnx")
            .is_some_and(|t| t.openvino_ratio() < 1.0);
    let (log, stdout) = run(Some("/nonexistent/libopenvino_c.so"));
    assert!(log.contains("stereo backend: ONNX Runtime fp32"), "{log}");
    assert!(stdout.contains("on ort fp32 (auto, on "), "{stdout}");
    if plans_openvino {
        assert!(log.contains("/nonexistent/libopenvino_c.so"), "{log}");
    } else {
        assert!(
            log.contains("no f32 timing of psmnet_kitti2015.onnx"),
            "{log}"
        );
    }
    if support::openvino(test) && plans_openvino {
        let (log, stdout) = run(None);
        assert!(log.contains("stereo backend: OpenVINO"), "{log}");
        assert!(stdout.contains("variant.onnx records a passed"), "{stdout}");
    }
}

/// A model may name its OpenVINO variant: OpenVINO runs that file, ONNX
/// Runtime the one asked for, and `auto` takes the bf16 gate from the file
/// that would run in bf16.
#[test]
fn openvino_runs_the_variant_a_model_names_and_auto_reads_its_gate() {
    let test = "openvino_runs_the_variant_a_model_names_and_auto_reads_its_gate";
    if !support::ort(test) || !support::openvino(test) {
        return;
    }
    use plpp::stereo::{
        BackendChoice, BackendFlags, Precision, BF16_GATE_KEY, OPENVINO_VARIANT_KEY,
    };
    let dir = tempfile::tempdir().unwrap();
    let gate = (BF16_GATE_KEY, "met: test");
    let a = support::tiny_model_with(dir.path(), "a.onnx", &[(OPENVINO_VARIANT_KEY, "b.onnx")]);
    support::tiny_model_with(dir.path(), "b.onnx", &[gate]);
    let ov = support::openvino_flags(Precision::F32).load(&a).unwrap();
    assert_eq!(ov.backend().model_file, "b.onnx");
    let ort = BackendFlags {
        backend: BackendChoice::Ort,
        intra_op_threads: 1,
        ..Default::default()
    };
    assert_eq!(ort.load(&a).unwrap().backend().model_file, "a.onnx");
    let auto = BackendFlags {
        backend: BackendChoice::Auto,
        ..ort.clone()
    };
    let chosen = |path: &std::path::Path| {
        let b = auto.load(path).unwrap();
        let b = b.backend();
        (b.backend.clone(), b.model_file.clone())
    };
    if plpp::stereo::openvino_backend::cpu_has_bf16() {
        // the gate is the variant's: b has one, so a runs on OpenVINO as b
        assert_eq!(chosen(&a), ("openvino".into(), "b.onnx".into()));
        // a gate on the named file alone does not count
        let c = support::tiny_model_with(
            dir.path(),
            "c.onnx",
            &[(OPENVINO_VARIANT_KEY, "d.onnx"), gate],
        );
        support::tiny_model_with(dir.path(), "d.onnx", &[]);
        assert_eq!(chosen(&c), ("ort".into(), "c.onnx".into()));
    }
    // a variant that cannot run: OpenVINO refuses naming it, auto falls back
    let e = support::tiny_model_with(dir.path(), "e.onnx", &[(OPENVINO_VARIANT_KEY, "gone.onnx")]);
    let err = support::openvino_flags(Precision::F32)
        .load(&e)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("gone.onnx"), "{err}");
    assert_eq!(chosen(&e), ("ort".into(), "e.onnx".into()));
}
