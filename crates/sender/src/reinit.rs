//! Re-initialisation: a live call must survive the face leaving the frame
//! or being covered. [`Reinit`] wraps the [`Tracker`]: when the tracked
//! points' mean confidence stays below [`LOST_BELOW`] for [`LOST_FRAMES`]
//! frames the face is declared lost; from then on the last good points are
//! held still with confidence 0 (so the stream's per-frame `face_lost` bit
//! is set, `proto/SPEC.md` §4.2/§6.4, and receivers hold the avatar), and
//! every [`RETRY_EVERY`] frames the detector and fit run again
//! ([`crate::auto_init`]). When they find a face, a fresh tracker starts on
//! that frame and the output eases from the held points to the tracked ones
//! over [`EASE_FRAMES`] frames, so the avatar does not jump by the fit's
//! own error at once.

use crate::input::Frame;
use crate::tracker::{Confidence, Method, Params, TRACKED, Tracker};
use fap::schema::{FcpSet, NUM_FCP, fcp};

/// Mean confidence of the tracked points below which a frame counts as
/// lost: the encoder's own `face_lost` threshold (`fap::codec::Params::lost_below`).
pub const LOST_BELOW: f32 = 0.25;
/// Consecutive lost frames before the face is declared lost (~0.3 s at
/// 30 fps: a blink or one bad frame must not re-initialise).
pub const LOST_FRAMES: usize = 10;
/// While lost, the detector runs on every this many frames (it costs
/// ~40 ms; a 30 fps camera then still gets most frames through).
pub const RETRY_EVERY: usize = 3;
/// Frames over which the output blends from the held to the new points.
pub const EASE_FRAMES: usize = 6;

/// What happened on a frame, for logs and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Tracking as usual.
    Tracking,
    /// The face has just been declared lost.
    Lost,
    /// Still lost; points held.
    Held,
    /// The detector found the face again and tracking restarted on this frame.
    Reinitialised,
}

enum State {
    Tracking { low: usize },
    Lost { held: FcpSet, since: usize },
    Easing { from: FcpSet, k: usize },
}

/// A tracker that re-initialises itself when the face is lost.
pub struct Reinit {
    tracker: Tracker,
    method: Method,
    params: Params,
    face: Option<usize>,
    last: FcpSet,
    state: State,
    /// Times the face was found again.
    pub reinits: usize,
}

fn mean_tracked(c: &Confidence) -> f32 {
    TRACKED.iter().map(|&id| c[fcp(id)]).sum::<f32>() / TRACKED.len() as f32
}

impl Reinit {
    /// Starts on `first` from `init`; `face` picks the face for
    /// re-initialisation.
    pub fn new(method: Method, params: Params, first: &Frame, init: &FcpSet, face: Option<usize>) -> Reinit {
        Reinit {
            tracker: Tracker::with_params(method, first, init, params),
            method,
            params,
            face,
            last: *init,
            state: State::Tracking { low: 0 },
            reinits: 0,
        }
    }

    /// Tracks one frame: the points to send, their confidence, and what happened.
    pub fn track(&mut self, frame: &Frame) -> (FcpSet, Confidence, Event) {
        match &mut self.state {
            State::Lost { held, since } => {
                let held = *held;
                *since += 1;
                if (*since).is_multiple_of(RETRY_EVERY)
                    && let Ok(p) = crate::auto_init(frame, self.face)
                {
                    self.tracker = Tracker::with_params(self.method, frame, &p, self.params);
                    self.reinits += 1;
                    tracing::info!("face found again: tracking re-initialised");
                    self.state = State::Easing { from: held, k: 1 };
                    return (blend(&held, &p, 1), [1.0; NUM_FCP], Event::Reinitialised);
                }
                (held, [0.0; NUM_FCP], Event::Held)
            }
            State::Tracking { low } => {
                let (p, c) = self.tracker.track(frame);
                if mean_tracked(&c) < LOST_BELOW {
                    *low += 1;
                    if *low >= LOST_FRAMES {
                        tracing::info!("face lost for {LOST_FRAMES} frames: holding, looking for it");
                        self.state = State::Lost { held: self.last, since: 0 };
                        return (self.last, [0.0; NUM_FCP], Event::Lost);
                    }
                } else {
                    *low = 0;
                    self.last = p;
                }
                (p, c, Event::Tracking)
            }
            State::Easing { from, k } => {
                let (p, c) = self.tracker.track(frame);
                *k += 1;
                let out = blend(from, &p, *k);
                if *k >= EASE_FRAMES {
                    self.state = State::Tracking { low: 0 };
                }
                self.last = p;
                (out, c, Event::Tracking)
            }
        }
    }
}

/// `k` of [`EASE_FRAMES`] of the way from `a` to `b`.
fn blend(a: &FcpSet, b: &FcpSet, k: usize) -> FcpSet {
    let t = (k as f32 / EASE_FRAMES as f32).min(1.0);
    let mut out = *b;
    for (o, (p, q)) in out.iter_mut().zip(a.iter().zip(b)) {
        *o = [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])];
    }
    out
}
