//! FCP ↔ FAP mapping: the analysis half (tracked points → FAP values) and
//! the synthesis half (FAP values → all 29 points), so sender and receiver
//! agree on what a value means.
//!
//! Head motion is a similarity transform in the face frame (see [`crate::fapu`]),
//! fitted by least squares on [`HEAD_FIT`] (eye corners 8, 9, 26, 27, nose
//! bridge 21 — not the nose tip, whose own motion is pitch/yaw): `b = s·R(θ)·a + t`. It travels as head_roll
//! (FAP 50 = −θ: positive tilts the head toward the subject's right, which is
//! counter-clockwise on screen), head_scale (ext. 71 = ln s in 1e-5) and the
//! translation t (ext. 69/70, in ES units along the face axes). What the
//! similarity leaves on the nose tip is read as 2-D pitch/yaw: the nose tip
//! stands `nose_depth` = ES0/2 in front of the face plane, so a horizontal
//! residual dx means yaw = atan(dx / nose_depth) (FAP 49, positive = the
//! subject's left), a vertical one pitch = atan(dy / nose_depth) (FAP 48,
//! positive = down).
//!
//! Every tracked point's displacement from neutral, after undoing the head
//! transform, goes to the FAPs of its own side only (a wink is a wink):
//!
//! | point | x → | y → |
//! |---|---|---|
//! | 1 upper lip top | 72 shift_t_midlip_o (+ = subject's left) | 51 lower_t_midlip_o (+ = down) |
//! | 2 lower lip bottom | 15 shift_jaw (+ = subject's right) | 52 raise_b_midlip_o (+ = up) |
//! | 3 / 23 mouth corner R / L | 54 / 53 stretch (+ = outward) | 60 / 59 raise cornerlip (+ = up) |
//! | 6 / 24 upper lid R / L | 74 / 73 shift (+ = subject's left) | 20 / 19 close_t (+ = down) |
//! | 7 / 25 lower lid R / L | 76 / 75 shift (+ = subject's left) | 22 / 21 close_b (+ = up) |
//! | 10 / 28 inner brow R / L | 38 / 37 squeeze (+ = toward the nose) | 32 / 31 raise_i (+ = up) |
//! | 11 / 29 outer brow R / L | 78 / 77 shift (+ = subject's left) | 36 / 35 raise_o (+ = up) |
//! | 22 nose tip | 49 head_yaw | 48 head_pitch |
//!
//! Points that are not tracked come back from the neutral geometry moved by
//! the head transform: eye corners and nose bridge rigidly, the inner lips
//! with their outer lip point (4 with 1, 5 with 2), and the jaw outline
//! (12–20) follows the lower lip point 2 along the neutral image's vertical
//! with the tracker's weights: 0, 0.15, 0.45, 0.8, 1 (chin), 0.8, 0.45, 0.15, 0.
//! On the output of our tracker (which derives exactly these points the same
//! way) every untracked point is therefore off only by the coding error of
//! the head and the lower lip.

use crate::faps::{FAP_SLOTS, FapFrame, Unit, channel};
use crate::fapu::{FaceFrame, Fapu};
use crate::schema::{FcpSet, NUM_FCP, fcp};
use serde::{Deserialize, Serialize};

/// Float FAP values (unquantised), indexed like [`FapFrame`].
pub type FapValues = [f64; FAP_SLOTS];

/// A tracked point's two channels: (FAP, sign) for x and for y.
struct Rule {
    point: usize,
    x: (u8, f64),
    y: (u8, f64),
}

const fn rule(id: usize, x: (u8, f64), y: (u8, f64)) -> Rule {
    Rule { point: fcp(id), x, y }
}

