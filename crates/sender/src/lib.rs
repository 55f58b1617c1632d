//! Salam sender: frame input and the FCP tracker.
//!
//! Frames come from an image folder, a `.y4m` file or y4m on stdin
//! ([`input::FrameSource`]); initial points from `fcp_init.json`, a `.pts` or
//! a 68-point JSON ([`init::load_init`]); the tracker ([`tracker::Tracker`])
//! follows the 29 FCPs frame by frame, either exactly as the seed paper does
//! (11×11 template over a 21×21 window) or with the default method that goes
//! beyond it. A whole file is then smoothed over neighbouring frames
//! ([`smooth`]); the live sender skips that. This crate holds what a call
//! runs (`salam send`); training the start model and scoring tracks against
//! references live in the `train` crate.

pub mod detect;
pub mod fit;
pub mod init;
pub mod input;
pub mod jaw;
pub mod keyframe;
pub mod learned;
pub mod ncc;
pub mod patches;
pub mod patches_live;
pub mod pdm;
pub mod pose;
pub mod reinit;
pub mod scale;
pub mod sdm;
pub mod simd;
pub mod smooth;
pub mod tracker;
pub mod warp;
pub mod wide;

use fap::Tracks;
use std::path::{Path, PathBuf};
pub use tracker::{Method, Params, Tracker};

