//! The FCP tracker, frame by frame, in two modes.
//!
//! * [`Method::Paper`]: the seed paper exactly — each tracked point's 11×11
//!   window in the previous frame is correlated (normalised, no mean removal)
//!   over the 21×21 window around the same integer position in the new frame;
//!   the best match is the new position. Kept as the baseline we report against.
//! * [`Method::Default`]: a head transform (similarity, robust IRLS fit) from
//!   textured rigid anchors matched against their frame-1 templates; every
//!   tracked point then matched against its own frame-1 template in the frame
//!   sampled back to frame-1 coordinates (no drift, rotation/scale handled),
//!   with zero-mean NCC, sub-pixel peaks, a displacement prior toward the
//!   point's neutral position, fallback to the head-predicted position when the
//!   match is poor, and re-acquisition around the neutral position.

use crate::input::Frame;
use crate::ncc::{Scratch, TSIDE, Template, best, refine, search};
use crate::warp::Affine;
use fap::schema::{FcpSet, NUM_FCP, fcp, iod};

/// Tracker mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// The seed paper's integer cross-correlation against the previous frame.
    Paper,
    /// Frame-1 templates, head transform, priors, sub-pixel ZNCC.
    #[default]
    Default,
}

/// Per-point confidence, 0 (lost) ..= 1.
pub type Confidence = [f32; NUM_FCP];

/// 1-based ids the tracker follows frame to frame (the schema's `tracked`).
pub const TRACKED: [usize; 13] = [1, 2, 3, 6, 7, 10, 11, 22, 23, 24, 25, 28, 29];

/// Tunable constants of the default tracker; the defaults are what the
/// evaluation chose. Public so experiments need no rebuild of callers.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(default)]
pub struct Params {
    /// Search radius for expression points (canonical px).
    pub radius: usize,
    /// Search radius for head anchors (canonical px).
    pub head_radius: usize,
    /// Number of head anchors picked from frame 1.
    pub anchors: usize,
    /// Weight of the displacement prior (score units per σ²).
    pub prior: f32,
    /// Below this ZNCC the match is discarded for the head-predicted position.
    pub fallback: f32,
    /// Re-search around the neutral position beyond this many σ from it.
    pub reacquire: f32,
    /// Scales every point's anatomical spread.
    pub spread: f32,
    /// Tukey cutoff of the head fit, in px.
    pub head_cut: f32,
    /// On fallback, go to the neutral position (true) or keep the previous
    /// head-relative position (false).
    pub fallback_neutral: bool,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            radius: 6,
            head_radius: 6,
            anchors: 24,
            prior: 0.1,
            fallback: 0.5,
            reacquire: 1.0,
            spread: 1.0,
            head_cut: 3.0,
            fallback_neutral: true,
        }
    }
}

/// Anatomical spread (σx, σy) of each tracked point around its neutral
/// position, as a fraction of the inter-ocular distance: lips open far down,
/// lids little sideways, the nose tip is rigid.
fn spread(id: usize) -> [f32; 2] {
    match id {
        1 => [0.08, 0.12],
        2 => [0.10, 0.35],
        3 | 23 => [0.15, 0.10],
        6 | 24 => [0.03, 0.08],
        7 | 25 => [0.03, 0.05],
        10 | 28 | 11 | 29 => [0.06, 0.10],
        22 => [0.03, 0.03],
        _ => [0.1, 0.1],
    }
}

/// How much of the lower lip's vertical motion each outline point follows
/// (the paper ties the jaw to point 2; the chin moves fully, the temples not).
fn jaw_weight(id: usize) -> f32 {
    match id {
        13 | 19 => 0.15,
        14 | 18 => 0.45,
        15 | 17 => 0.8,
        16 => 1.0,
        _ => 0.0,
    }
}

/// A frame-by-frame FCP tracker (for live sending, or via [`crate::track_sequence`]).
pub struct Tracker {
    inner: Inner,
    scratch: Scratch,
}

enum Inner {
    Paper(Box<PaperState>),
    Default(Box<DefaultState>),
}

struct PaperState {
    init: FcpSet,
    pos: [[f32; 2]; NUM_FCP],
    templates: Vec<Template>,
}