/// Face-frame x is toward the subject's left, y is down; `sign` turns a
/// face-frame displacement into the FAP's positive direction.
const RULES: [Rule; 12] = [
    rule(1, (72, 1.0), (51, 1.0)),
    rule(2, (15, -1.0), (52, -1.0)),
    rule(3, (54, -1.0), (60, -1.0)),
    rule(23, (53, 1.0), (59, -1.0)),
    rule(6, (74, 1.0), (20, 1.0)),
    rule(24, (73, 1.0), (19, 1.0)),
    rule(7, (76, 1.0), (22, -1.0)),
    rule(25, (75, 1.0), (21, -1.0)),
    rule(10, (38, 1.0), (32, -1.0)),
    rule(28, (37, -1.0), (31, -1.0)),
    rule(11, (78, 1.0), (36, -1.0)),
    rule(29, (77, 1.0), (35, -1.0)),
];

/// The points the head similarity is fitted on: the rigid points without
/// the nose tip, which the tracker follows on its own (its residual is
/// yaw/pitch) — the others a tracker derives from its head transform, so on
/// tracker output this fit recovers that transform exactly.
pub const HEAD_FIT: [usize; 5] = [fcp(8), fcp(9), fcp(26), fcp(27), fcp(21)];

/// The head's similarity in face-frame pixels, `b = z·a + t` (translation
/// form, [`crate::similarity::Similarity`] in `f64`: the JavaScript decoder's
/// numbers are `f64`, so both sides compute the same values).
pub type Similarity = crate::similarity::Similarity<f64>;

impl crate::similarity::Similarity<f64> {
    /// Least-squares similarity taking `a[i]` to `b[i]` over the rigid
    /// points [`HEAD_FIT`], unweighted; the identity when they do not
    /// determine one.
    pub fn fit_head(a: &[[f64; 2]; NUM_FCP], b: &[[f64; 2]; NUM_FCP]) -> Similarity {
        let n = HEAD_FIT.len() as f64;
        let (mut ma, mut mb) = ([0.0; 2], [0.0; 2]);
        for &i in &HEAD_FIT {
            for k in 0..2 {
                ma[k] += a[i][k] / n;
                mb[k] += b[i][k] / n;
            }
        }
        let (mut num_r, mut num_i, mut den) = (0.0, 0.0, 0.0);
        for &i in &HEAD_FIT {
            let (ax, ay) = (a[i][0] - ma[0], a[i][1] - ma[1]);
            let (bx, by) = (b[i][0] - mb[0], b[i][1] - mb[1]);
            // conj(A)·B
            num_r += ax * bx + ay * by;
            num_i += ax * by - ay * bx;
            den += ax * ax + ay * ay;
        }
        if den.is_nan() || den <= 1e-9 || !num_r.is_finite() || !num_i.is_finite() {
            return Similarity::IDENTITY;
        }
        let (zr, zi) = (num_r / den, num_i / den);
        let t = [mb[0] - (zr * ma[0] - zi * ma[1]), mb[1] - (zr * ma[1] + zi * ma[0])];
        Similarity::from_parts([zr, zi], t)
    }

    /// The head channels' values: (head_roll AU, head_scale AU, tx, ty in ES units).
    pub fn to_faps(&self, fapu: &Fapu) -> [f64; 4] {
        let [zr, zi] = self.z;
        let theta = zi.atan2(zr);
        let s = (zr * zr + zi * zi).sqrt().max(1e-6);
        let es = fapu.px_per_unit(Unit::Es);
        [-theta * 1e5, s.ln() * 1e5, self.target[0] / es, self.target[1] / es]
    }

    /// The similarity that decoded head channels describe.
    pub fn from_faps(roll: i32, scale: i32, tx: i32, ty: i32, fapu: &Fapu) -> Similarity {
        let theta = -f64::from(roll) * 1e-5;
        let s = (f64::from(scale) * 1e-5).exp();
        let es = fapu.px_per_unit(Unit::Es);
        Similarity::from_parts([s * theta.cos(), s * theta.sin()], [f64::from(tx) * es, f64::from(ty) * es])
    }
}