/// Options for [`track_sequence`].
#[derive(Debug, Clone, Default)]
pub struct TrackOptions {
    /// Initial FCP file; default `SEQ/fcp_init.json` when it exists, else
    /// (and for [`AUTO_INIT`]) the points are found automatically ([`auto_init`]).
    pub init: Option<PathBuf>,
    /// Which face the automatic initialisation takes when there are several.
    pub face: Option<usize>,
    /// Re-initialise when the face is lost ([`reinit::Reinit`]), as the live sender does.
    pub reinit: bool,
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
    /// Track at most this many frames (`salam eval --frames`: quick runs
    /// over long clips); `None` for all.
    pub max_frames: Option<usize>,
    /// Set (e.g. by a Ctrl-C handler) to stop after the frame in hand: what
    /// was tracked is kept ([`Stopped::Interrupted`]).
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

/// Why [`track_source`] stopped before the input's end.
#[derive(Debug)]
pub enum Stopped {
    /// [`TrackOptions::stop`] was set.
    Interrupted,
    /// A frame after the first could not be read (a y4m cut inside a
    /// frame, a corrupt file): the frames before it are kept.
    Input(input::InputError),
}

/// What [`track_source`] tracked, and why it stopped early if it did.
#[derive(Debug)]
pub struct Tracked {
    /// The tracks of every frame read.
    pub tracks: Tracks,
    /// Frame 1 as read (the keyframe's picture: a pipe cannot be read twice).
    pub first: input::Frame,
    /// Frame 1 in colour when the input has colour (the keyframe is then
    /// colour too); see [`input::FrameSource::first_colour`].
    pub first_colour: Option<image::RgbImage>,
    /// `None` when the input ended cleanly.
    pub stopped: Option<Stopped>,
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
    /// No `--init` and the automatic initialisation found no single face.
    #[error("{name} frame 1: {err}")]
    Detect {
        /// The input.
        name: PathBuf,
        /// Why.
        err: detect::DetectError,
    },
}

/// `--init auto`: find the face and fit the points instead of reading a file.
pub const AUTO_INIT: &str = "auto";

/// Finds the face in `frame` (the only one, or the `face`-th from the left)
/// and fits the 29 FCPs with the built-in model: what `salam init` writes,
/// and what every command does when it has no points file.
pub fn auto_init(
    frame: &input::Frame,
    face: Option<usize>,
) -> Result<fap::schema::FcpSet, detect::DetectError> {
    static MODEL: std::sync::OnceLock<fit::FaceModel> = std::sync::OnceLock::new();
    fit::init_frame(MODEL.get_or_init(fit::FaceModel::builtin), frame, face)
}

/// The points to start from on `first`, frame 1 of `seq`: the `init` file;
/// without one `SEQ/fcp_init.json` when it exists; else (and for
/// `--init auto`) the face found automatically, `face` picking among several.
pub fn initial_points(
    seq: &Path,
    init: Option<&Path>,
    face: Option<usize>,
    first: &input::Frame,
) -> Result<fap::schema::FcpSet, TrackError> {
    let path = match init {
        Some(p) if p.as_os_str() != AUTO_INIT => Some(p.to_path_buf()),
        Some(_) => None,
        None => Some(seq.join("fcp_init.json")).filter(|p| seq.is_dir() && p.is_file()),
    };
    match path {
        Some(p) => Ok(init::load_init(&p, first.width, first.height)?),
        None => {
            let p = auto_init(first, face).map_err(|err| TrackError::Detect { name: seq.into(), err })?;
            tracing::info!("{}: no points file, face found automatically", seq.display());
            Ok(p)
        }
    }
}

/// The tracker [`track_sequence`] runs: plain, or re-initialising.
enum Live {
    Plain(Box<Tracker>),
    Reinit(Box<reinit::Reinit>),
}

/// Tracks a whole sequence (frame folder, `.y4m` file, or `-` for y4m on
/// stdin); `progress(done, total)` is called per frame (`total` is 0 when unknown).
/// Frame 1 carries the initial points unchanged, with confidence 1. A frame
/// that cannot be read is an error (use [`track_source`] to keep the frames before it).
pub fn track_sequence(
    seq: &Path,
    opts: &TrackOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Tracks, TrackError> {
    let t = track_source(input::FrameSource::open(seq)?, seq, opts, progress)?;
    match t.stopped {
        Some(Stopped::Input(e)) => Err(e.into()),
        _ => Ok(t.tracks),
    }
}

/// [`track_sequence`] over an opened source (`seq` names it for the init
/// file and messages): stdin can be opened only once, so a caller that needs
/// frame 1 again (the keyframe) gets it back in [`Tracked::first`]. A read
/// error after frame 1, or [`TrackOptions::stop`], ends the tracks there.
pub fn track_source(
    mut src: input::FrameSource,
    seq: &Path,
    opts: &TrackOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Tracked, TrackError> {
    let total = src.len_hint().unwrap_or(0);
    let first = src.next().ok_or_else(|| input::InputError::NoFrames(src.name().to_path_buf()))??;
    let first_colour = src.first_colour();
    let init = initial_points(seq, opts.init.as_deref(), opts.face, &first)?;
    let fps = input::fps_or_default(src.fps().or(opts.fps), src.name());
    let params = opts.params.unwrap_or_default();
    let mut tracker = if opts.reinit {
        Live::Reinit(Box::new(reinit::Reinit::new(opts.method, params, &first, &init, opts.face)))
    } else {
        Live::Plain(Box::new(Tracker::with_params(opts.method, &first, &init, params)))
    };
    let size = Some((first.width as u32, first.height as u32));
    let mut frames = vec![init];
    let mut confidence = vec![[1.0; fap::NUM_FCP]];
    let mut stopped = None;
    progress(1, total);
    let stop = || opts.stop.as_ref().is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed));
    for f in src.by_ref().take(opts.max_frames.map_or(usize::MAX, |n| n.saturating_sub(1))) {
        if stop() {
            stopped = Some(Stopped::Interrupted);
            break;
        }
        let f = match f {
            Ok(f) => f,
            Err(e) => {
                stopped = Some(Stopped::Input(e));
                break;
            }
        };
        let (p, c) = match &mut tracker {
            Live::Plain(t) => t.track(&f),
            Live::Reinit(t) => {
                let (p, c, _) = t.track(&f);
                (p, c)
            }
        };
        frames.push(p);
        confidence.push(c);
        progress(frames.len(), total);
    }
    if stopped.is_none() && stop() {
        stopped = Some(Stopped::Interrupted);
    }
    if !opts.live && opts.method == Method::Default {
        smooth::zero_phase(&mut frames);
    }
    tracing::debug!(frames = frames.len(), live = opts.live, "tracked");
    Ok(Tracked {
        tracks: Tracks { fps, frames, confidence: Some(confidence), size },
        first,
        first_colour,
        stopped,
    })
}