struct Anchor {
    at: [f32; 2],
    t: Template,
}

struct DefaultState {
    p: Params,
    init: FcpSet,
    head: Affine,
    anchors: Vec<Anchor>,
    templates: Vec<Template>,
    /// Canonical (frame-1) positions of the tracked points, in TRACKED order.
    u: Vec<[f32; 2]>,
    sigma: Vec<[f32; 2]>,
    src: Vec<[f32; 2]>,
    dst: Vec<[f32; 2]>,
    w0: Vec<f32>,
    w: Vec<f32>,
}

impl Tracker {
    /// Starts a tracker on `first` with the initial points `init` (validated
    /// by the caller, e.g. [`crate::init::load_init`]).
    pub fn new(method: Method, first: &Frame, init: &FcpSet) -> Tracker {
        Tracker::with_params(method, first, init, Params::default())
    }

    /// As [`Tracker::new`] with explicit tuning.
    pub fn with_params(method: Method, first: &Frame, init: &FcpSet, p: Params) -> Tracker {
        let inner = match method {
            Method::Paper => {
                let pos = init.map(|q| [q[0].round(), q[1].round()]);
                let templates = TRACKED
                    .iter()
                    .map(|&id| Template::cut(first, &Affine::IDENTITY, pos[fcp(id)], false))
                    .collect();
                Inner::Paper(Box::new(PaperState { init: *init, pos, templates }))
            }
            Method::Default => Inner::Default(Box::new(DefaultState::new(first, init, p))),
        };
        Tracker { inner, scratch: Scratch::default() }
    }

    /// Tracks one new frame; returns all 29 points and their confidence.
    pub fn track(&mut self, frame: &Frame) -> (FcpSet, Confidence) {
        match &mut self.inner {
            Inner::Paper(s) => s.track(frame, &mut self.scratch),
            Inner::Default(s) => s.track(frame, &mut self.scratch),
        }
    }
}

impl PaperState {
    fn track(&mut self, frame: &Frame, sc: &mut Scratch) -> (FcpSet, Confidence) {
        let mut conf = [1.0f32; NUM_FCP];
        for (k, &id) in TRACKED.iter().enumerate() {
            let i = fcp(id);
            let n = search(frame, &Affine::IDENTITY, self.pos[i], 5, &self.templates[k], sc);
            let (dx, dy, s) = best(&sc.scores, n);
            self.pos[i] = [self.pos[i][0] + dx as f32, self.pos[i][1] + dy as f32];
            conf[i] = s.clamp(0.0, 1.0);
            // The paper's template is always the previous frame's window.
            self.templates[k] = Template::cut(frame, &Affine::IDENTITY, self.pos[i], false);
        }
        let mut out = self.init;
        let dy2 = self.pos[fcp(2)][1] - self.init[fcp(2)][1];
        for (i, o) in out.iter_mut().enumerate() {
            let id = i + 1;
            if TRACKED.contains(&id) {
                *o = self.pos[i];
            } else if (12..=20).contains(&id) {
                o[1] += dy2;
            }
        }
        (out, conf)
    }
}

/// Shi–Tomasi corner strength (smaller structure-tensor eigenvalue) over an
/// 11×11 window: anchors need texture in both directions.
fn corner_strength(f: &Frame, x: isize, y: isize) -> f32 {
    let (mut gxx, mut gyy, mut gxy) = (0f32, 0f32, 0f32);
    let h = (TSIDE / 2) as isize;
    for j in -h..=h {
        for i in -h..=h {
            let gx = f.at_clamped(x + i + 1, y + j) - f.at_clamped(x + i - 1, y + j);
            let gy = f.at_clamped(x + i, y + j + 1) - f.at_clamped(x + i, y + j - 1);
            gxx += gx * gx;
            gyy += gy * gy;
            gxy += gx * gy;
        }
    }
    let tr = gxx + gyy;
    let det = gxx * gyy - gxy * gxy;
    0.5 * (tr - (tr * tr - 4.0 * det).max(0.0).sqrt())
}

