//! The deformable 2-D face model of the seed paper's section IV, extended to
//! both halves of the face: a mouth, two eyes with irises, two brows, a nose
//! and the face outline (whose jaw follows the lower lip), sitting in a skin
//! and background mesh that covers the whole frame so texture mode can move
//! the whole head.
//!
//! Every vertex follows one [`VertexRule`]. Rigid head motion (a similarity
//! estimated from the nose tip and the lower eyelids) is factored out first,
//! so the feature rules are written in the neutral (first-frame) frame; the
//! vertices tied to tracked FCPs are then set to those FCPs exactly.

use crate::geom::{self, Similarity, add, cross3, dot, inside_polygon, len, lerp, scale, sub, unit_or};
use crate::triangulate::{self, TriangulateError};
use fap::schema::fcp;
use fap::{FcpSet, Point};
use std::sync::Arc;
use thiserror::Error;

/// Why a model could not be built from a first frame.
#[derive(Debug, Error)]
pub enum ModelError {
    /// The first-frame points are degenerate (coincident, non-finite...).
    #[error("first-frame FCPs are degenerate: {0}")]
    Degenerate(&'static str),
    /// The neutral points do not make a valid triangulation.
    #[error("cannot triangulate the neutral face ({0:?}); are the first-frame FCPs plausible?")]
    Triangulation(TriangulateError),
    /// Frame size is zero or absurd.
    #[error("bad frame size {0}x{1}")]
    FrameSize(u32, u32),
}

/// How the two halves of the face are driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// Each half follows its own tracked points (a wink stays a wink).
    #[default]
    Independent,
    /// The paper's model: the subject's left half mirrors the motion of the
    /// right half (points 3, 6, 7, 10, 11 drive 23, 24, 25, 28, 29).
    Mirrored,
}

/// What a triangle depicts; the cartoon renderer colours by it and texture
/// mode paints [`Region::MouthInside`] as a cavity (it has no texture in a
/// closed-mouth keyframe).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Region {
    /// Outside the face outline (hair, neck, backdrop).
    Background,
    /// Face skin.
    Skin,
    /// The nose patch between the bridge, the wings and the tip.
    Nose,
    /// Upper lip.
    UpperLip,
    /// Lower lip.
    LowerLip,
    /// Between the inner lip contours (dark when the mouth opens).
    MouthInside,
    /// Between the eyelids (the iris is shaded inside it).
    EyeWhite,
    /// Eyebrow band.
    Brow,
}

/// How a vertex moves; public so tests and tools can check the contract.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VertexRule {
    /// Equal to FCP `index` (0-based) every frame.
    Tied(usize),
    /// Placed by a feature rule from the tracked points and first-frame
    /// features (lip contours, eyelid curves, brow band, nose wings).
    Feature,
    /// Skin, outline and head ring: rigid head motion plus a smooth share
    /// of nearby feature motion and of the jaw.
    Field,
    /// Moves rigidly with the head (eye corners, nose bridge).
    Rigid,
    /// Fixed to the frame (the border ring: the background stays put).
    Fixed,
}

/// The fixed connectivity of a model: shared by every posed [`Mesh`].
#[derive(Debug, Clone)]
pub struct Topology {
    /// Triangles as vertex indices, oriented so that [`geom::cross3`] is
    /// positive on the neutral face (a flip shows up as a sign change).
    pub triangles: Vec<[u16; 3]>,
    /// Region of each triangle.
    pub regions: Vec<Region>,
    /// Motion rule of each vertex.
    pub rules: Vec<VertexRule>,
    /// Short human-readable vertex names (for the documentation picture).
    pub labels: Vec<String>,
    /// Per-vertex shading factor in 0..1 for the cartoon (darker to the rim).
    pub shade: Vec<f32>,
}

/// One iris: a disc shaded inside the eye-white triangles, so the lids clip
/// it and a blink hides it with no extra geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iris {
    /// Centre in pixels.
    pub centre: Point,
    /// Radius in pixels (a quarter of the eye width: iris width = EW / 2).
    pub radius: f32,
}

/// A posed model: vertex positions in pixels of a `width` x `height` frame.
#[derive(Debug, Clone)]
pub struct Mesh {
    /// Vertex positions.
    pub vertices: Vec<Point>,
    /// Connectivity, regions and rules.
    pub topology: Arc<Topology>,
    /// Frame width the positions refer to.
    pub width: u32,
    /// Frame height the positions refer to.
    pub height: u32,
    /// Subject's right and left iris.
    pub irises: [Iris; 2],
}

impl Mesh {
    /// The same mesh in a frame of another size (for `--size`).
    pub fn scaled(&self, width: u32, height: u32) -> Mesh {
        let sx = width as f32 / self.width.max(1) as f32;
        let sy = height as f32 / self.height.max(1) as f32;
        let f = |p: Point| [(p[0] + 0.5) * sx - 0.5, (p[1] + 0.5) * sy - 0.5];
        Mesh {
            vertices: self.vertices.iter().map(|&p| f(p)).collect(),
            topology: self.topology.clone(),
            width,
            height,
            irises: self.irises.map(|i| Iris { centre: f(i.centre), radius: i.radius * (sx * sy).sqrt() }),
        }
    }

    /// Signed doubled areas of all triangles (> 0: unflipped).
    pub fn signed_areas(&self) -> Vec<f32> {
        let v = &self.vertices;
        self.topology
            .triangles
            .iter()
            .map(|t| cross3(v[usize::from(t[0])], v[usize::from(t[1])], v[usize::from(t[2])]))
            .collect()
    }
}

/// Per-side FCP indices: upper lid, lower lid, inner and outer eye corner,
/// brow inner and outer end.
struct Side {
    upper: usize,
    lower: usize,
    inner: usize,
    outer: usize,
    brow_in: usize,
    brow_out: usize,
    tag: char,
}

const SIDES: [Side; 2] = [
    Side {
        upper: fcp(6),
        lower: fcp(7),
        inner: fcp(8),
        outer: fcp(9),
        brow_in: fcp(10),
        brow_out: fcp(11),
        tag: 'r',
    },
    Side {
        upper: fcp(24),
        lower: fcp(25),
        inner: fcp(26),
        outer: fcp(27),
        brow_in: fcp(28),
        brow_out: fcp(29),
        tag: 'l',
    },
];

/// Points whose motion spreads into the skin around them.
const CONTROLS: [usize; 13] = [
    fcp(1),
    fcp(2),
    fcp(3),
    fcp(23),
    fcp(6),
    fcp(7),
    fcp(24),
    fcp(25),
    fcp(10),
    fcp(11),
    fcp(28),
    fcp(29),
    fcp(22),
];

/// First-frame features (the paper's MW, UL, LL, EW, EH, EBW, EBH...).
#[derive(Debug, Clone)]
struct Features {
    /// Upper / lower lip thickness at the centre (UL = |1-4|, LL = |5-2|).
    ul: f32,
    ll: f32,
    /// Brow band thickness and arch height, as fractions of EBW.
    brow_thick: [f32; 2],
    brow_arch: f32,
    /// Neutral nose wings relative to the nose tip.
    wings: [Point; 2],
    /// Least gap between the inner lip contours, so the mouth inside never
    /// has zero area (a closed mouth is a hairline, not a fold).
    lip_gap: f32,
}

/// Collects vertices (and, while building, their names and patches) in a
/// fixed order so the build and every pose agree on indices.
struct Pusher {
    pts: Vec<Point>,
    record: bool,
    labels: Vec<String>,
    tied: Vec<(usize, usize)>,
    tris: Vec<([usize; 3], Region)>,
    polys: Vec<Vec<usize>>,
}

