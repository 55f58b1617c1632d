//! Triangulation of the skin and background between the hand-built feature
//! patches: Bowyer–Watson Delaunay on the neutral vertex positions, then the
//! feature and face outlines are forced in as edges by flipping (so no skin
//! triangle straddles a lip or an eyelid). Runs once per model, on ~100
//! points, so the simple quadratic algorithms are the right trade.

use fap::Point;

/// Why a triangulation could not be built (degenerate first-frame points).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TriangulateError {
    /// Fewer than three distinct points.
    TooFewPoints,
    /// A required outline edge could not be inserted (outlines cross).
    Constraint(usize, usize),
}

fn orient(p: &[[f64; 2]], a: usize, b: usize, c: usize) -> f64 {
    (p[b][0] - p[a][0]) * (p[c][1] - p[a][1]) - (p[b][1] - p[a][1]) * (p[c][0] - p[a][0])
}

fn in_circumcircle(p: &[[f64; 2]], t: [usize; 3], q: [f64; 2]) -> bool {
    let [a, b, c] = t;
    let (ax, ay) = (p[a][0] - q[0], p[a][1] - q[1]);
    let (bx, by) = (p[b][0] - q[0], p[b][1] - q[1]);
    let (cx, cy) = (p[c][0] - q[0], p[c][1] - q[1]);
    let det = (ax * ax + ay * ay) * (bx * cy - cx * by) - (bx * bx + by * by) * (ax * cy - cx * ay)
        + (cx * cx + cy * cy) * (ax * by - bx * ay);
    // The sign of the determinant depends on the triangle's orientation.
    if orient(p, a, b, c) > 0.0 { det > 0.0 } else { det < 0.0 }
}

/// Delaunay triangulation of `points` (indices into it).
pub fn delaunay(points: &[Point]) -> Result<Vec<[usize; 3]>, TriangulateError> {
    let n = points.len();
    if n < 3 {
        return Err(TriangulateError::TooFewPoints);
    }
    let mut p: Vec<[f64; 2]> = points.iter().map(|q| [f64::from(q[0]), f64::from(q[1])]).collect();
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for q in &p {
        for k in 0..2 {
            lo[k] = lo[k].min(q[k]);
            hi[k] = hi[k].max(q[k]);
        }
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1.0) * 20.0;
    let mid = [(lo[0] + hi[0]) * 0.5, (lo[1] + hi[1]) * 0.5];
    p.push([mid[0] - span, mid[1] - span]);
    p.push([mid[0] + span, mid[1] - span]);
    p.push([mid[0], mid[1] + span]);
    let mut tris: Vec<[usize; 3]> = vec![[n, n + 1, n + 2]];
    for i in 0..n {
        let q = p[i];
        let (bad, keep): (Vec<[usize; 3]>, Vec<[usize; 3]>) =
            tris.iter().partition(|t| in_circumcircle(&p, **t, q));
        // Boundary of the cavity: edges that belong to exactly one bad triangle.
        let mut edges: Vec<(usize, usize)> = Vec::new();
        for t in &bad {
            for k in 0..3 {
                let e = (t[k], t[(k + 1) % 3]);
                if let Some(pos) =
                    edges.iter().position(|&(a, b)| a == e.1 && b == e.0 || a == e.0 && b == e.1)
                {
                    edges.swap_remove(pos);
                } else {
                    edges.push(e);
                }
            }
        }
        tris = keep;
        tris.extend(edges.into_iter().map(|(a, b)| [a, b, i]));
    }
    tris.retain(|t| t.iter().all(|&v| v < n));
    tris.retain(|t| orient(&p, t[0], t[1], t[2]).abs() > 1e-9);
    if tris.is_empty() {
        return Err(TriangulateError::TooFewPoints);
    }
    Ok(tris)
}

fn has_edge(tris: &[[usize; 3]], a: usize, b: usize) -> bool {
    tris.iter().any(|t| t.contains(&a) && t.contains(&b))
}

/// Segments `ab` and `cd` cross at a point interior to both.
fn crosses(p: &[[f64; 2]], a: usize, b: usize, c: usize, d: usize) -> bool {
    if a == c || a == d || b == c || b == d {
        return false;
    }
    let o1 = orient(p, a, b, c);
    let o2 = orient(p, a, b, d);
    let o3 = orient(p, c, d, a);
    let o4 = orient(p, c, d, b);
    o1 * o2 < 0.0 && o3 * o4 < 0.0
}

/// Forces each edge of `constraints` into the triangulation by flipping the
/// edges that cross it (always possible in a valid triangulation when the
/// constraints do not cross each other).
pub fn enforce_edges(
    points: &[Point],
    tris: &mut [[usize; 3]],
    constraints: &[(usize, usize)],
) -> Result<(), TriangulateError> {
    let p: Vec<[f64; 2]> = points.iter().map(|q| [f64::from(q[0]), f64::from(q[1])]).collect();
    for &(a, b) in constraints {
        let mut guard = 0;
        while !has_edge(tris, a, b) {
            guard += 1;
            if guard > 10_000 {
                return Err(TriangulateError::Constraint(a, b));
            }
            let mut flipped = false;
            'search: for i in 0..tris.len() {
                for k in 0..3 {
                    let (c, d, e) = (tris[i][k], tris[i][(k + 1) % 3], tris[i][(k + 2) % 3]);
                    if !crosses(&p, a, b, c, d) {
                        continue;
                    }
                    let Some(j) =
                        (0..tris.len()).find(|&j| j != i && tris[j].contains(&c) && tris[j].contains(&d))
                    else {
                        continue;
                    };
                    let Some(&f) = tris[j].iter().find(|&&v| v != c && v != d) else { continue };
                    // Only a strictly convex quad can be flipped.
                    if !crosses(&p, c, d, e, f) {
                        continue;
                    }
                    tris[i] = [e, f, c];
                    tris[j] = [f, e, d];
                    flipped = true;
                    break 'search;
                }
            }
            if !flipped {
                return Err(TriangulateError::Constraint(a, b));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_with_centre_gives_four_triangles() {
        let pts = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0], [5.0, 4.0]];
        let t = delaunay(&pts).unwrap();
        assert_eq!(t.len(), 4);
    }

    #[test]
    fn forced_edge_appears() {
        // A flat hexagon-ish point set where the Delaunay diagonal is the other one.
        let pts = [[0.0, 0.0], [10.0, -1.0], [20.0, 0.0], [10.0, 1.0]];
        let mut t = delaunay(&pts).unwrap();
        assert!(has_edge(&t, 1, 3));
        enforce_edges(&pts, &mut t, &[(0, 2)]).unwrap();
        assert!(has_edge(&t, 0, 2));
        assert_eq!(t.len(), 2);
    }
}
