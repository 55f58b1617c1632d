//! The neutral model: the face frame (origin and axes) and the FAP units
//! measured on the first frame's FCPs.
//!
//! How each FAPU is taken from our 29 points (ids as in `fcp_schema.json`).
//! All distances are measured in the *face frame*: origin at the centroid of
//! the six rigid points (eye corners 8, 9, 26, 27, nose bridge 21, nose tip 22),
//! x axis along the line from the right eye centre to the left eye centre
//! (an eye centre is the midpoint of its inner and outer corner), y axis
//! perpendicular to it, pointing down. So a rolled neutral head is measured
//! as if upright.
//!
//! * **ES0** (eye separation, pupil to pupil): x(left eye centre) − x(right eye centre).
//! * **IRISD0** (iris diameter = lid gap): mean over both eyes of
//!   y(lower lid 7 / 25) − y(upper lid 6 / 24).
//! * **ENS0** (eye–nose separation): y(nose tip 22) − mean y(eye centres).
//!   MPEG-4 uses the nose bottom 9.15, which we do not have; the nose tip is
//!   the closest point we track.
//! * **MNS0** (mouth–nose separation): y(inner upper lip 4) − y(nose tip 22)
//!   (MPEG-4: 9.15 → 2.2; nose tip in place of 9.15 again).
//! * **MW0** (mouth width): x(left corner 23) − x(right corner 3).
//!
//! Each is floored at a small fraction of ES0 so a degenerate first frame
//! (closed eyes, collapsed points) still gives finite, positive units.

use crate::schema::{FcpSet, fcp};
use serde::{Deserialize, Serialize};

/// The five MPEG-4 distance references X0 in pixels (a FAPU is X0 / 1024).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Fapu {
    /// Eye separation.
    pub es0: f32,
    /// Eye–nose separation.
    pub ens0: f32,
    /// Mouth–nose separation.
    pub mns0: f32,
    /// Mouth width.
    pub mw0: f32,
    /// Iris diameter (lid gap).
    pub irisd0: f32,
}

/// The rigid points: they move only with the head.
pub const RIGID: [usize; 6] = [fcp(8), fcp(9), fcp(26), fcp(27), fcp(21), fcp(22)];

/// Origin and x axis of the face frame in image pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FaceFrame {
    /// Centroid of the neutral rigid points.
    pub origin: [f32; 2],
    /// Unit vector of the face's x axis (toward the subject's left) in image
    /// coordinates; y is this rotated by +90° in image coordinates (down).
    pub axis: [f32; 2],
}

impl FaceFrame {
    /// Measures the face frame on neutral FCPs.
    pub fn measure(n: &FcpSet) -> FaceFrame {
        let mut o = [0.0f64; 2];
        for &i in &RIGID {
            o[0] += f64::from(n[i][0]) / RIGID.len() as f64;
            o[1] += f64::from(n[i][1]) / RIGID.len() as f64;
        }
        let c = |a: usize, b: usize| {
            [(f64::from(n[a][0]) + f64::from(n[b][0])) / 2.0, (f64::from(n[a][1]) + f64::from(n[b][1])) / 2.0]
        };
        let right = c(fcp(8), fcp(9));
        let left = c(fcp(26), fcp(27));
        let (dx, dy) = (left[0] - right[0], left[1] - right[1]);
        let len = (dx * dx + dy * dy).sqrt();
        let axis = if len.is_finite() && len > 1e-6 { [dx / len, dy / len] } else { [1.0, 0.0] };
        let origin = if o[0].is_finite() && o[1].is_finite() { o } else { [0.0, 0.0] };
        FaceFrame { origin: [origin[0] as f32, origin[1] as f32], axis: [axis[0] as f32, axis[1] as f32] }
    }

    /// Image pixels → face-frame pixels.
    pub fn to_face(&self, p: [f64; 2]) -> [f64; 2] {
        let (ux, uy) = (f64::from(self.axis[0]), f64::from(self.axis[1]));
        let dx = p[0] - f64::from(self.origin[0]);
        let dy = p[1] - f64::from(self.origin[1]);
        [dx * ux + dy * uy, -dx * uy + dy * ux]
    }

    /// Face-frame pixels → image pixels.
    pub fn to_image(&self, f: [f64; 2]) -> [f64; 2] {
        let (ux, uy) = (f64::from(self.axis[0]), f64::from(self.axis[1]));
        [f64::from(self.origin[0]) + f[0] * ux - f[1] * uy, f64::from(self.origin[1]) + f[0] * uy + f[1] * ux]
    }
}