impl Pusher {
    fn new(record: bool) -> Self {
        Pusher {
            pts: Vec::with_capacity(128),
            record,
            labels: vec![],
            tied: vec![],
            tris: vec![],
            polys: vec![],
        }
    }
    fn push(&mut self, p: Point, label: impl FnOnce() -> String) -> usize {
        self.pts.push(p);
        if self.record {
            self.labels.push(label());
        }
        self.pts.len() - 1
    }
    fn tied(&mut self, p: Point, j: usize) -> usize {
        let i = self.push(p, || format!("fcp{}", j + 1));
        if self.record {
            self.tied.push((i, j));
        }
        i
    }
    /// Triangles between two chains that share their end points.
    fn strip(&mut self, a: &[usize], b: &[usize], region: Region) {
        if !self.record {
            return;
        }
        let n = a.len() - 1;
        self.tris.push(([a[0], a[1], b[1]], region));
        for k in 1..n {
            self.tris.push(([a[k], a[k + 1], b[k]], region));
            if k + 1 < n {
                self.tris.push(([a[k + 1], b[k + 1], b[k]], region));
            }
        }
    }
}

/// `g(t) = t (2 - t)`: the contour leaves a corner steeply and is flat at its
/// apex, like a lip or eyelid.
fn ease(t: f32) -> f32 {
    t * (2.0 - t)
}

/// Point at `t` on the curve from corner `k` to apex `a` in the frame (`eu`, `ev`).
fn curve(k: Point, a: Point, t: f32, eu: Point, ev: Point) -> Point {
    let d = sub(a, k);
    add(k, add(scale(eu, dot(d, eu) * t), scale(ev, dot(d, ev) * ease(t))))
}

/// Perpendicular of `u` that points down the image (y grows).
fn perp_down(u: Point) -> Point {
    let v = [-u[1], u[0]];
    if v[1] < 0.0 { [-v[0], -v[1]] } else { v }
}

/// The feature vertices from head-frame controls `c` (the tied ones are
/// written at `c`; `pose` overwrites them with the exact FCPs afterwards).
fn layout_features(pu: &mut Pusher, c: &FcpSet, n: &FcpSet, f: &Features) {
    // Mouth: chains run from the right corner through the centre to the left.
    let (r, l, t, b) = (c[fcp(3)], c[fcp(23)], c[fcp(1)], c[fcp(2)]);
    let eu = unit_or(sub(l, r), [1.0, 0.0]);
    let ev = perp_down(eu);
    let dir = unit_or(sub(b, t), ev);
    let tb = dot(sub(b, t), dir).max(0.0);
    // Pressed lips shrink both thicknesses and the gap together, so the
    // four apexes stay strictly ordered whenever 1 is above 2.
    let need = f.ul + f.ll + f.lip_gap;
    let k = if need > tb { tb / need } else { 1.0 };
    let iu = add(t, scale(dir, f.ul * k));
    let il = sub(b, scale(dir, f.ll * k));
    let ir = pu.tied(r, fcp(3));
    let itop = pu.tied(t, fcp(1));
    let ibot = pu.tied(b, fcp(2));
    let il_ = pu.tied(l, fcp(23));
    let chain = |pu: &mut Pusher, apex_i: Option<usize>, apex: Point, name: &'static str| -> Vec<usize> {
        let mut out = vec![ir];
        for (tt, tag) in [(1.0 / 3.0, "1r"), (2.0 / 3.0, "2r")] {
            out.push(pu.push(curve(r, apex, tt, eu, ev), || format!("{name}{tag}")));
        }
        out.push(apex_i.unwrap_or_else(|| pu.push(apex, || format!("{name}c"))));
        for (tt, tag) in [(2.0 / 3.0, "2l"), (1.0 / 3.0, "1l")] {
            out.push(pu.push(curve(l, apex, tt, eu, ev), || format!("{name}{tag}")));
        }
        out.push(il_);
        out
    };
    let outer_u = chain(pu, Some(itop), t, "lipU");
    let inner_u = chain(pu, None, iu, "inU");
    let inner_l = chain(pu, None, il, "inL");
    let outer_l = chain(pu, Some(ibot), b, "lipD");
    pu.strip(&outer_u, &inner_u, Region::UpperLip);
    pu.strip(&inner_u, &inner_l, Region::MouthInside);
    pu.strip(&inner_l, &outer_l, Region::LowerLip);
    if pu.record {
        let mut poly = outer_u.clone();
        poly.extend(outer_l.iter().rev().skip(1).take(outer_l.len() - 2));
        pu.polys.push(poly);
    }

    for (si, s) in SIDES.iter().enumerate() {
        // Eye: corners are rigid (skull), lids are tied to 6/7 (24/25).
        let (ei, eo, up, lo) = (n[s.inner], n[s.outer], c[s.upper], c[s.lower]);
        let eu = unit_or(sub(eo, ei), [1.0, 0.0]);
        let ev = perp_down(eu);
        let tag = s.tag;
        let a0 = pu.push(ei, || format!("eyeIn{tag}"));
        let a1 = pu.push(curve(ei, up, 0.5, eu, ev), || format!("lidU1{tag}"));
        let a2 = pu.tied(up, s.upper);
        let a3 = pu.push(curve(eo, up, 0.5, eu, ev), || format!("lidU2{tag}"));
        let a4 = pu.push(eo, || format!("eyeOut{tag}"));
        let b1 = pu.push(curve(ei, lo, 0.5, eu, ev), || format!("lidD1{tag}"));
        let b2 = pu.tied(lo, s.lower);
        let b3 = pu.push(curve(eo, lo, 0.5, eu, ev), || format!("lidD2{tag}"));
        pu.strip(&[a0, a1, a2, a3, a4], &[a0, b1, b2, b3, a4], Region::EyeWhite);
        if pu.record {
            pu.polys.push(vec![a0, a1, a2, a3, a4, b3, b2, b1]);
        }

        // Brow: an arched band between the tied ends 10/11 (28/29).
        let (bi, bo) = (c[s.brow_in], c[s.brow_out]);
        let bl = len(sub(bo, bi));
        let eu = unit_or(sub(bo, bi), [1.0, 0.0]);
        let ev = perp_down(eu);
        let th = f.brow_thick[si];
        let mid = |t: f32| sub(lerp(bi, bo, t), scale(ev, f.brow_arch * bl * 4.0 * t * (1.0 - t)));
        let taper = |t: f32| (3.0 * t.min(1.0 - t)).min(1.0);
        let i0 = pu.tied(bi, s.brow_in);
        let i4 = pu.tied(bo, s.brow_out);
        let mut top = vec![i0];
        let mut bot = vec![i0];
        for (k, t) in [0.25f32, 0.5, 0.75].into_iter().enumerate() {
            top.push(
                pu.push(sub(mid(t), scale(ev, th * 0.45 * taper(t))), || format!("browU{}{tag}", k + 1)),
            );
            bot.push(
                pu.push(add(mid(t), scale(ev, th * 0.55 * taper(t))), || format!("browD{}{tag}", k + 1)),
            );
        }
        top.push(i4);
        bot.push(i4);
        pu.strip(&top, &bot, Region::Brow);
        if pu.record {
            let mut poly = top.clone();
            poly.extend(bot.iter().rev().skip(1).take(bot.len() - 2));
            pu.polys.push(poly);
        }
    }

    // Nose: the bridge (21) is rigid, the wings follow the tracked tip (22).
    let tip = c[fcp(22)];
    let nb = pu.push(n[fcp(21)], || "fcp21".into());
    let wr = pu.push(add(tip, f.wings[0]), || "wingR".into());
    let nt = pu.tied(tip, fcp(22));
    let wl = pu.push(add(tip, f.wings[1]), || "wingL".into());
    if pu.record {
        pu.tris.push(([nb, wr, nt], Region::Nose));
        pu.tris.push(([nb, nt, wl], Region::Nose));
        pu.polys.push(vec![nb, wr, nt, wl]);
    }
}