/// Picks textured points on the rigid part of the face (nose, eye corners,
/// upper cheeks, glasses), away from lids, brows and mouth.
fn pick_anchors(f: &Frame, init: &FcpSet, n: usize) -> Vec<[f32; 2]> {
    let d = iod(init).max(10.0);
    let (l, r) = (init[fcp(9)], init[fcp(27)]);
    let c = [(l[0] + r[0]) / 2.0, (l[1] + r[1]) / 2.0];
    let ex = [(r[0] - l[0]) / d, (r[1] - l[1]) / d];
    let ey = [-ex[1], ex[0]];
    let local = |p: [f32; 2]| {
        let v = [p[0] - c[0], p[1] - c[1]];
        [(v[0] * ex[0] + v[1] * ex[1]) / d, (v[0] * ey[0] + v[1] * ey[1]) / d]
    };
    let nose = local(init[fcp(22)]);
    let avoid: Vec<[f32; 2]> =
        [6, 7, 24, 25, 10, 11, 28, 29].iter().map(|&id| local(init[fcp(id)])).collect();
    let step = ((d / 40.0).round() as usize).max(2);
    let margin = TSIDE as f32;
    let mut cands: Vec<(f32, [f32; 2])> = Vec::new();
    let (w, h) = (f.width as f32, f.height as f32);
    for y in (0..f.height).step_by(step) {
        for x in (0..f.width).step_by(step) {
            let p = [x as f32, y as f32];
            if p[0] < margin || p[1] < margin || p[0] > w - margin || p[1] > h - margin {
                continue;
            }
            let q = local(p);
            if q[0].abs() > 0.55 || q[1] < -0.12 || q[1] > nose[1] + 0.12 {
                continue;
            }
            if avoid.iter().any(|a| (a[0] - q[0]).abs() < 0.12 && (a[1] - q[1]).abs() < 0.1) {
                continue;
            }
            cands.push((corner_strength(f, x as isize, y as isize), p));
        }
    }
    cands.sort_by(|a, b| b.0.total_cmp(&a.0));
    let min_d = 0.1 * d;
    let mut out: Vec<[f32; 2]> = Vec::new();
    for (s, p) in cands {
        if out.len() >= n || s <= 1.0 {
            break;
        }
        if out.iter().all(|o| (o[0] - p[0]).powi(2) + (o[1] - p[1]).powi(2) > min_d * min_d) {
            out.push(p);
        }
    }
    // The rigid FCPs themselves vote too.
    for id in [8, 9, 21, 22, 26, 27] {
        out.push(init[fcp(id)]);
    }
    out
}

impl DefaultState {
    fn new(first: &Frame, init: &FcpSet, p: Params) -> DefaultState {
        let d = iod(init).max(10.0);
        let anchors = pick_anchors(first, init, p.anchors)
            .into_iter()
            .map(|at| Anchor { at, t: Template::cut(first, &Affine::IDENTITY, at, true) })
            .filter(|a| a.t.textured)
            .collect::<Vec<_>>();
        let templates =
            TRACKED.iter().map(|&id| Template::cut(first, &Affine::IDENTITY, init[fcp(id)], true)).collect();
        let sigma = TRACKED
            .iter()
            .map(|&id| {
                let s = spread(id);
                [s[0] * d * p.spread, s[1] * d * p.spread]
            })
            .collect();
        let k = anchors.len();
        DefaultState {
            p,
            init: *init,
            head: Affine::IDENTITY,
            anchors,
            templates,
            u: TRACKED.iter().map(|&id| init[fcp(id)]).collect(),
            sigma,
            src: Vec::with_capacity(k),
            dst: Vec::with_capacity(k),
            w0: Vec::with_capacity(k),
            w: Vec::with_capacity(k),
        }
    }

