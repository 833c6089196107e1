//! Test support: finds the KITTI sample frames and says clearly when a test
//! skips for lack of them.

#![allow(dead_code)]

use std::path::PathBuf;

/// `$PLPP_KITTI` or `../shared/kitti` beside the checkout, if present.
pub fn kitti_root() -> Option<PathBuf> {
    let root = std::env::var("PLPP_KITTI")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/kitti"));
    root.join("odometry").is_dir().then_some(root)
}

/// `$PLPP_REFERENCE` or `../shared/reference`, if present.
pub fn reference_root() -> Option<PathBuf> {
    let root = std::env::var("PLPP_REFERENCE")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/reference"));
    root.join("psmnet_depth").is_dir().then_some(root)
}

/// Prints why a test skipped.
pub fn skip(test: &str, what: &str) {
    eprintln!("SKIPPED {test}: {what} not found (set PLPP_KITTI / PLPP_REFERENCE)");
}
