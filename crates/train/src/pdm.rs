//! Training the point distribution model of [`sender::pdm`]: generalised
//! Procrustes alignment of reference shapes, then PCA. Offline only (`salam
//! init-eval`); a call loads the trained model from the shipped JSON.

use fap::schema::{FcpSet, NUM_FCP, Point, fcp};
use sender::pdm::{Pdm, Similarity};

/// Coordinates of one shape: x then y of each point in id order.
const DIM: usize = 2 * NUM_FCP;

fn flat(p: &[Point]) -> Vec<f32> {
    p.iter().flat_map(|q| [q[0], q[1]]).collect()
}

/// Centred, IOD-1 copy of a shape (the starting mean for alignment).
fn normalise(p: &FcpSet) -> FcpSet {
    let n = NUM_FCP as f32;
    let c = p.iter().fold([0.0, 0.0], |c, q| [c[0] + q[0] / n, c[1] + q[1] / n]);
    let e = [p[fcp(27)][0] - p[fcp(9)][0], p[fcp(27)][1] - p[fcp(9)][1]];
    let s = e[0].hypot(e[1]).max(1e-6);
    // Rotate so the eye line is horizontal: the mean then has a fixed pose.
    let (cos, sin) = (e[0] / s, e[1] / s);
    let mut out = *p;
    for q in out.iter_mut() {
        let (x, y) = (q[0] - c[0], q[1] - c[1]);
        *q = [(cos * x + sin * y) / s, (-sin * x + cos * y) / s];
    }
    out
}

/// Trains on `shapes` (pixels, any pose): generalised Procrustes
/// alignment, then PCA keeping the modes that explain `keep` of the
/// variance (at most 20). Needs at least two shapes.
pub fn train_pdm(shapes: &[FcpSet], keep: f32) -> Pdm {
    let mut mean = normalise(&shapes[0]);
    let w = [1.0; NUM_FCP];
    let mut aligned: Vec<FcpSet> = Vec::with_capacity(shapes.len());
    for _ in 0..4 {
        aligned.clear();
        for s in shapes {
            let t = Similarity::fit(s, &mean, &w);
            let mut a = *s;
            for q in a.iter_mut() {
                *q = t.apply(*q);
            }
            aligned.push(a);
        }
        let n = aligned.len() as f32;
        let mut m = [[0.0f32; 2]; NUM_FCP];
        for a in &aligned {
            for (mi, q) in m.iter_mut().zip(a) {
                mi[0] += q[0] / n;
                mi[1] += q[1] / n;
            }
        }
        mean = normalise(&m);
    }
    let mflat = flat(&mean);
    let mut cov = vec![0.0f64; DIM * DIM];
    for a in &aligned {
        let d: Vec<f64> = flat(a).iter().zip(&mflat).map(|(x, m)| f64::from(x - m)).collect();
        for i in 0..DIM {
            for j in 0..DIM {
                cov[i * DIM + j] += d[i] * d[j];
            }
        }
    }
    let n = aligned.len().max(2) as f64 - 1.0;
    cov.iter_mut().for_each(|c| *c /= n);
    let (vals, vecs) = jacobi_eigen(cov, DIM);
    let mut order: Vec<usize> = (0..DIM).collect();
    order.sort_by(|&a, &b| vals[b].total_cmp(&vals[a]));
    let total: f64 = vals.iter().map(|v| v.max(0.0)).sum::<f64>().max(1e-18);
    let (mut modes, mut variances, mut acc) = (Vec::new(), Vec::new(), 0.0);
    for &k in &order {
        if acc / total >= f64::from(keep) || modes.len() >= 20 || vals[k] <= 0.0 {
            break;
        }
        acc += vals[k];
        modes.push((0..DIM).map(|i| vecs[i * DIM + k] as f32).collect());
        variances.push(vals[k] as f32);
    }
    Pdm { mean: mean.to_vec(), modes, variances }
}

/// Eigenvalues and eigenvectors (columns of the returned row-major matrix)
/// of a symmetric `n×n` matrix, by cyclic Jacobi rotations: 58×58 converges
/// in a few sweeps, and needs no linear-algebra dependency.
fn jacobi_eigen(mut a: Vec<f64>, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut v = vec![0.0; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    for _ in 0..50 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * n + j].powi(2))
            .sum();
        if off < 1e-22 {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq.abs() < 1e-30 {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[k * n + p], a[k * n + q]);
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p * n + k], a[q * n + k]);
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..n).map(|i| a[i * n + i]).collect(), v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn face(open: f32, tilt: f32, scale: f32) -> FcpSet {
        let mut s = [[0.0f32; 2]; NUM_FCP];
        for (i, q) in s.iter_mut().enumerate() {
            let a = i as f32 * 0.7;
            *q = [a.cos(), a.sin() * 0.8];
        }
        s[fcp(9)] = [-0.5, -0.3];
        s[fcp(27)] = [0.5, -0.3];
        s[fcp(2)][1] += open;
        let t = Similarity::from_parts([scale * tilt.cos(), scale * tilt.sin()], [200.0, 150.0]);
        s.map(|q| t.apply(q))
    }

    #[test]
    fn one_mode_explains_one_varying_point_and_fit_repairs_an_outlier() {
        let shapes: Vec<FcpSet> =
            (0..40).map(|k| face(0.02 * (k % 10) as f32, 0.05 * (k % 7) as f32, 80.0 + k as f32)).collect();
        let pdm = train_pdm(&shapes, 0.99);
        assert_eq!(pdm.modes.len(), 1, "variances {:?}", pdm.variances);
        let truth = face(0.15, 0.1, 100.0);
        let mut target = truth;
        target[fcp(5)][0] += 40.0;
        let mut w = [1.0; NUM_FCP];
        w[fcp(5)] = 0.0;
        let (fit, _) = pdm.fit(&target, &w, 0.0);
        for (i, (a, b)) in fit.iter().zip(&truth).enumerate() {
            assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 0.5, "point {}: {a:?} vs {b:?}", i + 1);
        }
    }
}