/// Everything `pose` needs beyond the topology.
#[derive(Debug, Clone)]
struct Motion {
    /// Neutral position of every vertex (image pixels of the first frame).
    neutral: Vec<Point>,
    /// Field vertices: (vertex, jaw weight, control weights).
    field: Vec<(usize, f32, [f32; CONTROLS.len()])>,
    /// Number of feature vertices (they come first).
    n_feature: usize,
    /// The head-ring vertices and the outline vertex each one rides on.
    ring: Vec<(usize, usize)>,
    /// The face outline (kept inside the frame, inside the ring).
    outline: Vec<usize>,
    /// Per vertex, the FCPs (bit `j` for index `j`) whose motion moves it:
    /// what a local correction of a fold has to blend.
    drivers: Vec<u32>,
    /// Per vertex, its neighbours in the mesh (for untangling skin).
    neighbours: Vec<Vec<u16>>,
}

/// How far inside the frame the head ring stays.
fn ring_margin(width: u32, height: u32) -> f32 {
    (0.04 * width.min(height) as f32).max(6.0)
}

/// The face model built from a neutral first frame.
#[derive(Debug, Clone)]
pub struct FaceModel {
    mode: Mode,
    neutral_fcp: FcpSet,
    width: u32,
    height: u32,
    features: Features,
    topology: Arc<Topology>,
    motion: Motion,
    /// Neutral head axes: x from the right to the left outer eye corner.
    ex: Point,
    iris_neutral: [Iris; 2],
    neutral_mesh: Mesh,
    /// Interocular distance of the first frame: the unit of every
    /// plausibility rule in [`FaceModel::sanitise`].
    iod: f32,
}

impl FaceModel {
    /// Builds the model from the first frame's 29 FCPs in a `width` x
    /// `height` frame; the first frame is assumed neutral (as in the paper).
    /// Lids or lips closed to a hairline in it are opened a little (there
    /// would be no eye or mouth area to build on); [`FaceModel::neutral_fcps`]
    /// returns the points used.
    pub fn from_neutral(n: &FcpSet, width: u32, height: u32, mode: Mode) -> Result<Self, ModelError> {
        if width == 0 || height == 0 || width > 16384 || height > 16384 {
            return Err(ModelError::FrameSize(width, height));
        }
        if n.iter().flatten().any(|v| !v.is_finite()) {
            return Err(ModelError::Degenerate("non-finite coordinate"));
        }
        let iod = fap::schema::iod(n);
        if iod < 8.0 {
            return Err(ModelError::Degenerate("outer eye corners 9 and 27 (nearly) coincide"));
        }
        let ex = unit_or(sub(n[fcp(27)], n[fcp(9)]), [1.0, 0.0]);
        let ey = perp_down(ex);
        let opened = open_neutral(n, iod, ey);
        let n = &opened;
        let ebw = |i: usize, o: usize| len(sub(n[o], n[i]));
        let features = Features {
            ul: len(sub(n[fcp(4)], n[fcp(1)])).min(0.3 * iod),
            ll: len(sub(n[fcp(2)], n[fcp(5)])).min(0.3 * iod),
            brow_thick: [0.2 * ebw(fcp(10), fcp(11)), 0.2 * ebw(fcp(28), fcp(29))],
            brow_arch: 0.08,
            wings: [
                add(scale(ex, -0.17 * iod), scale(ey, -0.04 * iod)),
                add(scale(ex, 0.17 * iod), scale(ey, -0.04 * iod)),
            ],
            lip_gap: LIP_GAP * iod,
        };

        let mut pu = Pusher::new(true);
        layout_features(&mut pu, n, n, &features);
        let n_feature = pu.pts.len();
        let mut rules = vec![VertexRule::Feature; n_feature];
        for &(i, j) in &pu.tied {
            rules[i] = VertexRule::Tied(j);
        }
        for (i, l) in pu.labels.iter().enumerate() {
            if l.starts_with("eyeIn") || l.starts_with("eyeOut") || l == "fcp21" {
                rules[i] = VertexRule::Rigid;
            }
        }
        let feature_polys: Vec<Vec<Point>> =
            pu.polys.iter().map(|p| p.iter().map(|&i| pu.pts[i]).collect()).collect();

        // Face outline: the jaw landmarks 12..20 and a forehead arc over them.
        let mut outline: Vec<usize> = Vec::new();
        for id in 12..=20 {
            outline.push(pu.push(n[fcp(id)], || format!("fcp{id}")));
            rules.push(VertexRule::Field);
        }
        let cm = lerp(n[fcp(12)], n[fcp(20)], 0.5);
        let a = len(sub(n[fcp(20)], n[fcp(12)])) * 0.5;
        for (k, deg) in [30.0f32, 60.0, 90.0, 120.0, 150.0].into_iter().enumerate() {
            let th = deg.to_radians();
            let p = add(cm, add(scale(ex, a * th.cos()), scale(ey, -0.95 * iod * th.sin())));
            outline.push(pu.push(p, || format!("head{}", k + 1)));
            rules.push(VertexRule::Field);
        }
        // Landmarks can sit almost on a brow's end (dlib puts jaw_16 at brow
        // height); push such outline points outwards so the outline keeps a
        // clearance from every feature and small motions cannot fold it.
        let feature_pts: Vec<Point> = feature_polys.iter().flatten().copied().collect();
        let centre =
            scale(outline.iter().fold([0.0, 0.0], |s, &i| add(s, pu.pts[i])), 1.0 / outline.len() as f32);
        let clearance = 0.14 * iod;
        let seg_dist = |p: Point, a: Point, b: Point| {
            let ab = sub(b, a);
            let t = (dot(sub(p, a), ab) / dot(ab, ab).max(1e-9)).clamp(0.0, 1.0);
            len(sub(p, add(a, scale(ab, t))))
        };
        for _ in 0..3 {
            for k in 0..outline.len() {
                let (prev, next) =
                    (outline[(k + outline.len() - 1) % outline.len()], outline[(k + 1) % outline.len()]);
                let i = outline[k];
                let base = pu.pts[i];
                let mut s = 1.0f32;
                while s < 1.3 {
                    let q = add(centre, scale(sub(base, centre), s + 0.01));
                    if q[0] < 2.0 || q[1] < 2.0 || q[0] > width as f32 - 3.0 || q[1] > height as f32 - 3.0 {
                        break;
                    }
                    let q = add(centre, scale(sub(base, centre), s));
                    let ok = feature_pts.iter().all(|&f| {
                        seg_dist(f, pu.pts[prev], q) >= clearance && seg_dist(f, q, pu.pts[next]) >= clearance
                    });
                    if ok {
                        break;
                    }
                    s += 0.01;
                }
                pu.pts[i] = add(centre, scale(sub(base, centre), s));
            }
        }
        // A face cropped by the frame edge: keep the outline inside the frame
        // (the fixed border ring must enclose everything).
        // (The same bound `place` applies, so the neutral pose is unchanged.)
        let mo = ring_margin(width, height);
        for &i in &outline {
            let p = pu.pts[i];
            pu.pts[i] = [p[0].clamp(mo, width as f32 - 1.0 - mo), p[1].clamp(mo, height as f32 - 1.0 - mo)];
        }
        let outline_poly: Vec<Point> = outline.iter().map(|&i| pu.pts[i]).collect();

        // Free skin vertices, in IOD units from the middle of the outer eye corners.
        let m0 = lerp(n[fcp(9)], n[fcp(27)], 0.5);
        let h = |x: f32, y: f32| add(m0, add(scale(ex, x * iod), scale(ey, y * iod)));
        let mut cands = vec![(h(0.0, -0.27), "glabella".to_string())];
        for (sx, tag) in [(-1.0f32, 'r'), (1.0, 'l')] {
            for (x, y, name) in [
                (0.3, -0.45, "forehead"),
                (0.62, -0.3, "temple"),
                (0.35, 0.2, "undereye"),
                (0.62, 0.42, "cheek"),
                (0.17, 0.16, "noseside"),
                (0.38, 0.56, "nasolabial"),
                (0.28, 1.05, "chinside"),
                (0.62, 0.82, "jawcheek"),
                (0.12, 0.58, "philtrum"),
            ] {
                cands.push((h(sx * x, y), format!("{name}{tag}")));
            }
        }
        cands.push((h(0.0, -0.55), "forehead".into()));
        cands.push((h(0.0, 1.1), "chin".into()));
        let min_gap = 0.06 * iod;
        for (p, name) in cands {
            let edges_clear = feature_polys.iter().chain(std::iter::once(&outline_poly)).all(|poly| {
                (0..poly.len()).all(|k| seg_dist(p, poly[k], poly[(k + 1) % poly.len()]) >= min_gap)
            });
            let free = inside_polygon(p, &outline_poly)
                && !feature_polys.iter().any(|poly| inside_polygon(p, poly))
                && edges_clear
                && pu.pts.iter().all(|&q| len(sub(p, q)) >= min_gap);
            if free {
                pu.push(p, || name);
                rules.push(VertexRule::Field);
            }
        }

        // Head ring (moves with the head) and the frame border (fixed).
        let centroid =
            scale(outline_poly.iter().fold([0.0, 0.0], |s, &p| add(s, p)), 1.0 / outline_poly.len() as f32);
        let (wf, hf) = (width as f32, height as f32);
        // Margin from the frame edge, so head motion rarely pushes the ring
        // out (and `place` clamps it inside the frame if it does).
        let margin = ring_margin(width, height);
        let mut ring = Vec::new();
        for (k, &p) in outline_poly.iter().enumerate() {
            let d = sub(p, centroid);
            let mut s = 1.3f32;
            while s > 1.0 {
                let q = add(centroid, scale(d, s));
                if q[0] >= margin && q[1] >= margin && q[0] <= wf - 1.0 - margin && q[1] <= hf - 1.0 - margin
                {
                    break;
                }
                s -= 0.02;
            }
            let q = add(centroid, scale(d, s));
            // Near the frame edge a ring point only makes slivers with the
            // border ring (which then fold as the head moves): leave it out.
            let edge = q[0].min(q[1]).min(wf - 1.0 - q[0]).min(hf - 1.0 - q[1]);
            if s >= 1.08 && edge >= 2.0 * margin && pu.pts.iter().all(|&o| len(sub(q, o)) >= min_gap) {
                ring.push((pu.push(q, || format!("ring{}", k + 1)), outline[k]));
                rules.push(VertexRule::Field);
            }
        }
        let mut border = Vec::new();
        let corners = [[-3.0, -3.0], [wf + 2.0, -3.0], [wf + 2.0, hf + 2.0], [-3.0, hf + 2.0]];
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            let out = perp_down(unit_or(sub(b, a), [1.0, 0.0]));
            // perp_down points down; outward is "left" of a clockwise walk.
            let outward = [b[1] - a[1], a[0] - b[0]];
            let outward = unit_or(outward, out);
            border.push(a);
            for t in [0.25f32, 0.5, 0.75] {
                let bulge = 6.0 * (std::f32::consts::PI * t).sin();
                border.push(add(lerp(a, b, t), scale(outward, bulge)));
            }
        }
        for (k, &p) in border.iter().enumerate() {
            pu.push(p, || format!("frame{}", k + 1));
            rules.push(VertexRule::Fixed);
        }
        let pts = pu.pts.clone();

