//! The jaw's motion, read off the chin's outline: how far the lower lip's
//! search should move before it looks.
//!
//! A jaw that drops between two frames takes the lower lip further than its
//! search window reaches (lp_d10 frames 94→96: dlib's lip 26 px in two
//! frames against a 15 px reach), and inside the open mouth wait look-alikes
//! (tongue, teeth) that hold the lost lip until the mouth shuts again. The
//! chin moves with the jaw and has few look-alikes around it (skin above,
//! the neck's shadow below), so it can be searched further; the tracker
//! searches the lip a second time over the span the chin's step implies
//! ([`crate::tracker::Params::jaw_ratio`]). A wider window on the lip itself
//! was tried and lets a smile's lip go to the chin (bench/TRACKING.md).

use crate::input::Frame;
use crate::warp::Affine;
use crate::wide::WideTemplate;

/// The chin's look, (width, height) as fractions of the inter-ocular
/// distance: the size the offline lip test chose on tuning half A
/// (`bench/wide_lip.py`; tracked with it from dlib's frame-1 chin, no head
/// map, the chin stays 1.0–2.1 % IOD from dlib's on five of the seven real
/// clips, lp_d18 4.6, lp_d3 lost in its 40° turn). Not varied since.
pub const JAW_LOOK: [f32; 2] = [0.3, 0.12];
/// The chin's reach per frame, fraction of IOD: set once and not varied,
/// above the chin's steps on the real clips (dlib's chin against its nose
/// tip, 99th percentile 0.04–0.10 IOD a frame on six of them, lp_d10's
/// largest 0.14; lp_d18's 0.34 are dlib's own jumps).
pub const JAW_REACH: f32 = 0.15;

/// The chin's outline, tracked up and down one canonical column.
#[derive(Debug, Clone)]
pub struct Jaw {
    look: WideTemplate,
    /// The look's size, canonical px.
    size: [f32; 2],
    /// Canonical x of the column searched (frame 1's chin).
    x: f32,
    /// Canonical y of the chin now.
    y: f32,
    /// Search reach up and down, canonical px.
    reach: f32,
    /// A match below this is nothing found.
    floor: f32,
    /// Whether the last [`Jaw::step`] found the chin.
    found: bool,
    /// Highest canonical y the chin may take: frame 1's less frame 1's
    /// mouth opening (a jaw shuts no further than shut).
    top: f32,
}

impl Jaw {
    /// Cuts frame 1's chin look at `chin` over `size` canonical px; `None`
    /// where the chin is flat (nothing to follow). `reach` bounds the
    /// chin's step per frame; matches under `floor` are not trusted.
    pub fn new(
        first: &Frame,
        chin: [f32; 2],
        opening: f32,
        size: [f32; 2],
        reach: f32,
        floor: f32,
    ) -> Option<Jaw> {
        let look = WideTemplate::cut(first, &Affine::IDENTITY, chin, size);
        let top = chin[1] - opening.max(0.0);
        look.textured.then_some(Jaw { look, size, x: chin[0], y: chin[1], reach, floor, found: false, top })
    }

    /// The chin's canonical y this frame; `None` when the last
    /// [`Jaw::step`] did not find it.
    pub fn y(&self) -> Option<f32> {
        self.found.then_some(self.y)
    }

    /// The canonical corners of what the next [`Jaw::step`] reads (its
    /// reach, a row more for the parabola, and the look's size): the
    /// caller brings it into cache with the rest of the face.
    pub fn reads(&self) -> [[f32; 2]; 2] {
        let (hw, hh) = (0.5 * self.size[0], 0.5 * self.size[1] + self.reach + 1.0);
        [[self.x - hw, self.y - hh], [self.x + hw, self.y + hh]]
    }

    /// Finds the chin in `frame` seen through `map` (canonical → frame) and
    /// returns its canonical step down since the last frame: 0 when it is
    /// not found (it then stays where it was).
    pub fn step(&mut self, frame: &Frame, map: &Affine) -> f32 {
        let n = self.reach.ceil() as i32;
        // Every other row on a quarter of the grid first, then the full
        // grid at the best and the two rows beside it, and beside those for
        // the parabola: five full-grid rows at most, each scored once.
        let lo = ((self.top - self.y).floor() as i32).clamp(-n, 0);
        let look = self.look.through(map);
        let mut first = (f32::NEG_INFINITY, 0);
        for dy in (lo..=n).step_by(2) {
            let s = look.score_coarse(frame, [self.x, self.y + dy as f32]);
            if s > first.0 {
                first = (s, dy);
            }
        }
        let mut full = [f32::NAN; 5];
        let mut at = |dy: i32| {
            let slot = &mut full[(dy - first.1 + 2) as usize];
            if slot.is_nan() {
                *slot = look.score(frame, [self.x, self.y + dy as f32]);
            }
            *slot
        };
        let mut best = (at(first.1), first.1);
        for dy in [first.1 - 1, first.1 + 1] {
            if dy >= lo && dy <= n {
                let s = at(dy);
                if s > best.0 {
                    best = (s, dy);
                }
            }
        }
        self.found = best.0 >= self.floor;
        if !self.found {
            return 0.0;
        }
        let (up, down) = (at(best.1 - 1), at(best.1 + 1));
        let o = crate::ncc::parabola(up, best.0, down);
        let step = best.1 as f32 + o;
        self.y += step;
        step
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(chin: f32) -> Frame {
        let (w, h) = (120, 140);
        let data = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                // A rounded chin: bright face above a curved edge, the neck's shadow below.
                let edge = chin - 0.01 * (x - 60.0).powi(2);
                if y < edge { 190.0 } else { 80.0 }
            })
            .collect();
        Frame::new(w, h, data).expect("frame")
    }

    #[test]
    fn a_dropping_chin_is_followed_and_its_step_reported() {
        let first = frame(90.0);
        let mut jaw = Jaw::new(&first, [60.0, 90.0], 0.0, [40.0, 16.0], 20.0, 0.6).expect("textured");
        let s1 = jaw.step(&frame(102.0), &Affine::IDENTITY);
        assert!((s1 - 12.0).abs() < 0.7, "{s1}");
        let s2 = jaw.step(&frame(95.0), &Affine::IDENTITY);
        assert!((s2 + 7.0).abs() < 0.7, "{s2}");
    }

    #[test]
    fn a_chin_out_of_reach_or_gone_reports_no_step() {
        let first = frame(90.0);
        let mut jaw = Jaw::new(&first, [60.0, 90.0], 0.0, [40.0, 16.0], 5.0, 0.6).expect("textured");
        let flat = Frame::new(120, 140, vec![128.0; 120 * 140]).expect("frame");
        assert_eq!(jaw.step(&flat, &Affine::IDENTITY), 0.0);
        // Still at 90: the next real frame is found from there.
        let s = jaw.step(&frame(93.0), &Affine::IDENTITY);
        assert!((s - 3.0).abs() < 0.7, "{s}");
    }
}
