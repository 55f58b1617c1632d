//! A wide, coarse look at one point: frame 1's pixels over a rectangle several
//! times the 11×11 template's width, sampled on a fixed grid, compared by
//! ZNCC at a few candidate places.
//!
//! The 11×11 template sees a lip's outline as "darker above, brighter below",
//! and so does the mentolabial fold under a pressed lower lip, the chin's
//! shading, or an open mouth's inner edge: several peaks score alike. Across a
//! quarter to a third of the inter-ocular distance the lower lip is an arc
//! with a lip band above it, which those look-alikes are not. Offline
//! (`bench/wide_lip.py`), frame 1's lower-lip patch 0.22 IOD wide found the
//! lip anywhere in the opening's range on more frames than the 11×11 one on
//! all seven real clips (0.3 wide: six of seven, not lp_d9's broad smile).
//! It decides between the small template's near-best peaks; it does not
//! search, so its cost is a few hundred samples per candidate. The grid's
//! 25 × 9 samples are a density, not tuned.

use crate::input::Frame;
use crate::warp::Affine;

/// Grid columns: fixed, so the cost does not grow with the face.
const COLS: usize = 25;
/// Grid rows.
const ROWS: usize = 9;
const N: usize = COLS * ROWS;
/// Every other column and row of the grid.
const NC: usize = COLS.div_ceil(2) * ROWS.div_ceil(2);

/// Frame 1's look over a `size` rectangle around a point, zero-mean and unit
/// energy on a [`COLS`] × [`ROWS`] grid.
#[derive(Debug, Clone)]
pub struct WideTemplate {
    v: [f32; N],
    /// Grid offsets from the centre, canonical px.
    offs: [[f32; 2]; N],
    /// Every other column and row of the grid, normalised on its own: a
    /// quarter of the samples for a search's first pass ([`Look::score_coarse`]).
    coarse_v: [f32; NC],
    coarse_offs: [[f32; 2]; NC],
    /// False when the rectangle is flat: its scores mean nothing.
    pub textured: bool,
}

/// A [`WideTemplate`]'s grid seen through one map: the offsets mapped once
/// for all the places a frame's search scores (the chin's rows, the lip's
/// peaks), not once a sample.
#[derive(Debug, Clone)]
pub struct Look<'a> {
    t: &'a WideTemplate,
    map: Affine,
    xs: [f32; N],
    ys: [f32; N],
    coarse_xs: [f32; NC],
    coarse_ys: [f32; NC],
}

/// The grid offsets through `map`, split into x and y.
fn mapped<const K: usize>(map: &Affine, offs: &[[f32; 2]; K]) -> ([f32; K], [f32; K]) {
    let q: [[f32; 2]; K] = std::array::from_fn(|i| map.apply_vec(offs[i]));
    (std::array::from_fn(|i| q[i][0]), std::array::from_fn(|i| q[i][1]))
}

/// Samples `frame` at `c + (xs, ys)` (frame px), zero-mean, and returns the
/// values with their energy.
fn sample(frame: &Frame, c: [f32; 2], xs: &[f32], ys: &[f32], out: &mut [f32]) -> f32 {
    let done = crate::simd::bilinear_points(&frame.data, (frame.width, frame.height), c, xs, ys, out);
    for ((o, x), y) in out.iter_mut().zip(xs).zip(ys).skip(done) {
        *o = frame.bilinear(c[0] + x, c[1] + y);
    }
    let mean = out.iter().sum::<f32>() / out.len() as f32;
    out.iter_mut().for_each(|x| *x -= mean);
    out.iter().map(|x| x * x).sum::<f32>().sqrt()
}

/// ZNCC of the samples at `c + (xs, ys)` with the unit-energy `v`; −1 where
/// the window is flat.
fn zncc(frame: &Frame, c: [f32; 2], xs: &[f32], ys: &[f32], v: &[f32], out: &mut [f32]) -> f32 {
    let e = sample(frame, c, xs, ys, out);
    if e <= 1e-6 {
        return -1.0;
    }
    out.iter().zip(v).map(|(a, b)| a * b).sum::<f32>() / e
}

