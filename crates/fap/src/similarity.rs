//! The 2-D similarity transform (uniform scale, rotation, translation), one
//! type for every crate that needs one: the codec's head channels
//! ([`crate::mapping`], in `f64` so the JavaScript decoder, whose numbers
//! are `f64`, computes the same values), the automatic start's face frame
//! (`sender::pdm`, `f32`) and the receiver's head motion
//! (`receiver::geom`, `f32`).
//!
//! `q = target + z·(p − origin)` with `z = s·e^{iθ}` a complex number. The
//! pivot (`origin` → `target`) is what the receiver's model uses (the nose
//! tip carries the head); a map fitted by least squares has `origin` 0 and
//! `target` its translation, and then every method computes exactly what
//! the former translation-only types did, so outputs stay bit for bit.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// The float types a [`Similarity`] is made of (`f32`, `f64`).
pub trait Real:
    Copy
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + std::fmt::Debug
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// The floor under a degenerate scale² or weight sum, so a fit or an
    /// inverse of nothing gives zeros, not NaN.
    const TINY: Self;
    /// The larger of the two (the other when one is NaN), as `f32::max`.
    fn max(self, other: Self) -> Self;
    /// `sqrt(self² + other²)` without overflow, as `f32::hypot`.
    fn hypot(self, other: Self) -> Self;
}

macro_rules! real {
    ($t:ty) => {
        impl Real for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            const TINY: Self = 1e-12;
            fn max(self, other: Self) -> Self {
                <$t>::max(self, other)
            }
            fn hypot(self, other: Self) -> Self {
                <$t>::hypot(self, other)
            }
        }
    };
}
real!(f32);
real!(f64);

/// `q = target + z·(p − origin)`: see the module doc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity<T = f32> {
    /// Pivot in the source frame (0 for a fitted map).
    pub origin: [T; 2],
    /// Where the pivot goes (a fitted map's translation).
    pub target: [T; 2],
    /// `scale · (cos θ, sin θ)`.
    pub z: [T; 2],
}

impl<T: Real> Similarity<T> {
    /// No motion.
    pub const IDENTITY: Self =
        Similarity { origin: [T::ZERO; 2], target: [T::ZERO; 2], z: [T::ONE, T::ZERO] };

    /// The identity about `origin`.
    pub fn identity(origin: [T; 2]) -> Self {
        Similarity { origin, target: origin, z: [T::ONE, T::ZERO] }
    }

    /// `p ↦ z·p + t`: the translation form.
    pub fn from_parts(z: [T; 2], t: [T; 2]) -> Self {
        Similarity { origin: [T::ZERO; 2], target: t, z }
    }

    /// Maps a source point.
    pub fn apply(&self, p: [T; 2]) -> [T; 2] {
        let d = [p[0] - self.origin[0], p[1] - self.origin[1]];
        let [zr, zi] = self.z;
        [self.target[0] + (zr * d[0] - zi * d[1]), self.target[1] + (zi * d[0] + zr * d[1])]
    }

    /// Maps a point of the image back to the source frame.
    pub fn invert(&self, q: [T; 2]) -> [T; 2] {
        let d = [q[0] - self.target[0], q[1] - self.target[1]];
        let [zr, zi] = self.z;
        let n = zr * zr + zi * zi;
        [self.origin[0] + (zr * d[0] + zi * d[1]) / n, self.origin[1] + (zr * d[1] - zi * d[0]) / n]
    }

    /// The inverse map, in translation form (a degenerate map's inverse
    /// sends everything to `origin` rather than to NaN).
    pub fn inverse(&self) -> Self {
        let [zr, zi] = self.z;
        let n = (zr * zr + zi * zi).max(T::TINY);
        let (a, b) = (zr / n, -zi / n);
        let [x, y] = self.target;
        Similarity {
            origin: [T::ZERO; 2],
            target: [self.origin[0] - (a * x - b * y), self.origin[1] - (b * x + a * y)],
            z: [a, b],
        }
    }

    /// The scale factor `|z|`.
    pub fn scale(&self) -> T {
        self.z[0].hypot(self.z[1])
    }

