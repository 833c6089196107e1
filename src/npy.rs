//! A bounded `.npy` reader for 2-D float arrays.
//!
//! Invariant: nothing is allocated for the array before its header has been
//! checked against the bytes actually received. The header's shape is a
//! claim; the data that follows is the proof, so a 200-byte file claiming
//! `(200000, 200000)` is refused by comparing lengths, never by trying to
//! allocate 160 GB. Every error names the field and what exactly is wrong.

use crate::error::{Error, Result};

/// Element types accepted for depth maps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Dtype {
    F32,
    F64,
}

impl Dtype {
    fn size(self) -> usize {
        match self {
            Dtype::F32 => 4,
            Dtype::F64 => 8,
        }
    }
}

/// A parsed header and the data bytes it describes.
#[derive(Debug)]
pub(crate) struct Npy<'a> {
    /// (rows, columns).
    pub shape: (usize, usize),
    pub dtype: Dtype,
    pub fortran_order: bool,
    pub data: &'a [u8],
}

const MAGIC: &[u8] = b"\x93NUMPY";

/// Longest header accepted; numpy itself writes a few hundred bytes at most.
const MAX_HEADER: usize = 1 << 16;

/// Parses the header of `bytes` and checks that exactly the data it
/// describes follows.
pub(crate) fn parse<'a>(field: &str, bytes: &'a [u8]) -> Result<Npy<'a>> {
    let bad = |why: String| Error::invalid(field, format!("not a valid .npy: {why}"));
    if !bytes.starts_with(MAGIC) {
        return Err(bad("missing the \\x93NUMPY magic".into()));
    }
    let (major, rest) = match bytes.get(6..8) {
        Some(v) => (v[0], &bytes[8..]),
        None => return Err(bad("truncated before the version".into())),
    };
    let (header_len, rest) = match major {
        1 => match rest.get(..2) {
            Some(l) => (u16::from_le_bytes([l[0], l[1]]) as usize, &rest[2..]),
            None => return Err(bad("truncated before the header length".into())),
        },
        2 | 3 => match rest.get(..4) {
            Some(l) => (
                u32::from_le_bytes([l[0], l[1], l[2], l[3]]) as usize,
                &rest[4..],
            ),
            None => return Err(bad("truncated before the header length".into())),
        },
        v => return Err(bad(format!("format version {v} is not 1, 2 or 3"))),
    };
    if header_len > MAX_HEADER {
        return Err(bad(format!(
            "header of {header_len} bytes is longer than {MAX_HEADER}"
        )));
    }
    let header = rest.get(..header_len).ok_or_else(|| {
        bad(format!(
            "header says {header_len} bytes but only {} follow",
            rest.len()
        ))
    })?;
    let header = std::str::from_utf8(header).map_err(|_| bad("header is not text".into()))?;
    let data = &rest[header_len..];

    let descr = dict_value(header, "descr").ok_or_else(|| bad("header has no 'descr'".into()))?;
    let dtype = match descr.trim().trim_matches(|c| c == '\'' || c == '"') {
        "<f4" | "f4" | "float32" => Dtype::F32,
        "<f8" | "f8" | "float64" => Dtype::F64,
        other => {
            return Err(bad(format!(
                "element type '{other}' is not little-endian float32 ('<f4') or float64 ('<f8')"
            )))
        }
    };
    let fortran = dict_value(header, "fortran_order")
        .ok_or_else(|| bad("header has no 'fortran_order'".into()))?;
    let fortran_order = match fortran.trim() {
        "False" => false,
        "True" => true,
        other => return Err(bad(format!("fortran_order '{other}' is not True or False"))),
    };
    let shape_text =
        dict_value(header, "shape").ok_or_else(|| bad("header has no 'shape'".into()))?;
    let dims = parse_shape(shape_text).ok_or_else(|| {
        bad(format!(
            "shape '{}' is not a tuple of whole numbers",
            shape_text.trim()
        ))
    })?;
    let shape = match dims.as_slice() {
        [h, w] => (*h, *w),
        other => {
            return Err(bad(format!(
                "shape has {} dimensions; a depth map has 2 (height, width)",
                other.len()
            )))
        }
    };
    if shape.0 == 0 || shape.1 == 0 {
        return Err(Error::invalid(
            field,
            format!("empty array of shape ({}, {})", shape.0, shape.1),
        ));
    }
    let want = shape
        .0
        .checked_mul(shape.1)
        .and_then(|n| n.checked_mul(dtype.size()));
    if want != Some(data.len()) {
        return Err(bad(format!(
            "shape ({}, {}) of {} needs {} data bytes but {} follow the header",
            shape.0,
            shape.1,
            descr.trim(),
            want.map_or_else(|| "more than 2^64".to_string(), |n| n.to_string()),
            data.len()
        )));
    }
    Ok(Npy {
        shape,
        dtype,
        fortran_order,
        data,
    })
}

