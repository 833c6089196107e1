//! The self-check's moving averages per client tag, and the tags
//! themselves: a caller's `x-plpp-client` header (gRPC metadata) names the
//! drive, vehicle or pipeline whose corrections an average follows.
//!
//! Tags become Prometheus label values, so they are bounded: at most
//! [`MAX_TAGS`] distinct ones per server (later ones count as `other`),
//! [`MAX_TAG_CHARS`] characters of `[A-Za-z0-9_.:-]` (others become `_`),
//! and `none` for a call without the header.

use std::collections::BTreeMap;

use super::moving_average::BinAverages;
use crate::correction::self_check::SelfCheck;

/// The header (gRPC metadata key) that carries a caller's tag.
pub(crate) const CLIENT_HEADER: &str = "x-plpp-client";
pub(crate) const MAX_TAGS: usize = 32;
pub(crate) const MAX_TAG_CHARS: usize = 64;

/// The label value of a raw tag, before the bound on distinct tags.
pub(crate) fn sanitize(raw: &str) -> String {
    let t: String = raw
        .trim()
        .chars()
        .take(MAX_TAG_CHARS)
        .map(|c| {
            if c.is_ascii_alphanumeric() || "_.:-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    if t.is_empty() {
        "none".to_string()
    } else {
        t
    }
}

/// Per tag, per range bin, the moving average of the estimated change.
#[derive(Debug, Default)]
pub(crate) struct ClientAverages {
    tags: BTreeMap<String, BinAverages>,
}

/// One bin's figures after a request: (range label, last change, average).
pub(crate) type Updated = Vec<(String, f64, f64)>;

impl ClientAverages {
    /// The label a raw tag is counted under.
    pub(crate) fn label(&self, raw: &str) -> String {
        let t = sanitize(raw);
        if self.tags.contains_key(&t) || self.tags.len() < MAX_TAGS {
            t
        } else {
            "other".to_string()
        }
    }

    /// Folds a request's self-check into its tag's averages; returns the
    /// bins that had an estimate, with the tag's label.
    pub(crate) fn update(&mut self, check: &SelfCheck, raw_tag: &str) -> (String, Updated) {
        let tag = self.label(raw_tag);
        let changes: Vec<Option<f64>> = check.bins.iter().map(|b| b.change).collect();
        let avgs = self.tags.entry(tag.clone()).or_default().update(&changes);
        let out = check
            .bins
            .iter()
            .zip(avgs)
            .filter_map(|(bin, avg)| Some((format!("{}-{}", bin.lo, bin.hi), bin.change?, avg?)))
            .collect();
        (tag, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::correction::self_check::{HoldOut, SelfCheckBin};

    fn check(changes: &[Option<f64>]) -> SelfCheck {
        SelfCheck {
            hold_out: HoldOut::ColumnBlocks,
            bins: changes
                .iter()
                .enumerate()
                .map(|(i, &change)| SelfCheckBin {
                    lo: 10.0 * i as f64,
                    hi: 10.0 * (i + 1) as f64,
                    points: 50,
                    stereo_median: None,
                    corrected_median: None,
                    change,
                    change_low: None,
                    change_high: None,
                    band_share: None,
                    pixel_change: None,
                    harm: false,
                })
                .collect(),
        }
    }

    #[test]
    fn tags_are_sanitized_and_bounded() {
        assert_eq!(sanitize(""), "none");
        assert_eq!(sanitize("  drive-7.a:b_c "), "drive-7.a:b_c");
        assert_eq!(sanitize("a\"b}c\nd"), "a_b_c_d");
        assert_eq!(sanitize(&"x".repeat(200)).len(), MAX_TAG_CHARS);
        let mut a = ClientAverages::default();
        for i in 0..MAX_TAGS {
            assert_eq!(
                a.update(&check(&[Some(0.0)]), &format!("t{i}")).0,
                format!("t{i}")
            );
        }
        assert_eq!(a.update(&check(&[Some(0.0)]), "late").0, "other");
        // a tag seen before keeps its own label
        assert_eq!(a.update(&check(&[Some(0.0)]), "t3").0, "t3");
    }

    #[test]
    fn averages_are_per_tag_and_skip_bins_without_an_estimate() {
        let mut a = ClientAverages::default();
        let (_, first) = a.update(&check(&[Some(-0.4), None]), "a");
        assert_eq!(first, vec![("0-10".to_string(), -0.4, -0.4)]);
        let (_, second) = a.update(&check(&[Some(0.6), Some(0.1)]), "a");
        let want = -0.4 + crate::service::moving_average::ALPHA * (0.6 + 0.4);
        assert!((second[0].2 - want).abs() < 1e-12);
        assert_eq!(second[1], ("10-20".to_string(), 0.1, 0.1));
        // another tag starts afresh
        let (_, other) = a.update(&check(&[Some(0.6)]), "b");
        assert_eq!(other[0].2, 0.6);
    }
}
