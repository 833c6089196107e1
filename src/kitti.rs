//! KITTI file formats: calibration files (object benchmark and raw),
//! Velodyne `.bin` scans, and dataset folders in the object layout.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::camera::Calibration;
use crate::error::{Error, Result};
use crate::lidar::Scan;

/// `key: numbers` lines of a KITTI calibration file. Values are parsed only
/// when asked for, so non-numeric lines (`calib_time: ...`) do no harm.
struct KeyValues<'a> {
    source: &'a str,
    entries: HashMap<&'a str, &'a str>,
}

impl<'a> KeyValues<'a> {
    fn parse(source: &'a str, text: &'a str) -> Self {
        let entries = text
            .lines()
            .filter_map(|line| line.split_once(':'))
            .map(|(k, v)| (k.trim(), v.trim()))
            .collect();
        KeyValues { source, entries }
    }

    fn has(&self, key: &str) -> bool {
        self.entries.contains_key(key)
    }

    /// Checks the 3x4 matrices of `keys` that are present: unused keys
    /// are optional, but a damaged file is not half read.
    fn check_optional_3x4(&self, keys: &[&str]) -> Result<()> {
        for key in keys {
            if self.has(key) {
                self.numbers::<12>(key)?;
            }
        }
        Ok(())
    }

    fn numbers<const N: usize>(&self, key: &str) -> Result<[f64; N]> {
        let field = || format!("{}: {}", self.source, key);
        let raw = self
            .entries
            .get(key)
            .ok_or_else(|| Error::invalid(field(), "missing key"))?;
        let mut out = [0.0; N];
        let mut count = 0;
        for tok in raw.split_whitespace() {
            let v: f64 = tok
                .parse()
                .map_err(|_| Error::invalid(field(), format!("not a number: {tok:?}")))?;
            if !v.is_finite() {
                return Err(Error::invalid(field(), format!("non-finite value {tok}")));
            }
            if count < N {
                out[count] = v;
            }
            count += 1;
        }
        if count != N {
            return Err(Error::invalid(
                field(),
                format!("expected {N} numbers, got {count}"),
            ));
        }
        Ok(out)
    }
}

/// The `N` numbers of one `key: numbers` line of a KITTI calibration text
/// (errors name `source` and the key).
pub(crate) fn key_numbers<const N: usize>(source: &str, text: &str, key: &str) -> Result<[f64; N]> {
    KeyValues::parse(source, text).numbers::<N>(key)
}

/// Parses a KITTI object-benchmark calibration (`P2`, `P3`, `R0_rect`,
/// `Tr_velo_to_cam`; `P0`, `P1`, `Tr_imu_to_velo` optional). `source`
/// names the file.
pub fn parse_object_calib(source: &str, text: &str) -> Result<Calibration> {
    let kv = KeyValues::parse(source, text);
    kv.check_optional_3x4(&["P0", "P1", "Tr_imu_to_velo"])?;
    let r0 = if kv.has("R0_rect") {
        kv.numbers::<9>("R0_rect")?
    } else {
        return Err(Error::invalid(format!("{source}: R0_rect"), "missing key"));
    };
    Calibration::from_matrices(
        source,
        &kv.numbers::<12>("P2")?,
        &kv.numbers::<12>("P3")?,
        &r0,
        &kv.numbers::<12>("Tr_velo_to_cam")?,
    )
}

/// Parses a KITTI odometry sequence's `calib.txt` (`P2`, `P3`, and `Tr`,
/// velodyne to rectified camera 0; `P0`, `P1` checked when present). The
/// odometry images are rectified already and `Tr` maps into the rectified
/// frame, so `R0_rect` is the identity (as `../shared`'s converted
/// calibrations have it).
pub fn parse_odometry_calib(source: &str, text: &str) -> Result<Calibration> {
    let kv = KeyValues::parse(source, text);
    kv.check_optional_3x4(&["P0", "P1"])?;
    let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    Calibration::from_matrices(
        source,
        &kv.numbers::<12>("P2")?,
        &kv.numbers::<12>("P3")?,
        &identity,
        &kv.numbers::<12>("Tr")?,
    )
}

