//! `plpp relabel` end to end, as a user runs it: the binary on synthetic
//! KITTI-layout datasets with the tiny model (GDC's gate opened so that
//! it corrects the tiny model's depth), and on the 40 real frames of
//! `../shared/kitti/odometry` when present.

use crate::support;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// The tiny model's depth is not a stereo estimate: with the default gate
/// every landmark is refused. A wide gate makes GDC do its full work.
const GATE: &str = r#"{"gate": 100.0}"#;

/// Writes `n` synthetic frames (`000000`, `000001`, ...) in the KITTI
/// object layout. Each is the synthetic scene at a different size, so the
/// frames differ.
fn dataset(dir: &Path, n: usize) -> Vec<String> {
    for sub in ["image_2", "image_3", "velodyne", "calib"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    (0..n)
        .map(|i| {
            let id = format!("{i:06}");
            let f = support::synthetic_frame_sized(480 + 16 * i, 256 + 8 * (i % 3));
            std::fs::write(dir.join(format!("image_2/{id}.png")), &f.left).unwrap();
            std::fs::write(dir.join(format!("image_3/{id}.png")), &f.right).unwrap();
            std::fs::write(dir.join(format!("velodyne/{id}.bin")), &f.velodyne).unwrap();
            std::fs::write(dir.join(format!("calib/{id}.txt")), &f.calib).unwrap();
            id
        })
        .collect()
}

/// `plpp relabel` with the tiny model on ONNX Runtime, one model thread.
fn relabel(kitti: &Path, out: &Path) -> Command {
    relabel_with(kitti, out, GATE)
}

/// [`relabel`] with these GDC options.
fn relabel_with(kitti: &Path, out: &Path, gdc_options: &str) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_plpp"));
    c.arg("relabel")
        .arg("--kitti")
        .arg(kitti)
        .arg("--out")
        .arg(out)
        .arg("--model")
        .arg(support::tiny_model())
        .args(["--backend", "ort", "--intra-op-threads", "1"])
        .args(["--gdc-options", gdc_options])
        .env_remove("JOB_COMPLETION_INDEX")
        .env_remove("PLPP_SHARD_COUNT")
        .env_remove("PLPP_MODEL");
    c
}

fn run(c: &mut Command) -> Output {
    let out = c.output().unwrap();
    eprintln!("{}", String::from_utf8_lossy(&out.stderr));
    out
}

fn code(o: &Output) -> i32 {
    o.status.code().unwrap_or(-1)
}

/// Every file under `dir` (relative path -> bytes), `timings/` excepted:
/// the one folder whose bytes differ between runs.
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            let rel = p.strip_prefix(root).unwrap().to_path_buf();
            if rel.starts_with("timings") {
                continue;
            }
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

