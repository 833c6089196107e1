//! Each frame's recording sequence, which the per-sequence tables
//! ([`super::sequences`]) and the cross-validation ([`super::cv`]) group
//! frames by: from a dataset's `frames.csv` when it has one, else from the
//! frame id.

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
            Some(s) => Ok(s.clone()),
            None if frames_csv.is_some() => Err(Error::invalid(
                "frames.csv",
                format!("frame {id} is not listed"),
            )),
            None => Ok(id.chars().take(2).collect()),
        })
        .collect()
}

/// `frames.csv`'s id -> sequence table. The columns are found by the
/// header's names, in any order; rows too short for either column are
/// skipped (their frames then count as not listed).
fn sequence_table(text: &str) -> Result<BTreeMap<String, String>> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| h.trim() == name);
    let (Some(ci), Some(cs)) = (col("id"), col("sequence")) else {
        return Err(Error::invalid(
            "frames.csv",
            "needs an `id` and a `sequence` column",
        ));
    };
    Ok(lines
        .filter(|l| !l.trim().is_empty())
        .filter_map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            Some((
                cells.get(ci)?.trim().to_string(),
                cells.get(cs)?.trim().to_string(),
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
}