impl Npy<'_> {
    /// The values as f32 in row-major order (a Fortran-order array is
    /// transposed into place).
    pub(crate) fn to_f32_row_major(&self) -> Vec<f32> {
        let values: Vec<f32> = match self.dtype {
            Dtype::F32 => self
                .data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::F64 => self
                .data
                .chunks_exact(8)
                .map(|c| {
                    f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32
                })
                .collect(),
        };
        if !self.fortran_order {
            return values;
        }
        let (h, w) = self.shape;
        let mut out = vec![0.0; values.len()];
        for c in 0..w {
            for r in 0..h {
                out[r * w + c] = values[c * h + r];
            }
        }
        out
    }
}

/// The raw text of `key`'s value in a Python dict literal: up to the next
/// top-level comma or the closing brace.
fn dict_value<'h>(header: &'h str, key: &str) -> Option<&'h str> {
    let start = ["'", "\""].iter().find_map(|q| {
        header
            .find(&format!("{q}{key}{q}"))
            .map(|i| i + key.len() + 2)
    })?;
    let after = header[start..].trim_start().strip_prefix(':')?;
    let mut depth = 0i32;
    for (i, ch) in after.char_indices() {
        match ch {
            '(' | '[' => depth += 1,
            ')' | ']' => depth -= 1,
            ',' | '}' if depth == 0 => return Some(&after[..i]),
            _ => {}
        }
    }
    None
}

/// `(3, 4)`, `(3,)`, `()` as whole numbers.
fn parse_shape(text: &str) -> Option<Vec<usize>> {
    let inner = text.trim().strip_prefix('(')?.strip_suffix(')')?;
    inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().ok())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(header: &str, data: &[u8]) -> Vec<u8> {
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(data);
        out
    }

    fn reason(bytes: &[u8]) -> String {
        parse("depth", bytes).unwrap_err().to_string()
    }

    #[test]
    fn a_huge_claimed_shape_is_refused_by_length_without_allocating() {
        let b = npy(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (200000, 200000), }",
            &[0; 16],
        );
        let e = reason(&b);
        assert!(
            e.contains("depth") && e.contains("160000000000") && e.contains("16 follow"),
            "{e}"
        );
        let b = npy(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (18446744073709551615, 3), }",
            &[],
        );
        assert!(reason(&b).contains("more than 2^64"));
    }

    #[test]
    fn each_defect_gets_its_own_reason() {
        let ok = "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 2), }";
        assert!(reason(b"garbage").contains("magic"));
        assert!(reason(b"\x93NUMPY\x09\x00").contains("version 9"));
        assert!(reason(b"\x93NUMPY\x01").contains("truncated"));
        let mut b = npy(ok, &[0; 8]);
        b[8] = 0xff;
        b[9] = 0x00;
        assert!(reason(&b).contains("only"), "{}", reason(&b));
        assert!(reason(&npy(&ok.replace("<f4", "<i2"), &[0; 4])).contains("'<i2'"));
        assert!(reason(&npy(&ok.replace("<f4", ">f4"), &[0; 8])).contains("'>f4'"));
        assert!(reason(&npy(&ok.replace("(1, 2)", "(2,)"), &[0; 8])).contains("1 dimensions"));
        assert!(reason(&npy(&ok.replace("(1, 2)", "(0, 2)"), &[])).contains("empty"));
        assert!(reason(&npy(&ok.replace("(1, 2)", "(a, 2)"), &[0; 8])).contains("whole numbers"));
        assert!(reason(&npy(&ok.replace("False", "Maybe"), &[0; 8])).contains("Maybe"));
        assert!(reason(&npy("{'descr': '<f4', 'shape': (1, 2), }", &[0; 8])).contains("fortran"));
        assert!(reason(&npy(ok, &[0; 9])).contains("9 follow"));
    }

    #[test]
    fn fortran_order_and_float64_decode_to_row_major_f32() {
        // 2x3 matrix [[1,2,3],[4,5,6]] stored column by column.
        let data: Vec<u8> = [1.0f64, 4.0, 2.0, 5.0, 3.0, 6.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let b = npy(
            "{'descr': '<f8', 'fortran_order': True, 'shape': (2, 3), }",
            &data,
        );
        let a = parse("depth", &b).unwrap();
        assert_eq!(a.shape, (2, 3));
        assert_eq!(a.to_f32_row_major(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }
}