    /// Weighted least-squares similarity taking `src[i]` to `dst[i]`, point
    /// `i` counted with weight `w[i]` (translation form).
    pub fn fit(src: &[[T; 2]], dst: &[[T; 2]], w: &[T]) -> Self {
        let sw = w.iter().fold(T::ZERO, |s, &v| s + v).max(T::TINY);
        let mean = |p: &[[T; 2]]| {
            let (x, y) =
                p.iter().zip(w).fold((T::ZERO, T::ZERO), |(x, y), (q, &wi)| (x + wi * q[0], y + wi * q[1]));
            [x / sw, y / sw]
        };
        let (ms, md) = (mean(src), mean(dst));
        let (mut num_a, mut num_b, mut den) = (T::ZERO, T::ZERO, T::ZERO);
        for ((s, d), &wi) in src.iter().zip(dst).zip(w) {
            let (sx, sy) = (s[0] - ms[0], s[1] - ms[1]);
            let (dx, dy) = (d[0] - md[0], d[1] - md[1]);
            num_a = num_a + wi * (sx * dx + sy * dy);
            num_b = num_b + wi * (sx * dy - sy * dx);
            den = den + wi * (sx * sx + sy * sy);
        }
        let den = den.max(T::TINY);
        let (a, b) = (num_a / den, num_b / den);
        Similarity::from_parts([a, b], [md[0] - (a * ms[0] - b * ms[1]), md[1] - (b * ms[0] + a * ms[1])])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn close(a: [f64; 2], b: [f64; 2], tol: f64) -> bool {
        (a[0] - b[0]).abs() <= tol && (a[1] - b[1]).abs() <= tol
    }

    fn sim() -> impl Strategy<Value = Similarity<f64>> {
        (
            0.2f64..5.0,
            -3.1f64..3.1,
            prop::array::uniform2(-500f64..500.0),
            prop::array::uniform2(-500f64..500.0),
        )
            .prop_map(|(s, th, origin, target)| Similarity {
                origin,
                target,
                z: [s * th.cos(), s * th.sin()],
            })
    }

    proptest! {
        #[test]
        fn invert_and_inverse_undo_apply(t in sim(), p in prop::array::uniform2(-1000f64..1000.0)) {
            let q = t.apply(p);
            prop_assert!(close(t.invert(q), p, 1e-6), "invert {:?} vs {:?}", t.invert(q), p);
            prop_assert!(close(t.inverse().apply(q), p, 1e-6), "inverse {:?} vs {:?}", t.inverse().apply(q), p);
            prop_assert!(close(t.inverse().inverse().apply(p), q, 1e-6));
        }

        #[test]
        fn the_fit_maps_points_onto_their_images(
            t in sim(),
            pts in prop::collection::vec(prop::array::uniform2(-300f64..300.0), 3..12),
        ) {
            // Spread points (not all on one spot) determine the map.
            let spread = pts.iter().map(|p| (p[0] - pts[0][0]).hypot(p[1] - pts[0][1])).fold(0.0, f64::max);
            prop_assume!(spread > 1.0);
            let dst: Vec<[f64; 2]> = pts.iter().map(|&p| t.apply(p)).collect();
            let f = Similarity::fit(&pts, &dst, &vec![1.0; pts.len()]);
            for (p, q) in pts.iter().zip(&dst) {
                prop_assert!(close(f.apply(*p), *q, 1e-6), "{:?} -> {:?}, want {:?}", p, f.apply(*p), q);
            }
            prop_assert!((f.scale() - t.scale()).abs() < 1e-9 * t.scale().max(1.0));
        }

        #[test]
        fn a_zero_weight_point_does_not_pull_the_fit(
            t in sim(),
            pts in prop::collection::vec(prop::array::uniform2(-300f64..300.0), 4..10),
            off in prop::array::uniform2(-200f64..200.0),
        ) {
            let spread = pts[1..].iter().map(|p| (p[0] - pts[1][0]).hypot(p[1] - pts[1][1])).fold(0.0, f64::max);
            prop_assume!(spread > 1.0);
            let mut dst: Vec<[f64; 2]> = pts.iter().map(|&p| t.apply(p)).collect();
            dst[0] = [dst[0][0] + off[0], dst[0][1] + off[1]];
            let mut w = vec![1.0; pts.len()];
            w[0] = 0.0;
            let f = Similarity::fit(&pts, &dst, &w);
            prop_assert!(close(f.apply(pts[0]), t.apply(pts[0]), 1e-6));
        }
    }

    #[test]
    fn the_pivot_goes_to_its_target_and_identity_moves_nothing() {
        let s = Similarity { origin: [10.0f32, 20.0], target: [13.0, 18.0], z: [1.02, 0.05] };
        assert_eq!(s.apply([10.0, 20.0]), [13.0, 18.0]);
        let p = [40.0f32, -7.0];
        assert_eq!(Similarity::<f32>::IDENTITY.apply(p), p);
        assert_eq!(Similarity::identity([3.0f32, 4.0]).apply(p), p);
    }

    #[test]
    fn nothing_to_fit_or_invert_gives_zeros_not_nan() {
        let f = Similarity::<f32>::fit(&[[1.0, 1.0]; 3], &[[2.0, 2.0]; 3], &[0.0; 3]);
        assert!(f.z.iter().chain(&f.target).all(|v| v.is_finite()), "{f:?}");
        let z = Similarity::<f32> { origin: [0.0; 2], target: [5.0, 5.0], z: [0.0, 0.0] }.inverse();
        assert!(z.apply([7.0, 1.0]).iter().all(|v| v.is_finite()));
    }
}