/// The untracked points of a frame from its tracked ones, in the neutral
/// frame's image coordinates (before the head transform): what the
/// synthesis assumes, so a tracker that derives its untracked points with
/// this gets them back within the coding error of the head and lower lip.
/// Inner lips 4 / 5 move with outer lips 1 / 2, the outline 12–20 follows
/// the lower lip's vertical motion with the jaw weights, the rest stay at
/// `neutral`. Tracked entries of `canon` are read, the others overwritten.
pub fn derive_untracked(neutral: &FcpSet, canon: &mut FcpSet) {
    let tracked = crate::schema::Schema::get().tracked_indices();
    for (i, (c, n)) in canon.iter_mut().zip(neutral).enumerate() {
        if !tracked.contains(&i) {
            *c = *n;
        }
    }
    let du = |id: usize| [canon[fcp(id)][0] - neutral[fcp(id)][0], canon[fcp(id)][1] - neutral[fcp(id)][1]];
    let (d1, d2) = (du(1), du(2));
    canon[fcp(4)] = [neutral[fcp(4)][0] + d1[0], neutral[fcp(4)][1] + d1[1]];
    canon[fcp(5)] = [neutral[fcp(5)][0] + d2[0], neutral[fcp(5)][1] + d2[1]];
    for (i, p) in canon.iter_mut().enumerate().take(fcp(20) + 1).skip(fcp(12)) {
        p[1] += NeutralModel::jaw_weight(i) as f32 * d2[1];
    }
}

/// Everything both ends know about the neutral face.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NeutralModel {
    /// The neutral FCPs (frame 1), image pixels. Serialised in
    /// [`NEUTRAL_UNIT`]s (zigzag varints: 2 bytes per coordinate instead of
    /// 4); the codec only sends models made by [`NeutralModel::for_stream`],
    /// whose points lie on that grid, so the round trip is exact.
    #[serde(with = "fixed_fcps")]
    pub fcps: FcpSet,
    /// The face frame measured on them.
    pub frame: FaceFrame,
    /// The FAP units measured on them.
    pub fapu: Fapu,
    /// Distance of the nose tip in front of the face plane (pixels) used to
    /// turn its residual into pitch/yaw; ES0 / 2.
    pub nose_depth: f32,
}

/// The grid of the neutral FCPs a stream header carries, px.
pub const NEUTRAL_UNIT: f32 = 0.125;

/// Neutral FCPs as i32 multiples of [`NEUTRAL_UNIT`] (postcard: zigzag varints).
mod fixed_fcps {
    use super::{FcpSet, NEUTRAL_UNIT, NUM_FCP};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(f: &FcpSet, s: S) -> Result<S::Ok, S::Error> {
        let q: [[i32; 2]; NUM_FCP] = f.map(|p| p.map(|v| (v / NEUTRAL_UNIT).round() as i32));
        q.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<FcpSet, D::Error> {
        let q = <[[i32; 2]; NUM_FCP]>::deserialize(d)?;
        Ok(q.map(|p| p.map(|v| v as f32 * NEUTRAL_UNIT)))
    }
}

impl NeutralModel {
    /// The model a stream header carries: measured on the neutral FCPs
    /// rounded to [`NEUTRAL_UNIT`], so the header reproduces it exactly.
    pub fn for_stream(neutral: &FcpSet) -> NeutralModel {
        NeutralModel::new(&neutral.map(|p| p.map(|v| (v / NEUTRAL_UNIT).round() * NEUTRAL_UNIT)))
    }

    /// Measures the model on the neutral (first-frame) FCPs.
    pub fn new(neutral: &FcpSet) -> NeutralModel {
        let frame = FaceFrame::measure(neutral);
        let fapu = Fapu::measure(neutral, &frame);
        NeutralModel { fcps: *neutral, frame, fapu, nose_depth: fapu.es0 / 2.0 }
    }

    /// All 29 points in face-frame coordinates.
    pub fn to_face(&self, p: &FcpSet) -> [[f64; 2]; NUM_FCP] {
        let mut out = [[0.0; 2]; NUM_FCP];
        for (o, q) in out.iter_mut().zip(p) {
            *o = self.frame.to_face([f64::from(q[0]), f64::from(q[1])]);
        }
        out
    }