impl WideTemplate {
    /// Cuts the look at canonical `centre` of `frame` seen through `map`,
    /// over `size` (width, height) canonical px.
    pub fn cut(frame: &Frame, map: &Affine, centre: [f32; 2], size: [f32; 2]) -> WideTemplate {
        let step = [size[0] / (COLS - 1) as f32, size[1] / (ROWS - 1) as f32];
        let offs: [[f32; 2]; N] = std::array::from_fn(|i| {
            let (c, r) = ((i % COLS) as f32, (i / COLS) as f32);
            [(c - (COLS - 1) as f32 / 2.0) * step[0], (r - (ROWS - 1) as f32 / 2.0) * step[1]]
        });
        let mut coarse_offs = [[0f32; 2]; NC];
        let kept = (0..N).filter(|i| (i % COLS).is_multiple_of(2) && (i / COLS).is_multiple_of(2));
        for (o, i) in coarse_offs.iter_mut().zip(kept) {
            *o = offs[i];
        }
        let c = map.apply(centre);
        let mut v = [0f32; N];
        let (xs, ys) = mapped(map, &offs);
        let e = sample(frame, c, &xs, &ys, &mut v);
        // The 11×11 template's flatness bound, per sample.
        let textured = e > 0.5 * (N as f32).sqrt();
        if e > 1e-6 {
            v.iter_mut().for_each(|x| *x /= e);
        }
        let mut coarse_v = [0f32; NC];
        let (xs, ys) = mapped(map, &coarse_offs);
        let ec = sample(frame, c, &xs, &ys, &mut coarse_v);
        if ec > 1e-6 {
            coarse_v.iter_mut().for_each(|x| *x /= ec);
        }
        WideTemplate { v, offs, coarse_v, coarse_offs, textured }
    }

    /// The look through `map` (canonical → frame), ready to score.
    pub fn through(&self, map: &Affine) -> Look<'_> {
        let (xs, ys) = mapped(map, &self.offs);
        let (coarse_xs, coarse_ys) = mapped(map, &self.coarse_offs);
        Look { t: self, map: *map, xs, ys, coarse_xs, coarse_ys }
    }
}

impl Look<'_> {
    /// ZNCC of the look at canonical `centre` with frame 1's; −1 where the
    /// window is flat.
    pub fn score(&self, frame: &Frame, centre: [f32; 2]) -> f32 {
        let mut w = [0f32; N];
        zncc(frame, self.map.apply(centre), &self.xs, &self.ys, &self.t.v, &mut w)
    }

    /// As [`Look::score`] on every other column and row only.
    pub fn score_coarse(&self, frame: &Frame, centre: [f32; 2]) -> f32 {
        let mut w = [0f32; NC];
        zncc(frame, self.map.apply(centre), &self.coarse_xs, &self.coarse_ys, &self.t.coarse_v, &mut w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(f: impl Fn(f32, f32) -> f32) -> Frame {
        let (w, h) = (120, 100);
        let data = (0..w * h).map(|i| f((i % w) as f32, (i / w) as f32)).collect();
        Frame::new(w, h, data).expect("frame")
    }

    /// A lip-like arc: a dark band whose lower edge bows down in the middle.
    fn arc(x: f32, y: f32, drop: f32) -> f32 {
        let edge = 50.0 + drop - 0.004 * (x - 60.0).powi(2);
        if y < edge && y > edge - 8.0 { 60.0 } else { 180.0 }
    }

    #[test]
    fn the_look_scores_one_where_it_was_cut_and_follows_a_shift() {
        let f1 = frame(|x, y| arc(x, y, 0.0));
        let t = WideTemplate::cut(&f1, &Affine::IDENTITY, [60.0, 50.0], [40.0, 16.0]);
        assert!(t.textured);
        assert!((t.through(&Affine::IDENTITY).score(&f1, [60.0, 50.0]) - 1.0).abs() < 1e-4);
        let f2 = frame(|x, y| arc(x, y, 7.0));
        let at = |y: f32| t.through(&Affine::IDENTITY).score(&f2, [60.0, y]);
        assert!(at(57.0) > 0.99, "{}", at(57.0));
        assert!(at(57.0) > at(50.0) + 0.3);
    }

    #[test]
    fn a_straight_edge_scores_below_the_arc_it_is_not() {
        // The 11×11 window at the arc's bottom sees a near-straight edge; the
        // wide look sees the bow and prefers the arc over a straight crease.
        let f1 = frame(|x, y| arc(x, y, 0.0));
        let t = WideTemplate::cut(&f1, &Affine::IDENTITY, [60.0, 50.0], [60.0, 16.0]);
        let f2 = frame(|x, y| {
            let crease = if (y - 80.0).abs() < 3.0 { 70.0 } else { 180.0 };
            arc(x, y, 0.0).min(crease)
        });
        let lip = t.through(&Affine::IDENTITY).score(&f2, [60.0, 50.0]);
        let fold = t.through(&Affine::IDENTITY).score(&f2, [60.0, 83.0]);
        assert!(lip > fold + 0.3, "lip {lip} fold {fold}");
    }

    #[test]
    fn a_flat_window_is_not_textured_and_scores_minus_one() {
        let f = frame(|_, _| 100.0);
        let t = WideTemplate::cut(&f, &Affine::IDENTITY, [60.0, 50.0], [40.0, 16.0]);
        assert!(!t.textured);
        assert_eq!(t.through(&Affine::IDENTITY).score(&f, [60.0, 50.0]), -1.0);
    }
}