        // Skin and background: Delaunay over every vertex on or outside a
        // feature outline (the inner lip contours stay out), outlines forced in.
        let inner_lip: Vec<usize> = (0..n_feature)
            .filter(|&i| pu.labels[i].starts_with("inU") || pu.labels[i].starts_with("inL"))
            .collect();
        let used: Vec<usize> = (0..pts.len()).filter(|i| !inner_lip.contains(i)).collect();
        let sub_pts: Vec<Point> = used.iter().map(|&i| pts[i]).collect();
        let local = |g: usize| used.iter().position(|&u| u == g).unwrap_or(0);
        let mut tris = triangulate::delaunay(&sub_pts).map_err(ModelError::Triangulation)?;
        let mut constraints = Vec::new();
        for poly in pu.polys.iter().chain(std::iter::once(&outline)) {
            for k in 0..poly.len() {
                constraints.push((local(poly[k]), local(poly[(k + 1) % poly.len()])));
            }
        }
        triangulate::enforce_edges(&sub_pts, &mut tris, &constraints).map_err(ModelError::Triangulation)?;
        let mut triangles: Vec<([usize; 3], Region)> = Vec::new();
        for t in tris {
            let g = t.map(|i| used[i]);
            let c = scale(add(add(pts[g[0]], pts[g[1]]), pts[g[2]]), 1.0 / 3.0);
            if feature_polys.iter().any(|poly| inside_polygon(c, poly)) {
                continue;
            }
            let region = if inside_polygon(c, &outline_poly) { Region::Skin } else { Region::Background };
            triangles.push((g, region));
        }
        triangles.extend(pu.tris.iter().copied());

        // The tiling must cover the border polygon exactly once.
        let total: f32 =
            triangles.iter().map(|(t, _)| cross3(pts[t[0]], pts[t[1]], pts[t[2]]).abs() * 0.5).sum();
        let want = geom::polygon_area(&border);
        if (total - want).abs() > 1e-3 * want {
            return Err(ModelError::Degenerate(
                "feature outlines overlap (the mesh does not tile the frame)",
            ));
        }

        let mut labels = pu.labels;
        labels.truncate(pts.len());
        let topology = Topology {
            triangles: vec![],
            regions: triangles.iter().map(|(_, r)| *r).collect(),
            shade: shade_of(&pts, &outline_poly, centroid),
            rules,
            labels,
        };
        let iris_neutral = [0, 1].map(|si| {
            let s = &SIDES[si];
            let (ei, eo) = (n[s.inner], n[s.outer]);
            let ev = perp_down(unit_or(sub(eo, ei), [1.0, 0.0]));
            let mid = lerp(ei, eo, 0.5);
            let lid_mid = lerp(n[s.upper], n[s.lower], 0.5);
            Iris { centre: add(mid, scale(ev, dot(sub(lid_mid, mid), ev))), radius: len(sub(eo, ei)) * 0.25 }
        });