    /// All 29 points with the head motion `head` undone: neutral-face
    /// coordinates, where a point that only moved with the head sits at its
    /// neutral position.
    pub fn head_relative(&self, fcps: &FcpSet, head: &Similarity) -> [[f64; 2]; NUM_FCP] {
        self.to_face(fcps).map(|p| head.invert(p))
    }

    /// The exact (unquantised) head transform of a frame.
    pub fn head(&self, fcps: &FcpSet) -> Similarity {
        Similarity::fit_head(&self.to_face(&self.fcps), &self.to_face(fcps))
    }

    /// Analysis with a given head transform (the encoder passes the
    /// *decoded* one, so that head quantisation error is absorbed by the
    /// expression FAPs). Fills pitch/yaw and the expression channels; the
    /// head channels 50/69/70/71 are left at 0.
    pub fn analyse(&self, fcps: &FcpSet, head: &Similarity) -> FapValues {
        let mut v = [0.0; FAP_SLOTS];
        let n = self.to_face(&self.fcps);
        let c = self.head_relative(fcps, head);
        let d = |i: usize| [c[i][0] - n[i][0], c[i][1] - n[i][1]];
        for r in &RULES {
            let di = d(r.point);
            for ((fap, sign), comp) in [(r.x, di[0]), (r.y, di[1])] {
                let unit = channel(fap).map_or(Unit::Es, |c| c.unit);
                v[usize::from(fap)] = sign * comp / self.fapu.px_per_unit(unit);
            }
        }
        let dn = d(fcp(22));
        let depth = f64::from(self.nose_depth);
        v[49] = (dn[0] / depth).atan() * 1e5;
        v[48] = (dn[1] / depth).atan() * 1e5;
        for x in &mut v {
            if !x.is_finite() {
                *x = 0.0;
            }
        }
        v
    }

    /// Full analysis with the exact head transform, head channels included:
    /// what a sender without a codec (e.g. `.fap` export of raw tracks) uses.
    pub fn fcps_to_faps(&self, fcps: &FcpSet) -> FapValues {
        let h = self.head(fcps);
        let mut v = self.analyse(fcps, &h);
        let hf = h.to_faps(&self.fapu);
        for (fap, x) in [50usize, 71, 69, 70].into_iter().zip(hf) {
            v[fap] = if x.is_finite() { x } else { 0.0 };
        }
        v
    }

    /// How much of the lower lip's vertical motion outline point index `i`
    /// follows: the tracker's table (`sender::tracker`), so decoded outline
    /// points equal tracked ones — the chin fully, the temples not at all.
    fn jaw_weight(i: usize) -> f64 {
        match i + 1 {
            13 | 19 => 0.15,
            14 | 18 => 0.45,
            15 | 17 => 0.8,
            16 => 1.0,
            _ => 0.0,
        }
    }

