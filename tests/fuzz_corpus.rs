//! The fuzz targets (`plpp::fuzz`) in CI: every file of the seed corpus
//! (`fuzz/corpus/TARGET/`) and of the findings kept as regressions
//! (`fuzz/regressions/TARGET/`), then a fixed, seeded set of mutations of
//! the seeds. A panic fails the test; an abort fails the test binary. The
//! long coverage-guided runs are `fuzz/run.sh` (fuzz/README.md).
//!
//! `PLPP_WRITE_SEEDS=1 cargo test --test fuzz_corpus` rewrites the seeds
//! from the synthetic scene (they are committed; the output is
//! deterministic).

use std::path::{Path, PathBuf};

use base64::Engine as _;
use plpp::api::proto as pb;
use prost::Message;

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz")
}

fn files(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out: Vec<_> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.is_file())
                .map(|p| {
                    let b = std::fs::read(&p).unwrap();
                    (p, b)
                })
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

/// xorshift64*: the mutations are the same on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const INTERESTING: &[u32] = &[
    0,
    1,
    0x7f,
    0x80,
    0xff,
    0x7fff,
    0xffff,
    0x7fff_ffff,
    0xffff_ffff,
];

/// One AFL-style havoc step or a few: bit flips, byte sets, interesting
/// integers, inserted and deleted runs, and splices with another seed.
fn mutate(rng: &mut Rng, seed: &[u8], other: &[u8]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let len = b.len();
        match rng.below(7) {
            0 if len > 0 => {
                let i = rng.below(len);
                b[i] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let i = rng.below(len);
                b[i] = rng.next() as u8;
            }
            2 if len >= 4 => {
                let i = rng.below(len - 3);
                let v = INTERESTING[rng.below(INTERESTING.len())];
                b[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
            3 => {
                let i = rng.below(len + 1);
                let n = 1 + rng.below(16);
                let fill = rng.next() as u8;
                b.splice(i..i, std::iter::repeat_n(fill, n));
            }
            4 if len > 0 => {
                let i = rng.below(len);
                let n = (1 + rng.below(64)).min(len - i);
                b.drain(i..i + n);
            }
            5 if !other.is_empty() => {
                let cut = rng.below(len + 1);
                let from = rng.below(other.len());
                b.truncate(cut);
                b.extend_from_slice(&other[from..]);
            }
            _ if len > 0 => {
                // an ASCII digit or separator: text formats
                let i = rng.below(len);
                b[i] = b"0123456789.-e: \n{}\","[rng.below(20)];
            }
            _ => b.push(rng.next() as u8),
        }
    }
    b
}

/// Mutations tried per seed file in CI.
const MUTATIONS_PER_SEED: usize = 3000;

#[test]
fn fuzz_targets_survive_the_corpus_and_its_mutations() {
    if std::env::var_os("PLPP_WRITE_SEEDS").is_some() {
        write_seeds();
    }
    for (name, target) in plpp::fuzz::TARGETS {
        let seeds = files(&fuzz_dir().join("corpus").join(name));
        assert!(!seeds.is_empty(), "no seed corpus for {name}");
        let mut ok = 0;
        for (path, bytes) in &seeds {
            if target(bytes).is_ok() {
                ok += 1;
            }
            eprintln!("{name}: seed {} replayed", path.display());
        }
        // Every target has at least one seed that is a valid request, so
        // the mutations start from inputs that reach deep into the parser.
        assert!(ok > 0, "{name}: no seed is accepted");
        for (path, bytes) in files(&fuzz_dir().join("regressions").join(name)) {
            let _ = target(&bytes);
            eprintln!("{name}: regression {} replayed", path.display());
        }
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15 ^ name.len() as u64);
        let mut accepted = 0;
        for (i, (_, seed)) in seeds.iter().enumerate() {
            let other = &seeds[(i + 1) % seeds.len()].1;
            for _ in 0..MUTATIONS_PER_SEED {
                if target(&mutate(&mut rng, seed, other)).is_ok() {
                    accepted += 1;
                }
            }
        }
        eprintln!(
            "{name}: {} mutations, {accepted} accepted",
            seeds.len() * MUTATIONS_PER_SEED
        );
    }
}

/// A multipart body of `(name, file name, bytes)` parts.
fn multipart(parts: &[(&str, Option<&str>, &[u8])]) -> Vec<u8> {
    let b = plpp::fuzz::BOUNDARY;
    let mut out = Vec::new();
    for (name, file, bytes) in parts {
        out.extend_from_slice(format!("--{b}\r\n").as_bytes());
        match file {
            Some(f) => out.extend_from_slice(
                format!("Content-Disposition: form-data; name=\"{name}\"; filename=\"{f}\"\r\nContent-Type: application/octet-stream\r\n\r\n").as_bytes(),
            ),
            None => out.extend_from_slice(
                format!("Content-Disposition: form-data; name=\"{name}\"\r\n\r\n").as_bytes(),
            ),
        }
        out.extend_from_slice(bytes);
        out.extend_from_slice(b"\r\n");
    }
    out.extend_from_slice(format!("--{b}--\r\n").as_bytes());
    out
}

