//! Salam sender: frame input and the FCP tracker.
//!
//! Frames come from an image folder, a `.y4m` file or y4m on stdin; the
//! tracker follows the 29 FCPs with normalized cross-correlation optical flow
//! (the seed paper's 11×11 template over a 21×21 search window, and better).

use fap::Tracks;
use std::path::Path;

/// Tracker mode: the seed paper's exact method (the baseline we report
/// against) or the default, which goes beyond it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// Integer cross-correlation of the previous frame's 11×11 template over a 21×21 window.
    Paper,
    /// The default tracker.
    #[default]
    Default,
}

/// Options for [`track_sequence`].
#[derive(Debug, Clone, Default)]
pub struct TrackOptions {
    /// Initial FCP file; default `SEQ/fcp_init.json`.
    pub init: Option<std::path::PathBuf>,
    /// Tracker mode.
    pub method: Method,
    /// Frame rate when neither the y4m header nor `meta.json` gives one.
    pub fps: Option<f64>,
}

/// Why tracking a sequence failed.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// Anything wrong with the input, with the file named.
    #[error("{0}")]
    Input(String),
}

/// Tracks a whole sequence (frame folder, `.y4m` file, or `-` for y4m on
/// stdin); `progress(done, total)` is called per frame (`total` is 0 when unknown).
///
/// PLACEHOLDER until the tracker lands: returns the initial points for every frame.
pub fn track_sequence(
    seq: &Path,
    opts: &TrackOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Tracks, TrackError> {
    let init = opts.init.clone().unwrap_or_else(|| seq.join("fcp_init.json"));
    let text = std::fs::read_to_string(&init).map_err(|e| TrackError::Input(format!("{}: {e}", init.display())))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| TrackError::Input(format!("{}: {e}", init.display())))?;
    let pts = v
        .get("points")
        .and_then(|p| p.as_object())
        .ok_or_else(|| TrackError::Input(format!("{}: no \"points\" object", init.display())))?;
    let p = fap::tracks::points_from_map(pts, 1).map_err(|e| TrackError::Input(format!("{}: {e}", init.display())))?;
    let n = std::fs::read_dir(seq.join("frames")).map(|d| d.count()).unwrap_or(1);
    progress(n, n);
    Ok(Tracks { fps: opts.fps.unwrap_or(25.0), frames: vec![p; n], confidence: None })
}