/// Parses KITTI raw calibration: `calib_cam_to_cam.txt` (`P_rect_02`,
/// `P_rect_03`, `R_rect_00`) and `calib_velo_to_cam.txt` (`R`, `T`).
pub fn parse_raw_calib(cam_to_cam: &str, velo_to_cam: &str) -> Result<Calibration> {
    let cam = KeyValues::parse("calib_cam_to_cam.txt", cam_to_cam);
    let velo = KeyValues::parse("calib_velo_to_cam.txt", velo_to_cam);
    let r = velo.numbers::<9>("R")?;
    let t = velo.numbers::<3>("T")?;
    let tr = [
        r[0], r[1], r[2], t[0], r[3], r[4], r[5], t[1], r[6], r[7], r[8], t[2],
    ];
    Calibration::from_matrices(
        "calib_cam_to_cam.txt",
        &cam.numbers::<12>("P_rect_02")?,
        &cam.numbers::<12>("P_rect_03")?,
        &cam.numbers::<9>("R_rect_00")?,
        &tr,
    )
}

/// Reads and parses an object-format calibration file.
pub fn read_object_calib(path: &Path) -> Result<Calibration> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_object_calib(&path.display().to_string(), &text)
}

/// Decodes a KITTI `.bin` scan (little-endian float32 x, y, z, reflectance).
/// Points with a non-finite coordinate are dropped and counted in the scan.
pub fn decode_scan(field: &str, bytes: &[u8]) -> Result<Scan> {
    let all: Vec<[f32; 4]> = crate::records::decode_f32_records(field, bytes, "point")?;
    let n = all.len();
    let points: Vec<[f32; 4]> = all
        .into_iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .collect();
    let dropped = n - points.len();
    Ok(Scan {
        points,
        dropped_non_finite: dropped,
    })
}

/// Encodes points as a KITTI `.bin` scan.
pub fn encode_scan(points: &[[f32; 4]]) -> Vec<u8> {
    let mut out = Vec::with_capacity(points.len() * 16);
    for p in points {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// Reads a `.bin` scan file.
pub fn read_scan(path: &Path) -> Result<Scan> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode_scan(&path.display().to_string(), &bytes)
}

/// Writes a `.bin` scan file.
pub fn write_scan(path: &Path, points: &[[f32; 4]]) -> Result<()> {
    std::fs::write(path, encode_scan(points)).map_err(|e| Error::io(path, e))
}

/// A dataset folder in the KITTI object layout (`image_2`, `image_3`,
/// `velodyne`, `calib`).
#[derive(Clone, Debug)]
pub struct Dataset {
    pub root: PathBuf,
}

/// The files of one frame.
#[derive(Clone, Debug)]
pub struct FramePaths {
    pub id: String,
    pub left: PathBuf,
    pub right: PathBuf,
    pub velodyne: PathBuf,
    pub calib: PathBuf,
}

impl Dataset {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Dataset { root: root.into() }
    }

    /// Frame ids: the stems of `image_2/*.png`, sorted.
    pub fn frame_ids(&self) -> Result<Vec<String>> {
        let dir = self.root.join("image_2");
        let rd = std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))?;
        let mut ids: Vec<String> = rd
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let p = e.path();
                let ext = p.extension()?.to_str()?.to_ascii_lowercase();
                if ext == "png" || ext == "jpg" || ext == "jpeg" {
                    Some(p.file_stem()?.to_str()?.to_string())
                } else {
                    None
                }
            })
            .collect();
        ids.sort();
        Ok(ids)
    }

    /// The paths of frame `id` (they may not exist; readers say so).
    pub fn frame(&self, id: &str) -> FramePaths {
        let left = find_image(&self.root.join("image_2"), id);
        let right = find_image(&self.root.join("image_3"), id);
        FramePaths {
            id: id.to_string(),
            left,
            right,
            velodyne: self.root.join("velodyne").join(format!("{id}.bin")),
            calib: self.root.join("calib").join(format!("{id}.txt")),
        }
    }
}

