//! Building the model from the neutral first frame: the feature layout,
//! the skin and background mesh, the drivers and the field weights.

use super::fold::LIP_GAP;
use super::*;

/// Collects vertices (and, while building, their names and patches) in a
/// fixed order so the build and every pose agree on indices.
pub(super) struct Pusher {
    pub(super) pts: Vec<Point>,
    record: bool,
    labels: Vec<String>,
    tied: Vec<(usize, usize)>,
    tris: Vec<([usize; 3], Region)>,
    polys: Vec<Vec<usize>>,
}

impl Pusher {
    pub(super) fn new(record: bool) -> Self {
        Pusher {
            pts: Vec::with_capacity(128),
            record,
            labels: vec![],
            tied: vec![],
            tris: vec![],
            polys: vec![],
        }
    }
    pub(super) fn push(&mut self, p: Point, label: impl FnOnce() -> String) -> usize {
        self.pts.push(p);
        if self.record {
            self.labels.push(label());
        }
        self.pts.len() - 1
    }
    pub(super) fn tied(&mut self, p: Point, j: usize) -> usize {
        let i = self.push(p, || format!("fcp{}", j + 1));
        if self.record {
            self.tied.push((i, j));
        }
        i
    }
    /// Triangles between two chains that share their end points.
    pub(super) fn strip(&mut self, a: &[usize], b: &[usize], region: Region) {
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
pub(super) fn ease(t: f32) -> f32 {
    t * (2.0 - t)
}

/// Point at `t` on the curve from corner `k` to apex `a` in the frame (`eu`, `ev`).
pub(super) fn curve(k: Point, a: Point, t: f32, eu: Point, ev: Point) -> Point {
    let d = sub(a, k);
    add(k, add(scale(eu, dot(d, eu) * t), scale(ev, dot(d, ev) * ease(t))))
}

/// Perpendicular of `u` that points down the image (y grows).
pub(super) fn perp_down(u: Point) -> Point {
    let v = [-u[1], u[0]];
    if v[1] < 0.0 { [-v[0], -v[1]] } else { v }
}

/// The feature vertices from head-frame controls `c` (the tied ones are
/// written at `c`; `pose` overwrites them with the exact FCPs afterwards).
pub(super) fn layout_features(pu: &mut Pusher, c: &FcpSet, n: &FcpSet, f: &Features) {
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
}

/// A first frame caught mid-blink or with pressed lips has no eye or mouth
/// area to build on: the lids are opened to at least 0.03 IOD and the lips to
/// 0.06 IOD (the shared clips' first frames have ≥ 0.063 and ≥ 0.105) (symmetrically along the head's vertical `ey`); open features are
/// returned unchanged.
pub(super) fn open_neutral(n: &FcpSet, iod: f32, ey: Point) -> FcpSet {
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
pub(super) fn drivers_of(topology: &Topology, motion: &Motion) -> Vec<u32> {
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

pub(super) fn empty_topology() -> Topology {
    Topology { triangles: vec![], regions: vec![], rules: vec![], labels: vec![], shade: vec![] }
}

/// Cartoon shading: 1 at the face centre falling to ~0.7 at the outline and
/// beyond, a cheap stand-in for light on a rounded face.
pub(super) fn shade_of(pts: &[Point], outline: &[Point], centre: Point) -> Vec<f32> {
    let r = outline.iter().map(|&p| len(sub(p, centre))).fold(1.0f32, f32::max);
    pts.iter().map(|&p| (1.0 - 0.3 * (len(sub(p, centre)) / r).powi(2)).clamp(0.55, 1.0)).collect()
}

/// Weights of the skin field: Gaussian falloff around each control point
/// (sigma 0.2 IOD, total capped at 1) and the jaw weight, which is 1 on the
/// chin below the lower lip and fades to 0 at the mouth-corner line and
/// towards the ears (the paper: the jaw follows point 2).
pub(super) fn field_weights(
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