        let ring_ids: Vec<usize> = ring.iter().map(|r| r.0).collect();
        let field = field_weights(&topology.rules, &pts, n, iod, ex, &ring_ids, &outline[..9]);
        let mut model = FaceModel {
            mode,
            neutral_fcp: *n,
            width,
            height,
            features,
            topology: Arc::new(topology),
            motion: Motion {
                neutral: pts.clone(),
                field,
                n_feature,
                ring,
                outline: outline.clone(),
                drivers: vec![],
                neighbours: vec![],
            },
            ex,
            iris_neutral,
            iod,
            neutral_mesh: Mesh {
                vertices: vec![],
                topology: Arc::new(empty_topology()),
                width,
                height,
                irises: iris_neutral,
            },
        };
        model.motion.drivers = drivers_of(&model.topology, &model.motion);
        // Orientation: from the neutral face, or from an opened mouth for the
        // (zero-area) mouth-inside triangles of a closed neutral mouth.
        let mut open = *n;
        open[fcp(2)] = add(open[fcp(2)], scale(ey, 0.3 * iod));
        let open_pose = model.place(&open);
        let mut oriented = Vec::with_capacity(triangles.len());
        for (t, _) in &triangles {
            let mut a = cross3(pts[t[0]], pts[t[1]], pts[t[2]]);
            if a.abs() < 0.5 {
                a = cross3(open_pose[t[0]], open_pose[t[1]], open_pose[t[2]]);
            }
            let t = t.map(|i| i as u16);
            oriented.push(if a < 0.0 { [t[0], t[2], t[1]] } else { t });
        }
        if let Some(topo) = Arc::get_mut(&mut model.topology) {
            topo.triangles = oriented;
        }
        let mut neighbours = vec![Vec::new(); model.motion.neutral.len()];
        for t in &model.topology.triangles {
            for k in 0..3 {
                for d in [1, 2] {
                    let (a, b) = (usize::from(t[k]), t[(k + d) % 3]);
                    if !neighbours[a].contains(&b) {
                        neighbours[a].push(b);
                    }
                }
            }
        }
        model.motion.neighbours = neighbours;
        // The neutral mesh is the last resort of `pose`, so it must itself
        // be strictly fold-free.
        let neutral_mesh = model.pose_uncorrected(n);
        if model.folded(&neutral_mesh.vertices) {
            return Err(ModelError::Degenerate("the neutral mesh has a zero-area or folded triangle"));
        }
        model.neutral_mesh = neutral_mesh;
        tracing::debug!(
            vertices = model.motion.neutral.len(),
            triangles = model.topology.triangles.len(),
            ?mode,
            "face model built"
        );
        Ok(model)
    }

    /// The connectivity shared by every pose.
    pub fn topology(&self) -> &Arc<Topology> {
        &self.topology
    }

    /// The mesh of the first frame: the texture coordinates of texture mode.
    pub fn neutral_mesh(&self) -> &Mesh {
        &self.neutral_mesh
    }

    /// The driving mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The first-frame FCPs the model was built from.
    pub fn neutral_fcps(&self) -> &FcpSet {
        &self.neutral_fcp
    }

    /// Rigid head motion from the first frame to `q`: rotation and scale of
    /// the lower-eyelid line (lower lids move least in blinks and winks),
    /// translation of the nose tip unless a head turn makes it run away from
    /// the eyes. Clamped so bad input cannot blow it up.
    pub fn head_motion(&self, q: &FcpSet) -> Similarity {
        let n = &self.neutral_fcp;
        let v0 = sub(n[fcp(25)], n[fcp(7)]);
        let v1 = sub(q[fcp(25)], q[fcp(7)]);
        let d = dot(v0, v0);
        let mut z = [(v1[0] * v0[0] + v1[1] * v0[1]) / d, (v1[1] * v0[0] - v1[0] * v0[1]) / d];
        let s = len(z);
        if !s.is_finite() || d < 1e-6 {
            z = [1.0, 0.0];
        } else if !(0.25..=4.0).contains(&s) {
            z = scale(z, s.clamp(0.25, 4.0) / s);
        }
        // Translation: the nose tip follows in-plane motion best, but it
        // protrudes, so when the head turns (yaw/pitch, which a 2-D model
        // cannot show) it runs ahead of the face. Where it disagrees with the
        // lower eyelids by much more than expressions explain, trust the lids.
        let lid0 = lerp(n[fcp(7)], n[fcp(25)], 0.5);
        let lid1 = lerp(q[fcp(7)], q[fcp(25)], 0.5);
        let by_lids = Similarity { origin: lid0, target: lid1, z };
        let predicted = by_lids.apply(n[fcp(22)]);
        let r = sub(q[fcp(22)], predicted);
        let tol = 0.08 * fap::schema::iod(n) * len(z);
        let wn = (-(dot(r, r) / (tol * tol).max(1e-6))).exp();
        let target = add(predicted, scale(r, wn));
        if target.iter().any(|v| !v.is_finite()) {
            return Similarity::identity(n[fcp(22)]);
        }
        Similarity { origin: n[fcp(22)], target, z }
    }

    /// Vertex positions for FCPs `q`, without the exact tie-up.
    fn place(&self, q: &FcpSet) -> Vec<Point> {
        let sim = self.head_motion(q);
        self.place_controls(&self.controls(q, &sim), &sim)
    }

    /// The FCPs in the head (neutral) frame; in mirrored mode the left half
    /// is replaced by the mirrored motion of the right half.
    fn controls(&self, q: &FcpSet, sim: &Similarity) -> FcpSet {
        let n = &self.neutral_fcp;
        let mut c = [[0.0f32; 2]; fap::NUM_FCP];
        for (ci, &qi) in c.iter_mut().zip(q) {
            *ci = sim.invert(qi);
        }
        if self.mode == Mode::Mirrored {
            let ex = self.ex;
            for (r, l) in [(3, 23), (6, 24), (7, 25), (10, 28), (11, 29)] {
                let d = sub(c[fcp(r)], n[fcp(r)]);
                let m = sub(d, scale(ex, 2.0 * dot(d, ex)));
                c[fcp(l)] = add(n[fcp(l)], m);
            }
        }
        c
    }

    /// Vertex positions for head-frame controls `c` under head motion `sim`.
    fn place_controls(&self, c: &FcpSet, sim: &Similarity) -> Vec<Point> {
        let n = &self.neutral_fcp;
        let mut pu = Pusher::new(false);
        layout_features(&mut pu, c, n, &self.features);
        let mut head = pu.pts;
        let m = &self.motion;
        head.extend_from_slice(&m.neutral[m.n_feature..]);
        let disp: Vec<Point> = CONTROLS.iter().map(|&j| sub(c[j], n[j])).collect();
        let jaw = sub(c[fcp(2)], n[fcp(2)]);
        for (v, wj, w) in &m.field {
            let mut d = [0.0f32; 2];
            for (wk, dk) in w.iter().zip(&disp) {
                d = add(d, scale(*dk, *wk));
            }
            d = add(scale(jaw, *wj), scale(d, 1.0 - wj));
            head[*v] = add(head[*v], d);
        }
        let mut out = head;
        for (p, rule) in out.iter_mut().zip(&self.topology.rules) {
            if *rule != VertexRule::Fixed {
                *p = sim.apply(*p);
            }
        }
        // Each ring vertex keeps its (rotated, scaled) offset from its outline
        // vertex, so the jaw cannot overtake it, and stays inside the fixed
        // border ring, so no background triangle folds.
        let m = 0.5 * ring_margin(self.width, self.height);
        let (xmax, ymax) = (self.width as f32 - 1.0 - m, self.height as f32 - 1.0 - m);
        let [zr, zi] = sim.z;
        let mo = 2.0 * m;
        let (oxmax, oymax) = (self.width as f32 - 1.0 - mo, self.height as f32 - 1.0 - mo);
        for &o in &self.motion.outline {
            out[o] = [out[o][0].clamp(mo, oxmax.max(mo)), out[o][1].clamp(mo, oymax.max(mo))];
        }
        for &(i, o) in &self.motion.ring {
            let d = sub(self.motion.neutral[i], self.motion.neutral[o]);
            let d = [zr * d[0] - zi * d[1], zi * d[0] + zr * d[1]];
            // Shorten the offset (rather than clamp each axis) so the ring
            // keeps its order along the outline near the frame edge.
            let o = out[o];
            let mut t = 1.0f32;
            for (c, hi) in [(0, xmax.max(m)), (1, ymax.max(m))] {
                if o[c] + d[c] > hi && d[c] > 0.0 {
                    t = t.min((hi - o[c]) / d[c]);
                }
                if o[c] + d[c] < m && d[c] < 0.0 {
                    t = t.min((m - o[c]) / d[c]);
                }
            }
            let p = add(o, scale(d, t.max(0.0)));
            out[i] = [p[0].clamp(m, xmax.max(m)), p[1].clamp(m, ymax.max(m))];
        }
        out
    }

    /// Poses the model for one frame's FCPs. The result never has a folded
    /// or zero-area triangle (every doubled signed area exceeds
    /// [`MIN_AREA2`]·IOD²), whatever a peer sends.
    ///
    /// `q` is **sane** (see [`FaceModel::is_sane`]) when the pose with every
    /// driving tied vertex set to its FCP (in mirrored mode the left half
    /// mirrored) is already strictly fold-free in that sense; then every such
    /// vertex equals its FCP bit for bit. Tracked real faces are sane except
    /// on tracking failures: lids crossed or closed to within a hairline,
    /// the lower lip on or above the upper one, corners inside the lip
    /// mid-points, points far from the face.
    ///
    /// Otherwise, in order, until the mesh is fold-free:
    /// 1. the free skin, outline and head-ring vertices of the folded
    ///    triangles are untangled (every tied vertex still equals its FCP);
    /// 2. [`FaceModel::sanitise`] moves the implausible points in the head
    ///    frame (tied vertices of untouched points still equal their FCPs);
    /// 3. the FCPs that move the folded triangles, then if need be all of
    ///    them, are blended towards the neutral face under the same head
    ///    motion, keeping the largest fold-free share (bisection);
    /// 4. the neutral mesh (checked fold-free when the model was built).
    pub fn pose(&self, q: &FcpSet) -> Mesh {
        let sim = self.head_motion(q);
        let irises =
            self.iris_neutral.map(|i| Iris { centre: sim.apply(i.centre), radius: i.radius * sim.scale() });
        let mesh = |vertices| Mesh {
            vertices,
            topology: self.topology.clone(),
            width: self.width,
            height: self.height,
            irises,
        };
        let c = self.controls(q, &sim);
        let exact = self.tie(self.place_controls(&c, &sim), q, &[false; fap::NUM_FCP]);
        if !self.folded(&exact) {
            return mesh(exact);
        }
        let mut untangled = exact;
        if self.untangle(&mut untangled) {
            tracing::trace!("pose: skin untangled");
            return mesh(untangled);
        }
        let (c, moved) = self.sanitise(&c);
        let fixed = self.tie(self.place_controls(&c, &sim), q, &moved);
        if !self.folded(&fixed) {
            tracing::trace!("pose: implausible FCPs moved");
            return mesh(fixed);
        }
        // Blend only the FCPs that move the folded triangles, widening the
        // set while the folds move on; the rest of the face keeps its motion.
        let n = &self.neutral_fcp;
        let mut mask = 0u32;
        let mut current = fixed;
        for _ in 0..LOCAL_ROUNDS {
            let grown = mask | self.drivers_of_folds(&current);
            if grown == mask {
                break;
            }
            mask = grown;
            let mut tied = moved;
            for (j, t) in tied.iter_mut().enumerate() {
                *t |= mask & (1 << j) != 0;
            }
            let blend = |t: f32| -> Vec<Point> {
                let mut b = c;
                for (j, bi) in b.iter_mut().enumerate() {
                    if mask & (1 << j) != 0 {
                        *bi = lerp(n[j], *bi, t);
                    }
                }
                self.tie(self.place_controls(&b, &sim), q, &tied)
            };
            let base = blend(0.0);
            if self.folded(&base) {
                current = base;
                continue;
            }
            let (lo, best) = self.largest_fold_free(base, blend);
            tracing::trace!(share = lo, mask, "pose: FCPs near a fold blended towards neutral");
            return mesh(best);
        }
        let blend = |t: f32| -> Vec<Point> {
            let mut b = *n;
            for (bi, ci) in b.iter_mut().zip(&c) {
                *bi = lerp(*bi, *ci, t);
            }
            self.place_controls(&b, &sim)
        };
        let base = blend(0.0);
        if self.folded(&base) {
            tracing::trace!("pose: head-moved neutral folds, neutral mesh used");
            return Mesh { irises: self.iris_neutral, ..self.neutral_mesh.clone() };
        }
        let (lo, best) = self.largest_fold_free(base, blend);
        tracing::trace!(share = lo, "pose: blended towards neutral");
        mesh(best)
    }

    /// Whether `q` is sane: posing it needs no correction, so every driving
    /// tied vertex equals its FCP (the contract of [`FaceModel::pose`]).
    pub fn is_sane(&self, q: &FcpSet) -> bool {
        !self.folded(&self.pose_uncorrected(q).vertices)
    }

    /// The uncorrected pose: tied vertices at their FCPs, folds and all
    /// (what [`FaceModel::pose`] returns for sane input; for diagnostics).
    pub fn pose_uncorrected(&self, q: &FcpSet) -> Mesh {
        let sim = self.head_motion(q);
        let vertices =
            self.tie(self.place_controls(&self.controls(q, &sim), &sim), q, &[false; fap::NUM_FCP]);
        let irises =
            self.iris_neutral.map(|i| Iris { centre: sim.apply(i.centre), radius: i.radius * sim.scale() });
        Mesh { vertices, topology: self.topology.clone(), width: self.width, height: self.height, irises }
    }

    /// Sets every driving tied vertex whose FCP was not `moved` to the FCP
    /// exactly (the layout put it at the round trip through the head frame).
    fn tie(&self, mut vertices: Vec<Point>, q: &FcpSet, moved: &[bool; fap::NUM_FCP]) -> Vec<Point> {
        let left: [usize; 5] = [fcp(23), fcp(24), fcp(25), fcp(28), fcp(29)];
        for (p, rule) in vertices.iter_mut().zip(&self.topology.rules) {
            if let VertexRule::Tied(j) = *rule
                && !moved[j]
                && (self.mode == Mode::Independent || !left.contains(&j))
            {
                *p = q[j];
            }
        }
        vertices
    }

    /// Moves the free (skin, outline, head-ring) vertices of folded triangles
    /// towards the mean of their neighbours, a few rounds, widening to their
    /// free neighbours after half of them: a fold that is only skin lagging
    /// behind a feature is undone without moving any tracked point. Returns
    /// whether the result is fold-free.
    fn untangle(&self, v: &mut [Point]) -> bool {
        let min = MIN_AREA2 * self.iod * self.iod;
        let rules = &self.topology.rules;
        let nb = &self.motion.neighbours;
        let mut movable = vec![false; v.len()];
        for round in 0..UNTANGLE_ROUNDS {
            movable.iter_mut().for_each(|m| *m = false);
            let mut any = false;
            for t in &self.topology.triangles {
                let [a, b, c] = t.map(usize::from);
                let area = cross3(v[a], v[b], v[c]);
                if area.is_nan() || area <= min {
                    any = true;
                    for i in [a, b, c] {
                        movable[i] |= rules[i] == VertexRule::Field;
                    }
                }
            }
            if !any {
                return true;
            }
            if round >= UNTANGLE_ROUNDS / 2 {
                let seeds: Vec<usize> = (0..v.len()).filter(|&i| movable[i]).collect();
                for i in seeds {
                    for &j in &nb[i] {
                        movable[usize::from(j)] |= rules[usize::from(j)] == VertexRule::Field;
                    }
                }
            }
            let old = v.to_vec();
            let mut moved = false;
            for (i, p) in v.iter_mut().enumerate() {
                if movable[i] && !nb[i].is_empty() {
                    let s = nb[i].iter().fold([0.0f32; 2], |s, &j| add(s, old[usize::from(j)]));
                    *p = scale(s, 1.0 / nb[i].len() as f32);
                    moved = true;
                }
            }
            if !moved {
                return false;
            }
        }
        !self.folded(v)
    }

    /// The drivers (bit mask over FCP indices) of every folded triangle.
    fn drivers_of_folds(&self, v: &[Point]) -> u32 {
        let min = MIN_AREA2 * self.iod * self.iod;
        let d = &self.motion.drivers;
        let mut m = 0;
        for t in &self.topology.triangles {
            let [a, b, c] = t.map(usize::from);
            let area = cross3(v[a], v[b], v[c]);
            if area.is_nan() || area <= min {
                m |= d[a] | d[b] | d[c];
            }
        }
        m
    }

    /// Bisects the blend share `t` in 0..1 (`blend(0)` = `base`, known not to
    /// fold) for the largest share whose mesh does not fold; returns it and its mesh.
    fn largest_fold_free(&self, base: Vec<Point>, blend: impl Fn(f32) -> Vec<Point>) -> (f32, Vec<Point>) {
        let (mut lo, mut hi, mut best) = (0.0f32, 1.0f32, base);
        for _ in 0..BISECTION_STEPS {
            let t = 0.5 * (lo + hi);
            let v = blend(t);
            if self.folded(&v) {
                hi = t;
            } else {
                lo = t;
                best = v;
            }
        }
        (lo, best)
    }

    /// True if some triangle is turned over, (nearly) zero-area or not finite.
    fn folded(&self, v: &[Point]) -> bool {
        let min = MIN_AREA2 * self.iod * self.iod;
        self.topology.triangles.iter().any(|t| {
            let a = cross3(v[usize::from(t[0])], v[usize::from(t[1])], v[usize::from(t[2])]);
            a.is_nan() || a <= min
        })
    }

    /// Moves head-frame controls `c` into a plausible face (IOD units, head
    /// axes: x from the subject's right to left eye, y down); returns the
    /// result and which points it moved. The rules, in order:
    /// every point within 0.8 IOD of neutral (the chin point 2 within 1.0);
    /// the nose tip between the inner eye corners and above the upper lip;
    /// mouth corners at least 0.4·MW apart and in order, lip mid-points in the
    /// middle half between them, lower lip at least 0.02 below the upper;
    /// each lid in the middle half of its eye, the lower lid at least 0.005
    /// below the upper; brow ends in order, at least half their neutral
    /// length apart and 0.08 above the eye.
    pub fn sanitise(&self, c: &FcpSet) -> (FcpSet, [bool; fap::NUM_FCP]) {
        let (n, d) = (&self.neutral_fcp, self.iod);
        let (ex, ey) = (self.ex, perp_down(self.ex));
        let to = |p: Point| [dot(p, ex), dot(p, ey)];
        let mut l: Vec<Point> = c.iter().map(|&p| to(p)).collect();
        let ln: Vec<Point> = n.iter().map(|&p| to(p)).collect();
        let orig = l.clone();

        for (j, (p, q)) in l.iter_mut().zip(&ln).enumerate() {
            let r = if j == fcp(2) { 1.0 } else { 0.8 } * d;
            let off = sub(*p, *q);
            let k = len(off);
            if k.is_nan() || k > r {
                *p = if k.is_finite() { add(*q, scale(off, r / k)) } else { *q };
            }
        }
        // Two values kept at least `gap` apart in order (a below b), moved
        // symmetrically about their middle when they are not.
        let order = |a: &mut f32, b: &mut f32, gap: f32| {
            if *b - *a < gap {
                let m = 0.5 * (*a + *b);
                *a = m - 0.5 * gap;
                *b = m + 0.5 * gap;
            }
        };
        let (xa, xb) = (ln[fcp(26)][0].min(ln[fcp(8)][0]), ln[fcp(26)][0].max(ln[fcp(8)][0]));
        l[fcp(22)][0] = l[fcp(22)][0].clamp(xa, xb);

        // Mouth.
        let mw = (ln[fcp(23)][0] - ln[fcp(3)][0]).abs();
        let (mut xr, mut xl) = (l[fcp(3)][0], l[fcp(23)][0]);
        order(&mut xr, &mut xl, 0.4 * mw);
        (l[fcp(3)][0], l[fcp(23)][0]) = (xr, xl);
        let w = xl - xr;
        for j in [fcp(1), fcp(2)] {
            l[j][0] = l[j][0].clamp(xr + 0.25 * w, xl - 0.25 * w);
        }
        l[fcp(1)][1] = l[fcp(1)][1].max(l[fcp(22)][1] + 0.08 * d);
        let (mut yt, mut yb) = (l[fcp(1)][1], l[fcp(2)][1]);
        order(&mut yt, &mut yb, 0.02 * d);
        (l[fcp(1)][1], l[fcp(2)][1]) = (yt, yb);

        for s in &SIDES {
            let (ci, co) = (ln[s.inner], ln[s.outer]);
            let (lo, hi) = (ci[0].min(co[0]), ci[0].max(co[0]));
            let q = 0.25 * (hi - lo);
            for j in [s.upper, s.lower] {
                l[j][0] = l[j][0].clamp(lo + q, hi - q);
            }
            let (mut yu, mut yl) = (l[s.upper][1], l[s.lower][1]);
            order(&mut yu, &mut yl, 0.005 * d);
            (l[s.upper][1], l[s.lower][1]) = (yu, yl);
            let top = yu.min(ci[1]).min(co[1]) - 0.08 * d;
            for j in [s.brow_in, s.brow_out] {
                l[j][1] = l[j][1].min(top);
            }
            // Brow ends in their neutral order along x.
            let sign = if ln[s.brow_out][0] >= ln[s.brow_in][0] { 1.0 } else { -1.0 };
            let span = 0.5 * (ln[s.brow_out][0] - ln[s.brow_in][0]).abs();
            let (mut a, mut b) = (sign * l[s.brow_in][0], sign * l[s.brow_out][0]);
            order(&mut a, &mut b, span);
            (l[s.brow_in][0], l[s.brow_out][0]) = (sign * a, sign * b);
        }

        let mut out = *c;
        let mut moved = [false; fap::NUM_FCP];
        for j in 0..fap::NUM_FCP {
            if l[j] != orig[j] {
                moved[j] = true;
                out[j] = add(scale(ex, l[j][0]), scale(ey, l[j][1]));
            }
        }
        (out, moved)
    }
}

