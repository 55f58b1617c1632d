//! Salam sender: frame input and the FCP tracker.
//!
//! Frames come from an image folder, a `.y4m` file or y4m on stdin
//! ([`input::FrameSource`]); initial points from `fcp_init.json`, a `.pts` or
//! a 68-point JSON ([`init::load_init`]); the tracker ([`tracker::Tracker`])
//! follows the 29 FCPs frame by frame, either exactly as the seed paper does
//! (11×11 template over a 21×21 window) or with the default method that goes
//! beyond it. A whole file is then smoothed over neighbouring frames
//! ([`smooth`]); the live sender skips that. [`eval`] scores tracks against
//! ground truth.

pub mod clips;
pub mod detect;
pub mod eval;
pub mod fit;
pub mod init;
pub mod input;
pub mod keyframe;
pub mod ncc;
pub mod pdm;
pub mod pose;
pub mod scale;
pub mod shape;
pub mod smooth;
pub mod tracker;
pub mod warp;

use fap::Tracks;
use std::path::{Path, PathBuf};
pub use tracker::{Method, Params, Tracker};

/// Options for [`track_sequence`].
#[derive(Debug, Clone, Default)]
pub struct TrackOptions {
    /// Initial FCP file; default `SEQ/fcp_init.json`.
    pub init: Option<PathBuf>,
    /// Tracker mode.
    pub method: Method,
    /// Frame rate when neither the y4m header nor `meta.json` gives one.
    pub fps: Option<f64>,
    /// Tuning of the default tracker; `None` for the evaluated defaults.
    pub params: Option<Params>,
    /// Track as the live sender does, frame by frame: no zero-phase
    /// smoothing over neighbouring frames ([`smooth::zero_phase`], which
    /// the default method otherwise applies to a whole file).
    pub live: bool,
    /// The mouth's shape model; `None` for the built-in one
    /// ([`shape::MouthModel::builtin`]; [`Params::mouth_model`] turns it off).
    pub mouth_model: Option<shape::MouthModel>,
}

/// Why tracking a sequence failed.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// Anything else wrong with the input, with the file named.
    #[error("{0}")]
    Input(String),
    /// Frames could not be read.
    #[error(transparent)]
    Frames(#[from] input::InputError),
    /// The initial points are missing or invalid.
    #[error(transparent)]
    Init(#[from] init::InitError),
}

/// Tracks a whole sequence (frame folder, `.y4m` file, or `-` for y4m on
/// stdin); `progress(done, total)` is called per frame (`total` is 0 when unknown).
/// Frame 1 carries the initial points unchanged, with confidence 1.
pub fn track_sequence(
    seq: &Path,
    opts: &TrackOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Tracks, TrackError> {
    let mut src = input::FrameSource::open(seq)?;
    let total = src.len_hint().unwrap_or(0);
    let init_path = match &opts.init {
        Some(p) => p.clone(),
        None if seq.as_os_str() == "-" || seq.is_file() => {
            return Err(TrackError::Input(format!(
                "{}: no --init given (needed for a y4m stream; e.g. --init face.json)",
                seq.display()
            )));
        }
        None => seq.join("fcp_init.json"),
    };
    let first = src.next().ok_or_else(|| input::InputError::NoFrames(src.name().to_path_buf()))??;
    let init = init::load_init(&init_path, first.width, first.height)?;
    let fps = src.fps().or(opts.fps).unwrap_or(25.0);
    let mut tracker = Tracker::with_model(
        opts.method,
        &first,
        &init,
        opts.params.unwrap_or_default(),
        opts.mouth_model.clone(),
    );
    let mut frames = vec![init];
    let mut confidence = vec![[1.0; fap::NUM_FCP]];
    progress(1, total);
    for f in src {
        let f = f?;
        let (p, c) = tracker.track(&f);
        frames.push(p);
        confidence.push(c);
        progress(frames.len(), total);
    }
    if !opts.live && opts.method == Method::Default {
        smooth::zero_phase(&mut frames);
    }
    tracing::debug!(frames = frames.len(), live = opts.live, "tracked");
    Ok(Tracks { fps, frames, confidence: Some(confidence) })
}