fn prefixed(first: u8, body: &[u8]) -> Vec<u8> {
    let mut v = vec![first];
    v.extend_from_slice(body);
    v
}

fn write_seeds() {
    let f = plpp::synthetic::render_frame(64, 64).unwrap();
    let left = f.left.to_png().unwrap();
    let right = f.right.to_png().unwrap();
    let mut jpeg = Vec::new();
    image::RgbImage::from_raw(64, 64, f.left.data.clone())
        .unwrap()
        .write_to(
            &mut std::io::Cursor::new(&mut jpeg),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
    // a few hundred points keep the scan seeds small
    let scan: Vec<u8> = f.scan_bytes().into_iter().take(16 * 300).collect();
    let depth_png = f.truth.to_png16().unwrap();
    let depth_npy = f.truth.to_npy();
    let calib = plpp::kitti::parse_object_calib("calib", &f.calib).unwrap();
    let structured = serde_json::json!({
        "fu": calib.fu, "fv": calib.fv, "cu": calib.cu, "cv": calib.cv,
        "bx": calib.bx(), "by": calib.by(), "baseline": calib.baseline,
        "velo_to_rect": calib.velo_to_rect.iter().flatten().collect::<Vec<_>>(),
    });
    let options = br#"{"simulate_beams":4,"outputs":{"cloud":true}}"#;
    let b64 = |b: &[u8]| base64::engine::general_purpose::STANDARD.encode(b);
    let mut float32 = vec![64u8, 0, 64, 0];
    float32.extend(f.truth.data.iter().flat_map(|v| v.to_le_bytes()));

    let estimate = pb::EstimateRequest {
        left: Some(pb::Image {
            kind: Some(pb::image::Kind::Encoded(left.clone())),
        }),
        right: Some(pb::Image {
            kind: Some(pb::image::Kind::Encoded(right.clone())),
        }),
        calib: Some(pb::Calibration {
            kind: Some(pb::calibration::Kind::KittiText(f.calib.clone())),
        }),
        lidar: Some(pb::Lidar {
            kind: Some(pb::lidar::Kind::Points(scan.clone())),
        }),
        ..Default::default()
    };
    let correct = pb::CorrectRequest {
        depth: Some(pb::DepthMap {
            data: depth_npy.clone(),
            ..Default::default()
        }),
        calib: Some(pb::Calibration {
            kind: Some(pb::calibration::Kind::KittiText(f.calib.clone())),
        }),
        lidar: Some(pb::Lidar {
            kind: Some(pb::lidar::Kind::Points(scan.clone())),
        }),
        ..Default::default()
    };
    let seeds: Vec<(&str, &str, Vec<u8>)> = vec![
        ("calib_text", "kitti.txt", f.calib.clone().into_bytes()),
        (
            "calib_json",
            "structured.json",
            structured.to_string().into(),
        ),
        (
            "calib_json",
            "text.json",
            serde_json::Value::String(f.calib.clone())
                .to_string()
                .into(),
        ),
        ("scan", "four_beams.bin", prefixed(2, &scan)),
        ("scan", "all_beams.bin", prefixed(0, &scan)),
        ("depth", "depth.png", depth_png.clone()),
        ("depth", "depth.npy", depth_npy.clone()),
        ("depth", "float32.raw", float32),
        ("image", "left.png", left.clone()),
        ("image", "left.jpg", jpeg),
        (
            "multipart",
            "estimate.form",
            prefixed(
                0,
                &multipart(&[
                    ("left", Some("l.png"), &left),
                    ("right", Some("r.png"), &right),
                    ("calib", Some("c.txt"), f.calib.as_bytes()),
                    ("lidar", Some("s.bin"), &scan),
                    ("options", None, options),
                ]),
            ),
        ),
        (
            "multipart",
            "correct.form",
            prefixed(
                1,
                &multipart(&[
                    ("depth", Some("d.npy"), &depth_npy),
                    ("calib", None, structured.to_string().as_bytes()),
                    ("lidar", Some("s.bin"), &scan),
                ]),
            ),
        ),
        (
            "rest_json",
            "estimate.json",
            prefixed(
                0,
                serde_json::json!({
                    "left": b64(&left), "right": b64(&right), "calib": f.calib,
                    "lidar": b64(&scan), "options": {"simulate_beams": 4},
                })
                .to_string()
                .as_bytes(),
            ),
        ),
        (
            "rest_json",
            "correct.json",
            prefixed(
                1,
                serde_json::json!({
                    "depth": b64(&depth_png), "calib": structured,
                    "lidar": b64(&scan),
                    "left": {"width": 64, "height": 64, "rgb": b64(&f.left.data)},
                })
                .to_string()
                .as_bytes(),
            ),
        ),
        (
            "protobuf",
            "estimate.pb",
            prefixed(0, &estimate.encode_to_vec()),
        ),
        (
            "protobuf",
            "correct.pb",
            prefixed(1, &correct.encode_to_vec()),
        ),
    ];
    for (target, file, bytes) in seeds {
        let dir = fuzz_dir().join("corpus").join(target);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(file), bytes).unwrap();
    }
}