/// Least doubled signed area of a posed triangle, in IOD²: far above f32
/// rounding at frame coordinates, far below any triangle a face shows.
pub const MIN_AREA2: f32 = 1e-5;

/// Least gap between the inner lip contours, in IOD.
const LIP_GAP: f32 = 0.004;

/// Rounds of skin untangling before any tracked point is moved.
const UNTANGLE_ROUNDS: usize = 8;

/// Rounds of widening the set of FCPs blended locally before the whole
/// face is blended.
const LOCAL_ROUNDS: usize = 3;

/// Bisection steps of the blend towards the neutral face (share to 1/256).
const BISECTION_STEPS: usize = 8;

/// A first frame caught mid-blink or with pressed lips has no eye or mouth
/// area to build on: the lids are opened to at least 0.03 IOD and the lips to
/// 0.06 IOD (the shared clips' first frames have ≥ 0.063 and ≥ 0.105) (symmetrically along the head's vertical `ey`); open features are
/// returned unchanged.
fn open_neutral(n: &FcpSet, iod: f32, ey: Point) -> FcpSet {
    let mut out = *n;
    let pairs = [(fcp(6), fcp(7), 0.03), (fcp(24), fcp(25), 0.03), (fcp(1), fcp(2), 0.06)];
    for (up, lo, gap) in pairs {
        let g = dot(sub(n[lo], n[up]), ey);
        if g < gap * iod {
            let push = scale(ey, 0.5 * (gap * iod - g));
            out[up] = sub(n[up], push);
            out[lo] = add(n[lo], push);
            if up == fcp(1) {
                // The inner lip points go with their outer ones.
                out[fcp(4)] = sub(n[fcp(4)], push);
                out[fcp(5)] = add(n[fcp(5)], push);
            }
        }
    }
    out
}