fn assert_same_tree(a: &Path, b: &Path) {
    let (ta, tb) = (tree(a), tree(b));
    assert_eq!(
        ta.keys().collect::<Vec<_>>(),
        tb.keys().collect::<Vec<_>>(),
        "file lists differ"
    );
    for (k, v) in &ta {
        assert!(v == &tb[k], "{} differs", k.display());
    }
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn points(path: &Path) -> Vec<[f32; 4]> {
    plpp::kitti::read_scan(path).unwrap().points
}

/// `plpp eval-gdc --json` on a folder of stereo maps, with the gate.
fn eval_gdc(kitti: &Path, depth_dir: &Path) -> serde_json::Value {
    let o = run(Command::new(env!("CARGO_BIN_EXE_plpp"))
        .arg("eval-gdc")
        .arg("--kitti")
        .arg(kitti)
        .arg("--depth-dir")
        .arg(depth_dir)
        .args(["--gdc-options", GATE, "--json"]));
    assert_eq!(code(&o), 0);
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn writes_the_tree_and_the_summary_agrees_with_eval_gdc() {
    if !support::ort("writes_the_tree_and_the_summary_agrees_with_eval_gdc") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (kitti, out) = (tmp.path().join("kitti"), tmp.path().join("out"));
    let ids = dataset(&kitti, 3);
    let o = run(relabel(&kitti, &out).args([
        "--outputs",
        "velodyne,velodyne_64,depth_png,depth_npy,stereo_npy,stats",
    ]));
    assert_eq!(code(&o), 0);
    for id in &ids {
        for f in [
            format!("velodyne/{id}.bin"),
            format!("velodyne_64/{id}.bin"),
            format!("depth/{id}.png"),
            format!("depth/{id}.npy"),
            format!("stereo_depth/{id}.npy"),
            format!("stats/{id}.json"),
            format!("stats/{id}.samples.bin"),
            format!("timings/{id}.json"),
        ] {
            assert!(out.join(&f).is_file(), "{f}");
        }
        // The published convention: forward, below 1 m, reflectance 1.
        let cloud = points(&out.join(format!("velodyne/{id}.bin")));
        assert!(cloud.len() > 1000);
        assert!(cloud
            .iter()
            .all(|p| p[0] >= 0.0 && p[2] < 1.0 && p[3] == 1.0));
        let sparse = points(&out.join(format!("velodyne_64/{id}.bin")));
        assert!(!sparse.is_empty() && sparse.len() < cloud.len());
        // The PNG is the corrected .npy, quantised to 1/256 m.
        let npy = plpp::depth::DepthMap::read(&out.join(format!("depth/{id}.npy"))).unwrap();
        let png = plpp::depth::DepthMap::read(&out.join(format!("depth/{id}.png"))).unwrap();
        let worst = npy
            .data
            .iter()
            .zip(&png.data)
            .map(|(a, b)| (a.min(65535.0 / 256.0) - b).abs())
            .fold(0f32, f32::max);
        assert!(worst <= 0.5 / 256.0 + 1e-6, "{worst}");
        let stats = json(&out.join(format!("stats/{id}.json")));
        assert_eq!(stats["gdc_ran"], true, "{stats}");
        assert!(stats["gdc"]["landmarks_used"].as_u64().unwrap() > 0);
        assert!(stats["gdc"].get("ms_total").is_none(), "no timings");
        assert!(json(&out.join(format!("timings/{id}.json")))["gdc_ms"].is_number());
    }
    // The pooled table is eval-gdc's on the same stereo maps, exactly.
    let summary = json(&out.join("summary.json"));
    let eval = eval_gdc(&kitti, &out.join("stereo_depth"));
    assert_eq!(summary["before"], eval["pooled"]["before"]);
    assert_eq!(summary["after"], eval["pooled"]["after"]);
    assert_eq!(summary["frames_evaluated"], 3);
    let all = &summary["after"]["all"];
    assert!(all["count"].as_u64().unwrap() > 1000);
    assert_ne!(
        summary["before"]["all"]["median"], all["median"],
        "GDC changed the depth"
    );
    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 8 + 1, "{csv}");
    assert!(
        csv.lines().last().unwrap().starts_with("all,0,80,"),
        "{csv}"
    );
    let svg = std::fs::read_to_string(out.join("summary.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("corrected (GDC)"));
    let n0 = summary["before"]["bins"][0]["count"].as_u64().unwrap();
    assert!(svg.contains(&format!("n={n0}")), "pixel counts in the plot");
    assert!(std::fs::read(out.join("failures.jsonl"))
        .unwrap()
        .is_empty());

    // A rerun skips every frame and leaves the bytes as they were.
    let before = tree(&out);
    let o = run(relabel(&kitti, &out).args([
        "--outputs",
        "velodyne,velodyne_64,depth_png,depth_npy,stereo_npy,stats",
    ]));
    assert_eq!(code(&o), 0);
    assert!(String::from_utf8_lossy(&o.stderr).contains("0 done, 0 failed, 3 skipped"));
    assert!(before == tree(&out));
    // Other settings are refused in the same folder, unless --overwrite.
    let o = run(relabel(&kitti, &out).args(["--gdc-mode", "paper"]));
    assert_eq!(code(&o), 1);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--overwrite"));
}

#[test]
fn the_self_check_can_be_left_out_and_the_manifest_says_so() {
    if !support::ort("the_self_check_can_be_left_out_and_the_manifest_says_so") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let kitti = tmp.path().join("kitti");
    let ids = dataset(&kitti, 2);
    let (with, without) = (tmp.path().join("with"), tmp.path().join("without"));
    assert_eq!(
        code(&run(relabel(&kitti, &with).args(["--outputs", "stats"]))),
        0
    );
    let o = run(relabel(&kitti, &without).args(["--outputs", "stats", "--no-self-check"]));
    assert_eq!(code(&o), 0);
    for id in &ids {
        let a = json(&with.join(format!("stats/{id}.json")));
        let b = json(&without.join(format!("stats/{id}.json")));
        assert!(a["self_check"]["bins"].is_array(), "{a}");
        assert!(b["self_check"].is_null(), "{b}");
        // The correction is the same either way.
        assert_eq!(a["after"], b["after"]);
    }
    assert!(json(&with.join("summary.json"))["self_check"].is_object());
    assert!(json(&without.join("summary.json"))
        .get("self_check")
        .is_none());
    // The default job's manifest is an earlier version's; the other one
    // records the choice, so a rerun with the check is refused there.
    assert!(json(&with.join("relabel.json")).get("self_check").is_none());
    assert_eq!(json(&without.join("relabel.json"))["self_check"], false);
    let o = run(relabel(&kitti, &without).args(["--outputs", "stats"]));
    assert_eq!(code(&o), 1);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--overwrite"));
}

#[test]
fn killed_and_rerun_gives_the_bytes_of_an_uninterrupted_run() {
    if !support::ort("killed_and_rerun_gives_the_bytes_of_an_uninterrupted_run") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let kitti = tmp.path().join("kitti");
    let ids = dataset(&kitti, 8);
    let outputs = ["--outputs", "velodyne,velodyne_64,depth_png,stats"];
    let whole = tmp.path().join("whole");
    assert_eq!(code(&run(relabel(&kitti, &whole).args(outputs))), 0);

    // The same job, killed (SIGKILL) once two frames are complete.
    let resumed = tmp.path().join("resumed");
    let mut child = relabel(&kitti, &resumed)
        .args(outputs)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let stats = resumed.join("stats");
    let t0 = Instant::now();
    loop {
        let n = std::fs::read_dir(&stats)
            .map(|d| {
                d.filter(|e| {
                    e.as_ref()
                        .is_ok_and(|e| e.file_name().to_string_lossy().ends_with(".samples.bin"))
                })
                .count()
            })
            .unwrap_or(0);
        if n >= 2 || t0.elapsed() > Duration::from_secs(120) {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let complete = ids
        .iter()
        .filter(|id| stats.join(format!("{id}.json")).is_file())
        .count();
    assert!(
        (2..ids.len()).contains(&complete),
        "killed with {complete} of {} frames complete",
        ids.len()
    );
    assert!(!resumed.join("summary.json").exists());

    let o = run(relabel(&kitti, &resumed).args(outputs));
    assert_eq!(code(&o), 0);
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(!log.contains(" 0 skipped"), "the rerun resumed: {log}");
    assert_same_tree(&whole, &resumed);

    // The stages one at a time give the same bytes as pipelined.
    let sequential = tmp.path().join("sequential");
    let o = run(relabel(&kitti, &sequential)
        .args(outputs)
        .arg("--no-pipeline"));
    assert_eq!(code(&o), 0);
    assert_same_tree(&whole, &sequential);
}

#[test]
fn bad_frames_are_logged_the_job_goes_on_and_exits_3() {
    if !support::ort("bad_frames_are_logged_the_job_goes_on_and_exits_3") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (kitti, out) = (tmp.path().join("kitti"), tmp.path().join("out"));
    let ids = dataset(&kitti, 4);
    std::fs::remove_file(kitti.join(format!("image_3/{}.png", ids[0]))).unwrap();
    std::fs::write(kitti.join(format!("velodyne/{}.bin", ids[1])), [0u8; 13]).unwrap();
    std::fs::write(kitti.join(format!("calib/{}.txt", ids[2])), "P2: 1 2 3\n").unwrap();
    let o = run(relabel(&kitti, &out).args(["--outputs", "velodyne,stats"]));
    assert_eq!(code(&o), 3);
    let text = std::fs::read_to_string(out.join("failures.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let got: Vec<(&str, &str)> = lines
        .iter()
        .map(|l| (l["id"].as_str().unwrap(), l["stage"].as_str().unwrap()))
        .collect();
    assert_eq!(
        got,
        vec![
            (ids[0].as_str(), "image"),
            (ids[1].as_str(), "lidar"),
            (ids[2].as_str(), "calibration")
        ]
    );
    assert!(lines[1]["error"]
        .as_str()
        .unwrap()
        .contains("multiple of 16"));
    assert!(out.join(format!("velodyne/{}.bin", ids[3])).is_file());
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["frames_with_stats"], 1);
    assert_eq!(summary["frames_missing"].as_array().unwrap().len(), 3);
    // A rerun retries the failed frames and lists them the same way.
    let o = run(relabel(&kitti, &out).args(["--outputs", "velodyne,stats"]));
    assert_eq!(code(&o), 3);
    assert_eq!(
        std::fs::read_to_string(out.join("failures.jsonl")).unwrap(),
        text
    );
}

#[test]
fn dropping_tails_removes_points_and_keeps_the_rest_as_they_were() {
    let tmp = tempfile::tempdir().unwrap();
    let kitti = tmp.path().join("kitti");
    let ids = dataset(&kitti, 1);
    let cloud = |name: &str, extra: &[&str]| {
        let out = tmp.path().join(name);
        let o = run(relabel(&kitti, &out)
            .args(["--outputs", "velodyne"])
            .args(extra));
        assert_eq!(code(&o), 0);
        points(&out.join(format!("velodyne/{}.bin", ids[0])))
    };
    let all = cloud("all", &[]);
    let kept = cloud("kept", &["--drop-tails"]);
    assert!(
        !kept.is_empty() && kept.len() < all.len(),
        "{} of {}",
        kept.len(),
        all.len()
    );
    // Removal only: the kept points are points of the full cloud, in order.
    let mut rest = all.iter();
    assert!(kept.iter().all(|p| rest.any(|q| q == p)));
}

#[test]
fn usage_errors_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    let (kitti, out) = (tmp.path().join("kitti"), tmp.path().join("out"));
    for args in [
        &["--shard-index", "2", "--shard-count", "2"][..],
        &["--shard-index", "0"][..],
        &["--split", "val.txt", "--ids", "1"][..],
        &["--outputs", "velodyne,pointcloud"][..],
        &["--no-lidar", "--beams", "2"][..],
        &["--beams", "3"][..],
        &["--gdc-mode", "fast"][..],
        &["--max-depth", "-1"][..],
        &["--drop-tails", "--tail-disparity-jump", "0"][..],
    ] {
        let o = run(relabel(&kitti, &out).args(args));
        assert_eq!(code(&o), 2, "{args:?}");
    }
    assert!(!out.exists());
    // Not a usage error: no server answers.
    dataset(&kitti, 1);
    let o = run(relabel(&kitti, &out).args(["--server", "127.0.0.1:1"]));
    assert_eq!(code(&o), 1);
    assert!(String::from_utf8_lossy(&o.stderr).contains("no server answered"));
    let o = run(Command::new(env!("CARGO_BIN_EXE_plpp")).args(["relabel", "--help"]));
    let help = String::from_utf8_lossy(&o.stdout);
    assert!(
        help.contains("Exit codes") && help.contains("3 some frames failed"),
        "{help}"
    );
}

#[test]
fn shards_are_disjoint_cover_the_split_and_pool_to_the_whole() {
    if !support::ort("shards_are_disjoint_cover_the_split_and_pool_to_the_whole") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let kitti = tmp.path().join("kitti");
    let ids = dataset(&kitti, 5);
    // Unsorted, with a duplicate and a comment: the split is the sorted set.
    let split = tmp.path().join("val.txt");
    std::fs::write(
        &split,
        format!(
            "{}\n{}\n{}\n# comment\n{}\n{}\n",
            ids[3], ids[0], ids[4], ids[1], ids[3]
        ),
    )
    .unwrap();
    let chosen = [&ids[0], &ids[1], &ids[3], &ids[4]];
    let outputs = ["--outputs", "velodyne,stats"];
    let whole = tmp.path().join("whole");
    let mut c = relabel(&kitti, &whole);
    assert_eq!(code(&run(c.args(outputs).arg("--split").arg(&split))), 0);

    // Two shards into one folder: one by flags, one by the Indexed Job's
    // environment. Frame i of the sorted split goes to shard i % 2.
    let sharded = tmp.path().join("sharded");
    let written = || -> Vec<String> {
        let mut done: Vec<String> = std::fs::read_dir(sharded.join("velodyne"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().replace(".bin", ""))
            .collect();
        done.sort();
        done
    };
    let mut c = relabel(&kitti, &sharded);
    c.args(outputs).arg("--split").arg(&split);
    assert_eq!(
        code(&run(c.args(["--shard-index", "0", "--shard-count", "2"]))),
        0
    );
    assert_eq!(written(), vec![chosen[0].clone(), chosen[2].clone()]);
    let mut c = relabel(&kitti, &sharded);
    c.args(outputs).arg("--split").arg(&split);
    c.env("JOB_COMPLETION_INDEX", "1")
        .env("PLPP_SHARD_COUNT", "2");
    assert_eq!(code(&run(&mut c)), 0);
    assert_eq!(
        written(),
        chosen.map(|s| s.clone()).to_vec(),
        "together: the split"
    );
    let sh0 = json(&sharded.join("summary.shard-0-of-2.json"));
    let sh1 = json(&sharded.join("summary.shard-1-of-2.json"));
    for s in [&sh0, &sh1] {
        assert_eq!(s["frames"], 2);
        assert_eq!(s["frames_with_stats"], 2);
    }
    let count = |s: &serde_json::Value| s["before"]["all"]["count"].as_u64().unwrap();
    let whole_summary = json(&whole.join("summary.json"));
    assert_eq!(count(&sh0) + count(&sh1), count(&whole_summary));
    // Each frame's files are the unsharded run's, and pooling the shards'
    // statistics gives the unsharded summary.
    for id in chosen {
        for f in [format!("velodyne/{id}.bin"), format!("stats/{id}.json")] {
            assert!(
                std::fs::read(whole.join(&f)).unwrap() == std::fs::read(sharded.join(&f)).unwrap(),
                "{f}"
            );
        }
    }
    let mut c = relabel(&kitti, &sharded);
    let o = run(c.arg("--split").arg(&split).arg("--summary-only"));
    assert_eq!(code(&o), 0);
    assert_eq!(
        std::fs::read(sharded.join("summary.json")).unwrap(),
        std::fs::read(whole.join("summary.json")).unwrap()
    );
}

#[test]
fn the_40_kitti_frames_relabel_and_agree_with_eval_gdc() {
    let Some(k) = support::kitti("the_40_kitti_frames_relabel_and_agree_with_eval_gdc") else {
        return;
    };
    if !support::ort("the_40_kitti_frames_relabel_and_agree_with_eval_gdc") {
        return;
    }
    let kitti = k.join("odometry");
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = run(relabel(&kitti, &out).args(["--outputs", "velodyne,stereo_npy,stats"]));
    assert_eq!(code(&o), 0);
    let n = std::fs::read_dir(kitti.join("image_2")).unwrap().count();
    assert_eq!(std::fs::read_dir(out.join("velodyne")).unwrap().count(), n);
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["frames_evaluated"], n);
    let eval = eval_gdc(&kitti, &out.join("stereo_depth"));
    assert_eq!(summary["before"], eval["pooled"]["before"]);
    assert_eq!(summary["after"], eval["pooled"]["after"]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_remote_engine_writes_the_in_process_bytes() {
    if !support::ort("the_remote_engine_writes_the_in_process_bytes") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let kitti = tmp.path().join("kitti");
    dataset(&kitti, 6);
    // Batches of one, as the in-process engine runs; the second server
    // queues one request at most, so concurrent calls find it full.
    let a = support::start_tiny(|c| c.max_batch_size = 1).await;
    let b = support::start_tiny(|c| {
        c.max_batch_size = 1;
        c.queue_capacity = 1;
    })
    .await;
    let outputs = ["--outputs", "velodyne,depth_png,stereo_npy,stats"];
    let local = tmp.path().join("local");
    let remote = tmp.path().join("remote");
    let mut in_process = relabel(&kitti, &local);
    in_process.args(outputs);
    // Nothing listens on port 1: UNAVAILABLE, the next server is tried.
    let servers = format!("127.0.0.1:1,{},{}", a.grpc_addr, b.grpc_addr);
    let mut via_servers = relabel(&kitti, &remote);
    via_servers
        .args(outputs)
        .args(["--server", &servers, "--server-in-flight", "3"]);
    let (o1, o2) =
        tokio::task::spawn_blocking(move || (run(&mut in_process), run(&mut via_servers)))
            .await
            .unwrap();
    assert_eq!(code(&o1), 0);
    assert_eq!(code(&o2), 0);
    assert_same_tree(&local, &remote);
    let (ma, mb) = (
        support::metrics(a.http_addr).await,
        support::metrics(b.http_addr).await,
    );
    let runs = |m: &str| support::metric(m, "plpp_batch_size_count");
    assert!(runs(&ma) > 0.0 && runs(&mb) > 0.0, "both servers took work");
    assert_eq!(runs(&ma) + runs(&mb), 6.0, "one model run per frame");
    eprintln!(
        "refused by the small server: {}",
        support::metric(&mb, r#"plpp_dropped_total{reason="queue_full"}"#)
    );
}

/// A KITTI odometry sequence folder from the bundled frame (sequence 05,
/// frame 4) and its neighbouring sweeps: frames 4 and 5 have images (5
/// reuses 4's pair: only its scan and its neighbours differ).
fn sequence(dir: &Path) -> [&'static str; 2] {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/kitti");
    let bundled = data.join("sequences/05");
    for sub in ["image_2", "image_3", "velodyne"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    for f in ["poses.txt", "times.txt", "calib.txt"] {
        std::fs::copy(bundled.join(f), dir.join(f)).unwrap();
    }
    for e in std::fs::read_dir(bundled.join("velodyne")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.join("velodyne").join(e.file_name())).unwrap();
    }
    std::fs::copy(
        data.join("velodyne/050004.bin"),
        dir.join("velodyne/000004.bin"),
    )
    .unwrap();
    for id in ["000004", "000005"] {
        for cam in ["image_2", "image_3"] {
            std::fs::copy(
                data.join(format!("{cam}/050004.png")),
                dir.join(format!("{cam}/{id}.png")),
            )
            .unwrap();
        }
    }
    ["000004", "000005"]
}

#[test]
fn an_odometry_sequence_relabels_with_its_neighbours_sweeps_in_any_shard() {
    if !support::ort("an_odometry_sequence_relabels_with_its_neighbours_sweeps_in_any_shard") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("05");
    let ids = sequence(&seq);
    // The tiny model's depth is far from the truth: gates wide open, so
    // that the sweeps' landmarks reach GDC.
    let gates =
        r#"{"gate": 100.0, "sweeps": {"gate": 100, "consistency": null, "visibility": null}}"#;
    let outputs = ["--outputs", "depth_npy,stats"];
    let job = |out: &Path, extra: &[&str]| {
        let mut c = relabel_with(&seq, out, gates);
        c.args(outputs).args(extra);
        let o = run(&mut c);
        assert_eq!(code(&o), 0);
    };
    let whole = tmp.path().join("whole");
    job(&whole, &[]);
    let manifest = json(&whole.join("relabel.json"));
    assert!(
        manifest["sequence"]
            .as_str()
            .is_some_and(|s| s.starts_with("odometry sequence") && s.ends_with("window 9")),
        "{manifest}"
    );
    for id in ids {
        let stats = json(&whole.join(format!("stats/{id}.json")));
        let added = stats["gdc"]["sweep_landmarks"].as_u64().unwrap();
        assert!(added > 1000, "{id}: {added} sweep landmarks");
    }
    // Without neighbours (window 0) the corrected depth is another one.
    let alone = tmp.path().join("alone");
    job(&alone, &["--window", "0"]);
    let stats = json(&alone.join(format!("stats/{}.json", ids[0])));
    // (a zero count is left out of the diagnostics)
    assert_eq!(stats["gdc"]["sweep_landmarks"].as_u64().unwrap_or(0), 0);
    assert!(stats["gdc"]["landmarks_used"].as_u64().unwrap() > 0);
    let depth =
        |root: &Path, id: &str| std::fs::read(root.join(format!("depth/{id}.npy"))).unwrap();
    assert_ne!(depth(&whole, ids[0]), depth(&alone, ids[0]));
    // Each shard reads its frames' neighbours from the sequence: the
    // frames' files are the unsharded run's.
    let sharded = tmp.path().join("sharded");
    job(&sharded, &["--shard-index", "0", "--shard-count", "2"]);
    job(&sharded, &["--shard-index", "1", "--shard-count", "2"]);
    for id in ids {
        assert_eq!(depth(&whole, id), depth(&sharded, id), "{id}");
        for f in [
            format!("stats/{id}.json"),
            format!("stats/{id}.samples.bin"),
        ] {
            assert!(
                std::fs::read(whole.join(&f)).unwrap() == std::fs::read(sharded.join(&f)).unwrap(),
                "{f}"
            );
        }
    }
}
