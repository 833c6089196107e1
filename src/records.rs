//! Files and messages of fixed-size records of little-endian float32
//! values: KITTI scans (x, y, z, reflectance per point) and the relabel
//! job's evaluated pixels (stereo, corrected, reference per pixel).

use crate::error::{Error, Result};

/// Decodes `bytes` as records of `N` little-endian float32 values; an
/// error naming `field` when the length is not a whole number of records
/// (`what` names a record: "point", "pixel").
pub(crate) fn decode_f32_records<const N: usize>(
    field: &str,
    bytes: &[u8],
    what: &str,
) -> Result<Vec<[f32; N]>> {
    let size = 4 * N;
    if bytes.len() % size != 0 {
        return Err(Error::invalid(
            field,
            format!(
                "{} bytes is not a multiple of {size} ({N} float32 per {what})",
                bytes.len()
            ),
        ));
    }
    Ok(bytes
        .chunks_exact(size)
        .map(|c| {
            std::array::from_fn(|i| {
                f32::from_le_bytes([c[4 * i], c[4 * i + 1], c[4 * i + 2], c[4 * i + 3]])
            })
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whole_records_only() {
        let bytes: Vec<u8> = (1..=6u8).flat_map(|v| f32::from(v).to_le_bytes()).collect();
        let r: Vec<[f32; 3]> = decode_f32_records("f", &bytes, "pixel").unwrap();
        assert_eq!(r, [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        let e = decode_f32_records::<4>("scan", &bytes, "point").unwrap_err();
        assert_eq!(
            e.to_string(),
            Error::invalid(
                "scan",
                "24 bytes is not a multiple of 16 (4 float32 per point)"
            )
            .to_string()
        );
    }
}