/// Which FCPs move each vertex (see [`Motion::drivers`]): a tied vertex its
/// own, a feature vertex those of its feature, a field vertex the controls
/// with a noticeable weight (and the chin for the jaw), a ring vertex those
/// of the outline vertex it rides on.
fn drivers_of(topology: &Topology, motion: &Motion) -> Vec<u32> {
    let bits = |ids: &[usize]| ids.iter().fold(0u32, |m, &j| m | (1 << j));
    let mut out: Vec<u32> = topology
        .rules
        .iter()
        .zip(&topology.labels)
        .map(|(rule, label)| match *rule {
            VertexRule::Tied(j) => 1 << j,
            VertexRule::Feature => {
                let side = if label.ends_with('l') { &SIDES[1] } else { &SIDES[0] };
                if ["lipU", "inU", "inL", "lipD"].iter().any(|p| label.starts_with(p)) {
                    bits(&[fcp(1), fcp(2), fcp(3), fcp(23)])
                } else if label.starts_with("lid") {
                    bits(&[side.upper, side.lower])
                } else if label.starts_with("brow") {
                    bits(&[side.brow_in, side.brow_out])
                } else {
                    bits(&[fcp(22)])
                }
            }
            _ => 0,
        })
        .collect();
    for (v, wj, w) in &motion.field {
        let mut m = if *wj > 0.01 { 1 << fcp(2) } else { 0 };
        for (wk, &j) in w.iter().zip(&CONTROLS) {
            if *wk * (1.0 - wj) > 0.01 {
                m |= 1 << j;
            }
        }
        out[*v] |= m;
    }
    for &(i, o) in &motion.ring {
        out[i] |= out[o];
    }
    out
}