impl Fapu {
    /// Measures the FAPU on neutral FCPs (see the module docs for which points).
    pub fn measure(n: &FcpSet, frame: &FaceFrame) -> Fapu {
        let f = |id: usize| frame.to_face([f64::from(n[fcp(id)][0]), f64::from(n[fcp(id)][1])]);
        let mid = |a: [f64; 2], b: [f64; 2]| [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
        let right = mid(f(8), f(9));
        let left = mid(f(26), f(27));
        let es0 = finite_or(left[0] - right[0], 0.0).max(1.0);
        let floor = 0.05 * es0;
        let irisd0 = ((f(7)[1] - f(6)[1]) + (f(25)[1] - f(24)[1])) / 2.0;
        let ens0 = f(22)[1] - (left[1] + right[1]) / 2.0;
        let mns0 = f(4)[1] - f(22)[1];
        let mw0 = f(23)[0] - f(3)[0];
        let g = |v: f64| finite_or(v, 0.0).max(floor) as f32;
        Fapu { es0: es0 as f32, ens0: g(ens0), mns0: g(mns0), mw0: g(mw0), irisd0: g(irisd0) }
    }

    /// Pixels per unit of `unit` (X0 / 1024; AU has no pixel size and gives 1).
    pub fn px_per_unit(&self, unit: crate::faps::Unit) -> f64 {
        use crate::faps::Unit;
        let x0 = match unit {
            Unit::Mns => self.mns0,
            Unit::Mw => self.mw0,
            Unit::Ens => self.ens0,
            Unit::Es => self.es0,
            Unit::Irisd => self.irisd0,
            Unit::Au => return 1.0,
        };
        f64::from(x0) / 1024.0
    }

    /// All five are finite and positive (a header check).
    pub fn is_valid(&self) -> bool {
        [self.es0, self.ens0, self.mns0, self.mw0, self.irisd0].iter().all(|v| v.is_finite() && *v > 0.0)
    }
}

fn finite_or(v: f64, d: f64) -> f64 {
    if v.is_finite() { v } else { d }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plausible upright face (IOD ≈ 110 px).
    pub(crate) fn face() -> FcpSet {
        crate::sample()[0]
    }

    #[test]
    fn fapu_are_plausible_and_rotation_invariant() {
        let n = face();
        let fr = FaceFrame::measure(&n);
        let u = Fapu::measure(&n, &fr);
        let iod = f64::from(crate::schema::iod(&n)) as f32;
        assert!(u.es0 > 0.5 * iod && u.es0 < iod, "{u:?} iod {iod}");
        assert!(u.mw0 > 0.3 * iod && u.mw0 < 0.8 * iod, "{u:?}");
        assert!(u.irisd0 > 0.03 * iod && u.irisd0 < 0.2 * iod, "{u:?}");
        assert!(u.ens0 > 0.1 * iod && u.mns0 > 0.05 * iod, "{u:?}");
        // Rotate the face by 10° about (200, 100): FAPU must not change.
        let (s, c) = 10f32.to_radians().sin_cos();
        let mut r = n;
        for p in &mut r {
            let (x, y) = (p[0] - 200.0, p[1] - 100.0);
            *p = [200.0 + c * x - s * y, 100.0 + s * x + c * y];
        }
        let ur = Fapu::measure(&r, &FaceFrame::measure(&r));
        for (a, b) in
            [(u.es0, ur.es0), (u.mns0, ur.mns0), (u.mw0, ur.mw0), (u.irisd0, ur.irisd0), (u.ens0, ur.ens0)]
        {
            assert!((a - b).abs() < 1e-3, "{u:?} vs {ur:?}");
        }
    }

    #[test]
    fn degenerate_face_gives_positive_units() {
        let n = [[5.0f32; 2]; crate::NUM_FCP];
        let u = Fapu::measure(&n, &FaceFrame::measure(&n));
        assert!(u.is_valid());
    }

    #[test]
    fn frame_round_trip() {
        let n = face();
        let fr = FaceFrame::measure(&n);
        let p = [123.4, 56.7];
        let q = fr.to_image(fr.to_face(p));
        assert!((p[0] - q[0]).abs() < 1e-4 && (p[1] - q[1]).abs() < 1e-4);
    }
}
