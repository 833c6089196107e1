//! Each frame's recording sequence, which the per-sequence tables
//! ([`super::sequences`]) and the cross-validation ([`super::cv`]) group
//! frames by, and its number in the sequence, where its other sweeps are
//! read: from a dataset's `frames.csv` when it has one, else from the
//! frame id (KITTI odometry ids `SSFFFF`). One table serves both.

use std::collections::BTreeMap;

use crate::error::{Error, Result};

/// The sequence of each frame id: from `frames.csv` (`id,sequence,...`,
/// as `../shared/kitti/odometry` has it) when given, else the id's first
/// two characters (KITTI odometry ids `SSFFFF`).
pub fn sequences_of(ids: &[String], frames_csv: Option<&str>) -> Result<Vec<String>> {
    let table = match frames_csv {
        None => BTreeMap::new(),
        Some(text) => sequence_table(text)?,
    };
    ids.iter()
        .map(|id| match table.get(id) {
            Some((s, _)) => Ok(s.clone()),
            None if frames_csv.is_some() => Err(Error::invalid(
                "frames.csv",
                format!("frame {id} is not listed"),
            )),
            None => Ok(id.chars().take(2).collect()),
        })
        .collect()
}

/// Frame `id`'s sequence and number in it: `frames.csv`'s `sequence` and
/// `frame` columns when given and listing it, else the id read as
/// `SSFFFF`.
pub fn sequence_frame(id: &str, frames_csv: Option<&str>) -> Result<(String, usize)> {
    if let Some(text) = frames_csv {
        if let Some((s, Some(f))) = sequence_table(text)?.remove(id) {
            return Ok((s, f));
        }
    }
    let bad = || {
        Error::invalid(
            "sweeps",
            format!("frame id {id:?} is not SSFFFF (sequence, frame) and frames.csv does not list its frame"),
        )
    };
    if id.len() != 6 || !id.is_ascii() {
        return Err(bad());
    }
    let frame = id[2..].parse().map_err(|_| bad())?;
    Ok((id[..2].to_string(), frame))
}

/// `frames.csv`'s id -> (sequence, frame) table. The columns are found by
/// the header's names, in any order (`frame` optional); rows too short for
/// `id` or `sequence` are skipped (their frames then count as not listed).
fn sequence_table(text: &str) -> Result<BTreeMap<String, (String, Option<usize>)>> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| h.trim() == name);
    let (Some(ci), Some(cs)) = (col("id"), col("sequence")) else {
        return Err(Error::invalid(
            "frames.csv",
            "needs an `id` and a `sequence` column",
        ));
    };
    let cf = col("frame");
    Ok(lines
        .filter(|l| !l.trim().is_empty())
        .filter_map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            let frame = cf
                .and_then(|c| cells.get(c))
                .and_then(|f| f.trim().parse().ok());
            Some((
                cells.get(ci)?.trim().to_string(),
                (cells.get(cs)?.trim().to_string(), frame),
            ))
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequences_from_csv_or_id_prefix() {
        let ids = vec!["000002".to_string(), "050004".to_string()];
        let csv = "id,sequence,frame\n000002,00,2\n050004,05,4\n";
        assert_eq!(sequences_of(&ids, Some(csv)).unwrap(), ["00", "05"]);
        assert_eq!(sequences_of(&ids, None).unwrap(), ["00", "05"]);
        let err = sequences_of(&ids, Some("id,sequence\n000002,00\n")).unwrap_err();
        assert!(err.to_string().contains("050004"), "{err}");
        assert!(sequences_of(&ids, Some("id,seq\n")).is_err());
    }

    #[test]
    fn a_frame_number_from_csv_or_id() {
        // frames.csv wins where it lists the frame
        let csv = "id,sequence,frame\nabc,07,000123\n050004,05,4\n";
        assert_eq!(
            sequence_frame("abc", Some(csv)).unwrap(),
            ("07".to_string(), 123)
        );
        assert_eq!(
            sequence_frame("050004", Some(csv)).unwrap(),
            ("05".to_string(), 4)
        );
        // else the id; a csv without the frame column falls back to it too
        assert_eq!(
            sequence_frame("090008", Some("id,sequence\n090008,09\n")).unwrap(),
            ("09".to_string(), 8)
        );
        assert_eq!(
            sequence_frame("000002", None).unwrap(),
            ("00".to_string(), 2)
        );
        let e = sequence_frame("abc", None).unwrap_err().to_string();
        assert!(e.contains("SSFFFF"), "{e}");
    }
}