fn empty_topology() -> Topology {
    Topology { triangles: vec![], regions: vec![], rules: vec![], labels: vec![], shade: vec![] }
}

/// Cartoon shading: 1 at the face centre falling to ~0.7 at the outline and
/// beyond, a cheap stand-in for light on a rounded face.
fn shade_of(pts: &[Point], outline: &[Point], centre: Point) -> Vec<f32> {
    let r = outline.iter().map(|&p| len(sub(p, centre))).fold(1.0f32, f32::max);
    pts.iter().map(|&p| (1.0 - 0.3 * (len(sub(p, centre)) / r).powi(2)).clamp(0.55, 1.0)).collect()
}

/// Weights of the skin field: Gaussian falloff around each control point
/// (sigma 0.2 IOD, total capped at 1) and the jaw weight, which is 1 on the
/// chin below the lower lip and fades to 0 at the mouth-corner line and
/// towards the ears (the paper: the jaw follows point 2).
fn field_weights(
    rules: &[VertexRule],
    pts: &[Point],
    n: &FcpSet,
    iod: f32,
    ex: Point,
    ring: &[usize],
    outline_fcps: &[usize],
) -> Vec<(usize, f32, [f32; CONTROLS.len()])> {
    let ey = perp_down(ex);
    let m0 = lerp(n[fcp(9)], n[fcp(27)], 0.5);
    let local = |p: Point| [dot(sub(p, m0), ex) / iod, dot(sub(p, m0), ey) / iod];
    let yc = 0.5 * (local(n[fcp(3)])[1] + local(n[fcp(23)])[1]);
    let yb = local(n[fcp(2)])[1].max(yc + 0.02);
    let xc = 0.5 * (local(n[fcp(3)])[0].abs() + local(n[fcp(23)])[0].abs());
    let xe = (0.5 * (local(n[fcp(12)])[0].abs() + local(n[fcp(20)])[0].abs())).max(xc + 0.05);
    let ychin = local(n[fcp(16)])[1].max(yb + 0.05);
    let sigma = 0.2 * iod;
    let mut out = Vec::new();
    for (i, rule) in rules.iter().enumerate() {
        if *rule != VertexRule::Field {
            continue;
        }
        let p = pts[i];
        let l = local(p);
        let tv = ((l[1] - yc) / (yb - yc)).clamp(0.0, 1.0);
        let th = ((xe - l[0].abs()) / (xe - xc)).clamp(0.0, 1.0);
        let mut wj = tv * tv * (3.0 - 2.0 * tv) * th;
        let mut w = [0.0f32; CONTROLS.len()];
        // The outline is not tracked: only the jaw moves it, as a hinge near
        // the ears (weight linear in height from 15 % of the eye-to-chin
        // distance, 1.05 at the chin; fitted on the synth ground truth).
        let on_outline = outline_fcps.contains(&i);
        let yh = 0.15 * ychin;
        let hinge = (1.05 * (l[1] - yh) / (ychin - yh)).clamp(0.0, 1.1);
        let rbf = |w: &mut [f32; CONTROLS.len()], only: &[usize], gain: f32| {
            for (wk, &j) in w.iter_mut().zip(&CONTROLS) {
                if only.is_empty() || only.contains(&j) {
                    let r = len(sub(p, n[j])) / sigma;
                    *wk = gain * (-r * r).exp();
                }
            }
            let s: f32 = w.iter().sum();
            if s > 1.0 {
                w.iter_mut().for_each(|v| *v /= s);
            }
        };
        if ring.contains(&i) {
            // The neck and hair around the chin stretch with the jaw.
            wj = 0.7 * hinge;
        } else if on_outline {
            wj = wj.max(hinge);
            // A brow raised near the outline pushes the temple with it, so
            // the outline never folds over the brow's end.
            rbf(&mut w, &[fcp(10), fcp(11), fcp(28), fcp(29)], 0.8);
        } else {
            // Skin beside the mouth moves with the jaw like the outline next to it.
            wj = wj.max(hinge * ((l[0].abs() - xc) / 0.3).clamp(0.0, 1.0));
            rbf(&mut w, &[], 1.0);
        }
        out.push((i, wj, w));
    }
    out
}
