//! Small 2-D helpers: points as `[f32; 2]`, the head similarity transform and
//! polygon tests. Kept apart so the model and the rasteriser share one idea
//! of orientation (signed area > 0 is "positive" in image coordinates).

use fap::Point;

/// `a + b`.
pub fn add(a: Point, b: Point) -> Point {
    [a[0] + b[0], a[1] + b[1]]
}

/// `a - b`.
pub fn sub(a: Point, b: Point) -> Point {
    [a[0] - b[0], a[1] - b[1]]
}

/// `a * k`.
pub fn scale(a: Point, k: f32) -> Point {
    [a[0] * k, a[1] * k]
}

/// Dot product.
pub fn dot(a: Point, b: Point) -> f32 {
    a[0] * b[0] + a[1] * b[1]
}

/// Euclidean length.
pub fn len(a: Point) -> f32 {
    dot(a, a).sqrt()
}

/// Linear interpolation from `a` (t = 0) to `b` (t = 1).
pub fn lerp(a: Point, b: Point, t: f32) -> Point {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
}

/// Unit vector, or `fallback` for a (near) zero vector.
pub fn unit_or(a: Point, fallback: Point) -> Point {
    let l = len(a);
    if l > 1e-6 && l.is_finite() { scale(a, 1.0 / l) } else { fallback }
}

/// Twice the signed area of triangle `abc`; positive when `abc` turns
/// clockwise on screen (x right, y down), which is our "front" orientation.
pub fn cross3(a: Point, b: Point, c: Point) -> f32 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// Even-odd point-in-polygon test.
pub fn inside_polygon(p: Point, poly: &[Point]) -> bool {
    let mut inside = false;
    let mut j = poly.len().wrapping_sub(1);
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Absolute area of a simple polygon (shoelace).
pub fn polygon_area(poly: &[Point]) -> f32 {
    let mut s = 0.0f64;
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        s += f64::from(a[0]) * f64::from(b[1]) - f64::from(b[0]) * f64::from(a[1]);
    }
    (s.abs() * 0.5) as f32
}

/// The rigid part of head motion, which the model factors out so that
/// feature rules are written in the neutral frame: the one 2-D similarity
/// type ([`fap::similarity`]), pivoting on the nose tip (`origin` → `target`).
pub use fap::similarity::Similarity;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polygon_tests() {
        let sq = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        assert!(inside_polygon([1.0, 1.0], &sq));
        assert!(!inside_polygon([3.0, 1.0], &sq));
        assert_eq!(polygon_area(&sq), 4.0);
        assert!(cross3([0.0, 0.0], [1.0, 0.0], [0.0, 1.0]) > 0.0);
    }
}