    fn update_head(&mut self, frame: &Frame, sc: &mut Scratch) -> f32 {
        self.src.clear();
        self.dst.clear();
        self.w0.clear();
        let prev = self.head;
        for a in &self.anchors {
            let n = search(frame, &prev, a.at, self.p.head_radius, &a.t, sc);
            let (dx, dy, s) = best(&sc.scores, n);
            if s < 0.6 {
                continue;
            }
            let (q, s) = refine(frame, &prev, [a.at[0] + dx as f32, a.at[1] + dy as f32], &a.t, 3, sc);
            self.src.push(a.at);
            self.dst.push(prev.apply(q));
            self.w0.push(s.max(0.0));
        }
        if self.src.len() < 3 {
            return 0.0;
        }
        let Some(m) = Affine::fit_robust(&self.src, &self.dst, &self.w0, self.p.head_cut, &mut self.w) else {
            return 0.0;
        };
        self.head = m;
        let kept: f32 = self.w.iter().zip(&self.w0).map(|(w, w0)| if *w0 > 0.0 { w / w0 } else { 0.0 }).sum();
        (kept / self.anchors.len().max(1) as f32).clamp(0.0, 1.0)
    }

    /// Best prior-weighted match around canonical `c`; returns (position, raw score, cost).
    fn match_point(&self, frame: &Frame, k: usize, c: [f32; 2], sc: &mut Scratch) -> ([f32; 2], f32, f32) {
        let n = search(frame, &self.head, c, self.p.radius, &self.templates[k], sc);
        let r = (n / 2) as isize;
        let neutral = self.init[fcp(TRACKED[k])];
        let sg = self.sigma[k];
        let mut best = ([0f32; 2], f32::NEG_INFINITY, f32::NEG_INFINITY);
        for (idx, &s) in sc.scores[..n * n].iter().enumerate() {
            let p = [c[0] + ((idx % n) as isize - r) as f32, c[1] + ((idx / n) as isize - r) as f32];
            let ex = (p[0] - neutral[0]) / sg[0];
            let ey = (p[1] - neutral[1]) / sg[1];
            let cost = s - self.p.prior * (ex * ex + ey * ey);
            if cost > best.2 {
                best = (p, s, cost);
            }
        }
        best
    }

    fn track(&mut self, frame: &Frame, sc: &mut Scratch) -> (FcpSet, Confidence) {
        let head_conf = self.update_head(frame, sc);
        let mut conf = [head_conf; NUM_FCP];
        for (k, &id) in TRACKED.iter().enumerate() {
            let neutral = self.init[fcp(id)];
            let c = [self.u[k][0].round(), self.u[k][1].round()];
            let mut m = self.match_point(frame, k, c, sc);
            let sg = self.sigma[k];
            let far = ((self.u[k][0] - neutral[0]) / sg[0]).hypot((self.u[k][1] - neutral[1]) / sg[1]);
            if far > self.p.reacquire {
                let m2 = self.match_point(frame, k, [neutral[0].round(), neutral[1].round()], sc);
                if m2.2 > m.2 {
                    m = m2;
                }
            }
            if m.1 < self.p.fallback {
                if self.p.fallback_neutral {
                    self.u[k] = neutral;
                }
                conf[fcp(id)] = 0.25 * m.1.max(0.0);
                continue;
            }
            let (q, s) = refine(frame, &self.head, m.0, &self.templates[k], 3, sc);
            // A refinement that runs away from the integer peak is not trusted.
            self.u[k] = if (q[0] - m.0[0]).abs() <= 1.0 && (q[1] - m.0[1]).abs() <= 1.0 { q } else { m.0 };
            conf[fcp(id)] = s.clamp(0.0, 1.0);
        }
        let mut canon = self.init;
        for (k, &id) in TRACKED.iter().enumerate() {
            canon[fcp(id)] = self.u[k];
        }
        let du = |id: usize| {
            let k = TRACKED.iter().position(|&t| t == id).unwrap_or(0);
            [self.u[k][0] - self.init[fcp(id)][0], self.u[k][1] - self.init[fcp(id)][1]]
        };
        let (d1, d2) = (du(1), du(2));
        canon[fcp(4)] = [self.init[fcp(4)][0] + d1[0], self.init[fcp(4)][1] + d1[1]];
        canon[fcp(5)] = [self.init[fcp(5)][0] + d2[0], self.init[fcp(5)][1] + d2[1]];
        for id in 12..=20 {
            canon[fcp(id)][1] += jaw_weight(id) * d2[1];
        }
        (canon.map(|p| self.head.apply(p)), conf)
    }
}
