//! Where the shared data sets are (`../shared` beside the checkout, not
//! shipped), for the tests of every crate: included with
//! `#[path = "../../../tests/common/shared.rs"] mod shared;`. A missing folder
//! skips the test with the reason, except under CI, where it fails.

use std::path::PathBuf;

/// `../shared` when each of `need` (paths inside it, e.g. `data/real`) is a
/// folder; otherwise `None` after saying what is missing (a panic under CI).
pub fn shared_root(need: &[&str]) -> Option<PathBuf> {
    let root = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared"));
    let missing: Vec<&str> = need.iter().copied().filter(|n| !root.join(n).is_dir()).collect();
    if missing.is_empty() {
        return Some(root);
    }
    assert!(std::env::var_os("CI").is_none(), "CI is set but {} lacks {missing:?}", root.display());
    eprintln!("skipping: {} lacks {missing:?} (the shared data sets live beside the repo)", root.display());
    None
}