    /// Synthesis: the 29 FCP positions (image pixels) that FAP values describe.
    pub fn faps_to_fcps(&self, f: &FapFrame) -> FcpSet {
        let n = self.to_face(&self.fcps);
        let mut d = [[0.0f64; 2]; NUM_FCP];
        let px = |fap: u8| {
            let unit = channel(fap).map_or(Unit::Es, |c| c.unit);
            f64::from(f.get(fap)) * self.fapu.px_per_unit(unit)
        };
        for r in &RULES {
            d[r.point] = [r.x.1 * px(r.x.0), r.y.1 * px(r.y.0)];
        }
        let depth = f64::from(self.nose_depth);
        d[fcp(22)] =
            [depth * (f64::from(f.get(49)) * 1e-5).tan(), depth * (f64::from(f.get(48)) * 1e-5).tan()];
        d[fcp(4)] = d[fcp(1)];
        d[fcp(5)] = d[fcp(2)];
        // The tracker moves the outline along the *image* vertical of the
        // neutral frame by the lower lip's image-vertical displacement
        // (`sender::tracker`); in face-frame axes (u = the face axis in the
        // image) that is (u_y·w·lower, u_x·w·lower) with lower = the image-y
        // component of the lip's face-frame displacement. Same result as the
        // tracker for any tilt of the neutral face.
        let (ux, uy) = (f64::from(self.frame.axis[0]), f64::from(self.frame.axis[1]));
        let lower = d[fcp(2)][0] * uy + d[fcp(2)][1] * ux;
        for (i, di) in d.iter_mut().enumerate().take(fcp(20) + 1).skip(fcp(12)) {
            let w = Self::jaw_weight(i) * lower;
            *di = [uy * w, ux * w];
        }
        let head = Similarity::from_faps(f.get(50), f.get(71), f.get(69), f.get(70), &self.fapu);
        let mut out = [[0.0f32; 2]; NUM_FCP];
        for i in 0..NUM_FCP {
            let b = head.apply([n[i][0] + d[i][0], n[i][1] + d[i][1]]);
            let p = self.frame.to_image(b);
            out[i] = [p[0] as f32, p[1] as f32];
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample;
    use crate::schema::Schema;

    fn round(v: &FapValues) -> FapFrame {
        let mut f = FapFrame::default();
        for (o, x) in f.values.iter_mut().zip(v) {
            *o = x.round() as i32;
        }
        f
    }

    #[test]
    fn neutral_maps_to_zero() {
        let fr = sample();
        let m = NeutralModel::new(&fr[0]);
        let v = m.fcps_to_faps(&fr[0]);
        assert!(v.iter().all(|x| x.abs() < 1e-6), "{v:?}");
        let back = m.faps_to_fcps(&FapFrame::default());
        for (a, b) in back.iter().zip(&fr[0]) {
            assert!((a[0] - b[0]).abs() < 1e-3 && (a[1] - b[1]).abs() < 1e-3);
        }
    }

    #[test]
    fn tracked_points_round_trip_through_rounded_faps() {
        let fr = sample();
        let m = NeutralModel::new(&fr[0]);
        let iod = f64::from(crate::schema::iod(&fr[0]));
        let tracked = Schema::get().tracked_indices();
        for p in &fr {
            let back = m.faps_to_fcps(&round(&m.fcps_to_faps(p)));
            for &i in &tracked {
                let e = f64::from(((back[i][0] - p[i][0]).powi(2) + (back[i][1] - p[i][1]).powi(2)).sqrt());
                // Rounding to whole FAPU (≤ MW0/2048 per axis) plus the head: well under 0.5 % IOD.
                assert!(e / iod < 0.005, "point {} error {e}", i + 1);
            }
        }
    }

    #[test]
    fn pure_head_motion_is_only_head_faps() {
        let fr = sample();
        let m = NeutralModel::new(&fr[0]);
        let (s, c) = (3f32.to_radians().sin() * 1.05, 3f32.to_radians().cos() * 1.05);
        let mut moved = fr[0];
        for p in &mut moved {
            let (x, y) = (p[0] - 300.0, p[1] - 200.0);
            *p = [310.0 + c * x - s * y, 195.0 + s * x + c * y];
        }
        let v = m.fcps_to_faps(&moved);
        // Clockwise on screen = roll toward the subject's left = negative head_roll.
        assert!((v[50] + 3f64.to_radians() * 1e5).abs() < 50.0, "roll {}", v[50]);
        assert!((v[71] - 1.05f64.ln() * 1e5).abs() < 50.0, "scale {}", v[71]);
        for (k, x) in v.iter().enumerate() {
            if ![50, 69, 70, 71].contains(&k) {
                assert!(x.abs() < 0.5, "FAP {k} = {x}");
            }
        }
    }

    #[test]
    fn wink_moves_one_side_only() {
        let fr = sample();
        let m = NeutralModel::new(&fr[0]);
        let mut w = fr[0];
        w[fcp(6)][1] += 4.0; // subject's right upper lid down
        let v = m.fcps_to_faps(&w);
        assert!(v[20] > 100.0, "{}", v[20]);
        assert!(v[19].abs() < 1e-3, "{}", v[19]);
        let mut f = FapFrame::default();
        f.set(19, 500);
        let p = m.faps_to_fcps(&f);
        assert!(p[fcp(24)][1] > fr[0][fcp(24)][1] + 1.0);
        assert!((p[fcp(6)][1] - fr[0][fcp(6)][1]).abs() < 1e-3);
    }

    /// Our tracker's rule for the untracked points (`sender::tracker`):
    /// inner lips follow the outer ones, the outline follows the lower lip's
    /// image-vertical motion, then everything rides a head similarity.
    fn tracker_style(
        init: &FcpSet,
        moves: &[(usize, [f32; 2])],
        rot: f32,
        scale: f32,
        t: [f32; 2],
    ) -> FcpSet {
        let mut c = *init;
        for &(id, m) in moves {
            c[fcp(id)] = [init[fcp(id)][0] + m[0], init[fcp(id)][1] + m[1]];
        }
        // The tracker's own code, as of this commit (sender::tracker).
        let mut own = c;
        let du = |id: usize| [c[fcp(id)][0] - init[fcp(id)][0], c[fcp(id)][1] - init[fcp(id)][1]];
        let (d1, d2) = (du(1), du(2));
        own[fcp(4)] = [init[fcp(4)][0] + d1[0], init[fcp(4)][1] + d1[1]];
        own[fcp(5)] = [init[fcp(5)][0] + d2[0], init[fcp(5)][1] + d2[1]];
        for id in 12..=20 {
            own[fcp(id)][1] += NeutralModel::jaw_weight(fcp(id)) as f32 * d2[1];
        }
        derive_untracked(init, &mut c);
        assert_eq!(c, own, "derive_untracked is the tracker's rule");
        let (sn, cs) = (rot.sin() * scale, rot.cos() * scale);
        c.map(|p| [cs * p[0] - sn * p[1] + t[0], sn * p[0] + cs * p[1] + t[1]])
    }

    #[test]
    fn untracked_points_match_the_tracker_rule_even_on_a_tilted_face() {
        let fr = sample();
        // Tilt the neutral face 12° so face and image axes differ.
        let (sn, cs) = (12f32.to_radians().sin(), 12f32.to_radians().cos());
        let init = fr[0].map(|p| [cs * p[0] - sn * p[1] + 40.0, sn * p[0] + cs * p[1] - 30.0]);
        let m = NeutralModel::new(&init);
        let iod = f64::from(crate::schema::iod(&init));
        let moves =
            [(1, [1.5, -2.0]), (2, [-2.0, 9.0]), (3, [-3.0, 1.0]), (23, [2.5, -1.5]), (22, [2.0, 1.0])];
        let p = tracker_style(&init, &moves, 0.07, 1.04, [6.0, -4.0]);
        let back = m.faps_to_fcps(&round(&m.fcps_to_faps(&p)));
        for i in 0..NUM_FCP {
            let e = f64::from(((back[i][0] - p[i][0]).powi(2) + (back[i][1] - p[i][1]).powi(2)).sqrt());
            assert!(e / iod < 0.005, "point {} error {:.4} IOD", i + 1, e / iod);
        }
    }

    #[test]
    fn jaw_follows_lower_lip() {
        let fr = sample();
        let m = NeutralModel::new(&fr[0]);
        let mut f = FapFrame::default();
        f.set(52, -500); // lower lip down
        let p = m.faps_to_fcps(&f);
        let dy = |i: usize| p[fcp(i)][1] - fr[0][fcp(i)][1];
        assert!(dy(2) > 3.0);
        assert!((dy(16) - dy(2)).abs() < 0.5, "chin {} lip {}", dy(16), dy(2));
        assert!(dy(12).abs() < 0.01 && dy(20).abs() < 0.01);
        assert!(dy(14) < dy(15) && dy(15) <= dy(16) + 1e-3);
        assert!((dy(14) - 0.45 * dy(2)).abs() < 0.01 && (dy(18) - dy(14)).abs() < 0.01);
    }
}
