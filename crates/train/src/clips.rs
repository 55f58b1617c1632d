//! The shared test clips as a list, split into two halves the way
//! `bench/tuning_split.py` does (FNV-1a of the name, alternating A, B within
//! each kind), so a constant chosen on one half is reported on the other.

use crate::eval::{self, Reference};
use sender::input::{self, Frame};
use std::path::{Path, PathBuf};

/// One clip: its folder, kind, frames and reference.
#[derive(Debug, Clone)]
pub struct Clip {
    /// Folder name.
    pub name: String,
    /// `"real"` (dlib references) or `"synth"` (exact ground truth).
    pub kind: &'static str,
    /// The clip folder.
    pub dir: PathBuf,
    /// Frame files in order.
    pub frames: Vec<PathBuf>,
    /// Reference FCPs per frame.
    pub reference: Reference,
}

impl Clip {
    /// Decodes frame `k` (0-based).
    pub fn frame(&self, k: usize) -> Result<Frame, input::InputError> {
        input::decode_image(&self.frames[k])
    }
}

/// FNV-1a 64 of a clip name (`bench/tuning_split.py`'s `fnv1a`).
pub fn fnv1a(name: &str) -> u64 {
    name.bytes().fold(0xCBF2_9CE4_8422_2325, |h, b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01B3))
}

/// Every clip under `data/synth` and `data/real` that has frames and a
/// reference, with its half (`'A'` or `'B'`).
pub fn list(data: &Path) -> Result<Vec<(Clip, char)>, String> {
    let mut out = Vec::new();
    for kind in ["synth", "real"] {
        let d = data.join(kind);
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        let mut names: Vec<String> = rd
            .filter_map(|e| e.ok())
            .filter(|e| e.path().join("frames").is_dir())
            .filter_map(|e| e.file_name().into_string().ok())
            .collect();
        names.sort_by_key(|n| fnv1a(n));
        for (i, name) in names.into_iter().enumerate() {
            let dir = d.join(&name);
            let Some(reference) = eval::load_reference(&dir).map_err(|e| e.to_string())? else { continue };
            let rd = std::fs::read_dir(dir.join("frames")).map_err(|e| format!("{}: {e}", dir.display()))?;
            let mut frames: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
            frames.retain(|p| matches!(p.extension().and_then(|e| e.to_str()), Some("jpg" | "png" | "jpeg")));
            frames.sort();
            out.push((Clip { name, kind, dir, frames, reference }, if i % 2 == 0 { 'A' } else { 'B' }));
        }
    }
    Ok(out)
}

/// `n` distinct frame indices of a `len`-frame clip, drawn by a generator
/// seeded from the clip's name: the same frames every run, different per clip.
pub fn random_frames(name: &str, len: usize, n: usize) -> Vec<usize> {
    let mut rng = crate::sdm::Rng::new(fnv1a(name) | 1);
    let mut out = Vec::new();
    while out.len() < n.min(len) {
        let k = (rng.next_u64() >> 33) as usize % len;
        if !out.contains(&k) {
            out.push(k);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv_matches_the_python_split() {
        // bench/tuning_split.py: fnv1a("") is the offset basis; "a" is the published test vector.
        assert_eq!(fnv1a(""), 0xCBF2_9CE4_8422_2325);
        assert_eq!(fnv1a("a"), 0xAF63_DC4C_8601_EC8C);
    }

    #[test]
    fn random_frames_are_distinct_in_range_and_repeatable() {
        let a = random_frames("st_aoc", 200, 20);
        // The frames every published table was measured on (this
        // xorshift64* stream, computed independently in Python).
        assert_eq!(
            a,
            [148, 18, 55, 3, 117, 80, 193, 13, 129, 124, 114, 77, 24, 69, 31, 53, 135, 94, 52, 143]
        );
        assert_eq!(a.len(), 20);
        assert!(a.iter().all(|&k| k < 200));
        let mut s = a.clone();
        s.sort();
        s.dedup();
        assert_eq!(s.len(), 20);
        assert_eq!(a, random_frames("st_aoc", 200, 20));
        assert_eq!(random_frames("x", 5, 20).len(), 5);
    }
}
