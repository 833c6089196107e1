//! Which frames a job relabels: the ids of a KITTI split file (one id a
//! line, `val.txt`), an explicit list, or every image of `image_2/`.
//! Ids are returned sorted and de-duplicated, the order sharding relies on.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::kitti::Dataset;

/// Where the frame list comes from.
#[derive(Clone, Debug)]
pub enum Selection {
    /// Every image of `image_2/`.
    All,
    /// A split file: one id a line; blank lines and `#` comments ignored.
    Split(PathBuf),
    Ids(Vec<String>),
}

/// An id is used in file names: it must be a plain name.
fn check_id(field: &str, id: &str) -> Result<()> {
    let bad = id.is_empty()
        || id.starts_with('.')
        || id
            .chars()
            .any(|c| c == '/' || c == '\\' || c.is_whitespace() || c.is_control());
    if bad {
        return Err(Error::invalid(
            field,
            format!("{id:?} is not a frame id (a file stem without dots first, slashes or spaces)"),
        ));
    }
    Ok(())
}

/// Parses a split file's text.
pub fn parse_split(source: &Path, text: &str) -> Result<Vec<String>> {
    let field = source.display().to_string();
    let mut ids = Vec::new();
    for line in text.lines() {
        let id = line.split('#').next().unwrap_or("").trim();
        if id.is_empty() {
            continue;
        }
        check_id(&field, id)?;
        ids.push(id.to_string());
    }
    Ok(ids)
}

/// The sorted, de-duplicated ids of the selection.
pub fn select(dataset: &Dataset, selection: &Selection) -> Result<Vec<String>> {
    let mut ids = match selection {
        Selection::All => dataset.frame_ids()?,
        Selection::Split(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
            parse_split(path, &text)?
        }
        Selection::Ids(ids) => {
            for id in ids {
                check_id("ids", id)?;
            }
            ids.clone()
        }
    };
    ids.sort();
    ids.dedup();
    Ok(ids)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_files_parse_sorted_and_refuse_paths() {
        let p = Path::new("val.txt");
        let ids = parse_split(p, "000002\n\n000001 # a comment\n# only\n").unwrap();
        assert_eq!(ids, vec!["000002", "000001"]);
        let e = parse_split(p, "../etc/passwd\n").unwrap_err().to_string();
        assert!(e.contains("val.txt") && e.contains("not a frame id"), "{e}");
        let ds = Dataset::new("/nonexistent");
        let sel = Selection::Ids(vec!["b".into(), "a".into(), "b".into()]);
        assert_eq!(select(&ds, &sel).unwrap(), vec!["a", "b"]);
        assert!(select(&ds, &Selection::Ids(vec![".x".into()])).is_err());
    }
}