fn find_image(dir: &Path, id: &str) -> PathBuf {
    for ext in ["png", "jpg", "jpeg"] {
        let p = dir.join(format!("{id}.{ext}"));
        if p.exists() {
            return p;
        }
    }
    dir.join(format!("{id}.png"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The odometry `calib.txt` of the bundled sequence gives the
    /// calibration of its frame's object-format file (converted with
    /// `R0_rect` = I and `Tr_velo_to_cam` = `Tr`).
    #[test]
    fn odometry_calib_is_the_converted_object_calib() {
        let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/kitti");
        let text = std::fs::read_to_string(data.join("sequences/05/calib.txt")).unwrap();
        let odometry = parse_odometry_calib("calib.txt", &text).unwrap();
        let object = read_object_calib(&data.join("calib/050004.txt")).unwrap();
        assert_eq!(odometry, object);
        let no_tr = text
            .lines()
            .filter(|l| !l.starts_with("Tr"))
            .collect::<Vec<_>>()
            .join("\n");
        match parse_odometry_calib("calib.txt", &no_tr) {
            Err(Error::Invalid { field, .. }) => assert!(field.contains("Tr"), "{field}"),
            other => panic!("{other:?}"),
        }
    }

    const OBJECT: &str = "P0: 7.215377e+02 0 6.095593e+02 0 0 7.215377e+02 1.72854e+02 0 0 0 1 0
P1: 7.215377e+02 0 6.095593e+02 -3.875744e+02 0 7.215377e+02 1.72854e+02 0 0 0 1 0
P2: 7.215377e+02 0 6.095593e+02 4.485728e+01 0 7.215377e+02 1.72854e+02 2.163791e-01 0 0 1 2.745884e-03
P3: 7.215377e+02 0 6.095593e+02 -3.395242e+02 0 7.215377e+02 1.72854e+02 2.199936e+00 0 0 1 2.729905e-03
R0_rect: 9.999239e-01 9.83776e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
Tr_velo_to_cam: 7.533745e-03 -9.999714e-01 -6.16602e-04 -4.069766e-03 1.480249e-02 7.280733e-04 -9.998902e-01 -7.631618e-02 9.998621e-01 7.52379e-03 1.480755e-02 -2.717806e-01
Tr_imu_to_velo: 1 0 0 0 0 1 0 0 0 0 1 0
";

    fn err(text: &str) -> String {
        parse_object_calib("f.txt", text).unwrap_err().to_string()
    }

    #[test]
    fn object_calib_parses() {
        let c = parse_object_calib("f.txt", OBJECT).unwrap();
        assert!((c.baseline - 0.532725).abs() < 1e-5, "{}", c.baseline);
        assert_eq!(c.cu, 609.5593);
    }

    #[test]
    fn object_calib_needs_only_what_it_uses() {
        let text: String = OBJECT
            .lines()
            .filter(|l| !(l.starts_with("P0") || l.starts_with("P1") || l.starts_with("Tr_imu")))
            .map(|l| format!("{l}\n"))
            .collect();
        let c = parse_object_calib("f.txt", &text).unwrap();
        assert_eq!(c, parse_object_calib("f.txt", OBJECT).unwrap());
        // Present but damaged still fails.
        let e = err(&OBJECT.replace("P0: 7.215377e+02 ", "P0: "));
        assert!(e.contains("P0"), "{e}");
    }

    #[test]
    fn object_calib_missing_key() {
        let text: String = OBJECT
            .lines()
            .filter(|l| !l.starts_with("Tr_velo_to_cam"))
            .map(|l| format!("{l}\n"))
            .collect();
        let e = err(&text);
        assert!(
            e.contains("f.txt") && e.contains("Tr_velo_to_cam") && e.contains("missing"),
            "{e}"
        );
    }

    #[test]
    fn object_calib_wrong_count() {
        let e = err(&OBJECT.replace("R0_rect: 9.999239e-01 ", "R0_rect: "));
        assert!(
            e.contains("R0_rect") && e.contains("expected 9 numbers, got 8"),
            "{e}"
        );
    }

    #[test]
    fn object_calib_non_finite() {
        let e = err(&OBJECT.replace(
            "P2: 7.215377e+02 0 6.095593e+02 4.485728e+01",
            "P2: 7.215377e+02 0 nan 4.485728e+01",
        ));
        assert!(e.contains("P2") && e.contains("non-finite"), "{e}");
        let e = err(&OBJECT.replace(
            "P2: 7.215377e+02 0 6.095593e+02 4.485728e+01",
            "P2: 7.215377e+02 0 abc 4.485728e+01",
        ));
        assert!(e.contains("P2") && e.contains("not a number"), "{e}");
    }

    #[test]
    fn object_calib_bad_focal_and_baseline() {
        let e = err(&OBJECT.replace("P2: 7.215377e+02", "P2: -7.215377e+02"));
        assert!(e.contains("P2") && e.contains("fu"), "{e}");
        let e = err(&OBJECT.replace("-3.395242e+02", "3.395242e+02"));
        assert!(e.contains("baseline"), "{e}");
    }

    #[test]
    fn raw_calib_parses_and_matches_object() {
        let cam = "calib_time: 09-Jan-2012 13:57:47
P_rect_02: 7.215377e+02 0 6.095593e+02 4.485728e+01 0 7.215377e+02 1.72854e+02 2.163791e-01 0 0 1 2.745884e-03
P_rect_03: 7.215377e+02 0 6.095593e+02 -3.395242e+02 0 7.215377e+02 1.72854e+02 2.199936e+00 0 0 1 2.729905e-03
R_rect_00: 9.999239e-01 9.83776e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
";
        let velo = "calib_time: 15-Mar-2012 11:37:16
R: 7.533745e-03 -9.999714e-01 -6.16602e-04 1.480249e-02 7.280733e-04 -9.998902e-01 9.998621e-01 7.52379e-03 1.480755e-02
T: -4.069766e-03 -7.631618e-02 -2.717806e-01
";
        let raw = parse_raw_calib(cam, velo).unwrap();
        let obj = parse_object_calib("f.txt", OBJECT).unwrap();
        assert_eq!(raw, obj);
        let e = parse_raw_calib(cam, "R: 1 0 0 0 1 0 0 0 1\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("calib_velo_to_cam.txt") && e.contains("T") && e.contains("missing"),
            "{e}"
        );
    }

    #[test]
    fn scan_round_trip_and_errors() {
        let pts = vec![[1.0f32, 2.0, 3.0, 0.5], [-4.0, 5.5, 0.25, 0.0]];
        let bytes = encode_scan(&pts);
        assert_eq!(bytes.len(), 32);
        let scan = decode_scan("lidar", &bytes).unwrap();
        assert_eq!(scan.points, pts);
        let e = decode_scan("lidar", &bytes[..30]).unwrap_err().to_string();
        assert!(e.contains("lidar") && e.contains("multiple of 16"), "{e}");
        let mut with_nan = pts.clone();
        with_nan.push([f32::NAN, 0.0, 0.0, 0.0]);
        with_nan.push([0.0, f32::INFINITY, 0.0, 0.0]);
        let scan = decode_scan("lidar", &encode_scan(&with_nan)).unwrap();
        assert_eq!(scan.points, pts);
        assert_eq!(scan.dropped_non_finite, 2);
    }
}
