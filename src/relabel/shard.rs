//! Sharding a frame list for parallel jobs (Kubernetes Indexed Jobs): frame
//! `i` of the sorted, de-duplicated id list belongs to shard `i % count`.
//! The assignment depends only on the list, so shards are disjoint, cover
//! the list exactly, and are the same on every rerun.

use serde::Serialize;

use crate::error::{Error, Result};

/// One shard of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The whole list.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Checks `index < count` and `count >= 1`.
    pub fn new(index: usize, count: usize) -> Result<Shard> {
        if count == 0 {
            return Err(Error::invalid("shard-count", "must be at least 1"));
        }
        if index >= count {
            return Err(Error::invalid(
                "shard-index",
                format!("{index} is not below the shard count {count}"),
            ));
        }
        Ok(Shard { index, count })
    }

    /// The ids of this shard, in order. `ids` must be sorted and unique
    /// (as [`super::frames::select`] returns them).
    pub fn take(&self, ids: &[String]) -> Vec<String> {
        ids.iter()
            .enumerate()
            .filter(|(i, _)| i % self.count == self.index)
            .map(|(_, id)| id.clone())
            .collect()
    }

    /// The suffix of job-level file names (`""` for an unsharded job, else
    /// `.shard-I-of-N`), so shards sharing one output folder never write
    /// the same file.
    pub fn suffix(&self) -> String {
        if self.count == 1 {
            String::new()
        } else {
            format!(".shard-{}-of-{}", self.index, self.count)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_are_disjoint_and_cover_the_list() {
        let ids: Vec<String> = (0..23).map(|i| format!("{i:06}")).collect();
        for count in 1..6 {
            let mut all: Vec<String> = (0..count)
                .flat_map(|i| Shard::new(i, count).unwrap().take(&ids))
                .collect();
            all.sort();
            assert_eq!(all, ids, "count {count}");
        }
        assert!(Shard::new(3, 3).is_err());
        assert!(Shard::new(0, 0).is_err());
        assert_eq!(Shard::ALL.suffix(), "");
        assert_eq!(Shard::new(1, 4).unwrap().suffix(), ".shard-1-of-4");
    }
}
