//! Normalised cross-correlation of an 11×11 template over a search patch.
//!
//! The template is normalised once; the patch's window means and energies come
//! from a small integral image, so each search position costs one 121-term dot
//! product. The loop runs along a whole row of search offsets at once so the
//! compiler can vectorise it. Buffers live in [`Scratch`]: no allocation per
//! point per frame.

use crate::input::Frame;
use crate::warp::{Affine, sample_patch, sample_patch_fine, sample_rect};

/// Template side (the paper's 11×11 flow window).
pub const TSIDE: usize = 11;
/// Template half side.
pub const THALF: usize = TSIDE / 2;
const TN: usize = TSIDE * TSIDE;
/// Largest search radius supported (offsets −R..=R).
pub const MAX_RADIUS: usize = 24;
const MAX_SIDE: usize = 2 * MAX_RADIUS + TSIDE;
/// Search offsets are scored this many at a time: a fixed-size block the
/// compiler keeps in SIMD registers (patch rows are padded to fit).
const LANES: usize = 8;

/// A normalised template: unit energy, and zero mean when built for ZNCC.
#[derive(Debug, Clone)]
pub struct Template {
    v: [f32; TN],
    zero_mean: bool,
    /// False when the patch is flat (no texture): its scores mean nothing.
    pub textured: bool,
}

impl Template {
    /// Normalises an 11×11 patch. `zero_mean` selects ZNCC (robust to
    /// brightness and contrast change) over plain NCC (the paper's baseline).
    pub fn new(patch: &[f32], zero_mean: bool) -> Template {
        let mut v = [0f32; TN];
        v.copy_from_slice(&patch[..TN]);
        let mean = if zero_mean { v.iter().sum::<f32>() / TN as f32 } else { 0.0 };
        v.iter_mut().for_each(|x| *x -= mean);
        let e = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        // Under ~0.5 grey levels of standard deviation there is nothing to match.
        let textured = e > 0.5 * (TN as f32).sqrt();
        if e > 1e-6 {
            v.iter_mut().for_each(|x| *x /= e);
        }
        Template { v, zero_mean, textured }
    }

    /// Cuts the template around a (sub-pixel) canonical point of `frame` seen
    /// through `map`.
    pub fn cut(frame: &Frame, map: &Affine, centre: [f32; 2], zero_mean: bool) -> Template {
        Template::cut_with(frame, map, centre, zero_mean, true)
    }

    /// As [`Template::cut`], sampling with the kernel the template will be
    /// refined with (`fine`: Lanczos-2, else bilinear), so both see the same blur.
    pub fn cut_with(frame: &Frame, map: &Affine, centre: [f32; 2], zero_mean: bool, fine: bool) -> Template {
        let mut p = [0f32; TN];
        if fine {
            sample_patch_fine(frame, map, centre, TSIDE, &mut p);
        } else {
            sample_patch(frame, map, centre, TSIDE, &mut p);
        }
        Template::new(&p, zero_mean)
    }
}

/// Reusable buffers for searches.
pub struct Scratch {
    patch: Vec<f32>,
    sum: Vec<f64>,
    sq: Vec<f64>,
    /// Scores of the last search, `(2R+1)²`, row-major by offset y then x.
    pub scores: Vec<f32>,
    /// Room for a caller's per-offset values (the tracker's prior-weighted
    /// costs), as long as `scores`.
    pub costs: Vec<f32>,
}

impl Default for Scratch {
    fn default() -> Self {
        Scratch {
            // Room for [`integral_avx`]'s reads past the last row (4 at a time).
            patch: vec![0.0; (MAX_SIDE + LANES) * (MAX_SIDE + 4)],
            sum: vec![0.0; (MAX_SIDE + 1) * integral_width(MAX_SIDE)],
            sq: vec![0.0; (MAX_SIDE + 1) * integral_width(MAX_SIDE)],
            scores: vec![0.0; (2 * MAX_RADIUS + 1) * (2 * MAX_RADIUS + 1)],
            costs: vec![0.0; (2 * MAX_RADIUS + 1) * (2 * MAX_RADIUS + 1)],
        }
    }
}

/// Scores every integer offset −r..=r (in canonical pixels) of the template
/// around `centre`, writing `scratch.scores`. Returns the side `2r+1`.
pub fn search(
    frame: &Frame,
    map: &Affine,
    centre: [f32; 2],
    r: usize,
    t: &Template,
    scratch: &mut Scratch,
) -> usize {
    search_rect(frame, map, centre, r, r, t, scratch).0
}

/// As [`search`] over −rx..=rx × −ry..=ry (lips move far vertically, little
/// sideways); scores are row-major with row length `2rx+1`. Returns the
/// numbers of offsets `(2rx+1, 2ry+1)`.
pub fn search_rect(
    frame: &Frame,
    map: &Affine,
    centre: [f32; 2],
    rx: usize,
    ry: usize,
    t: &Template,
    scratch: &mut Scratch,
) -> (usize, usize) {
    let (rx, ry) = (rx.min(MAX_RADIUS), ry.min(MAX_RADIUS));
    let (sx, sy) = (2 * rx + TSIDE, 2 * ry + TSIDE);
    let (nx, ny) = (2 * rx + 1, 2 * ry + 1);
    // Rows padded to whole blocks of LANES offsets; column 0 stays at offset −rx.
    let nxp = nx.div_ceil(LANES) * LANES;
    let sxp = nxp + TSIDE - 1;
    let Scratch { patch, sum, sq, scores, .. } = scratch;
    let shifted = [centre[0] + (sxp / 2) as f32 - (sx / 2) as f32, centre[1]];
    sample_rect(frame, map, shifted, sxp, sy, &mut patch[..sxp * sy]);
    dot_products(patch, sxp, (nx, ny, nxp), &t.v, scores);
    let w = Windows { patch, sxp, size: (sx, sy), n: (nx, ny), zero_mean: t.zero_mean };
    normalise(w, (sum, sq), scores);
    (nx, ny)
}

/// The template's raw dot product with the window at every offset, into
/// `scores` (row length `nx`). With AVX (checked at run time; the same
/// code, compiled for 8-wide registers, and no fused multiply-add, so the
/// same sums) where the machine has it.
fn dot_products(patch: &[f32], sxp: usize, dims: (usize, usize, usize), tv: &[f32; TN], scores: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX, checked on the line above.
        unsafe { dot_products_avx(patch, sxp, dims, tv, scores) };
        return;
    }
    dot_products_any(patch, sxp, dims, tv, scores);
}

/// [`dot_products_any`] compiled with AVX enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn dot_products_avx(
    patch: &[f32],
    sxp: usize,
    dims: (usize, usize, usize),
    tv: &[f32; TN],
    scores: &mut [f32],
) {
    dot_products_any(patch, sxp, dims, tv, scores);
}

/// [`dot_products`] for any CPU: offset rows ROWS at a time, so each tap's
/// multiply-add feeds ROWS independent accumulators instead of one serial
/// chain (the loop was bound by the add's latency, not its width). Every
/// score sums its 121 products in the same order.
#[inline(always)]
fn dot_products_any(
    patch: &[f32],
    sxp: usize,
    (nx, ny, nxp): (usize, usize, usize),
    tv: &[f32; TN],
    scores: &mut [f32],
) {
    let mut dy = 0;
    while dy < ny {
        // The last rows of offsets as one block too (3, 2 or 1 of them).
        let rows = (ny - dy).min(ROWS);
        for bx in (0..nxp).step_by(LANES) {
            let n = (nx - bx).min(LANES);
            match rows {
                4 => put_rows(dot_rows::<4>(patch, sxp, dy, bx, tv), scores, nx, (dy, bx), n),
                3 => put_rows(dot_rows::<3>(patch, sxp, dy, bx, tv), scores, nx, (dy, bx), n),
                2 => put_rows(dot_rows::<2>(patch, sxp, dy, bx, tv), scores, nx, (dy, bx), n),
                _ => put_rows(dot_rows::<1>(patch, sxp, dy, bx, tv), scores, nx, (dy, bx), n),
            }
        }
        dy += rows;
    }
}

/// Writes the first `n` sums of each of `acc`'s rows of offsets (from row
/// `dy`, column `bx`) into `scores` (row length `nx`).
#[inline(always)]
fn put_rows<const R: usize>(
    acc: [[f32; LANES]; R],
    scores: &mut [f32],
    nx: usize,
    (dy, bx): (usize, usize),
    n: usize,
) {
    for (r, a) in acc.iter().enumerate() {
        let dst = &mut scores[(dy + r) * nx + bx..][..n];
        if n == LANES {
            dst.copy_from_slice(a);
        } else {
            // Element by element: a call to `memcpy` for a few floats costs more.
            for (d, &v) in dst.iter_mut().zip(a) {
                *d = v;
            }
        }
    }
}

/// A search patch and the windows [`normalise`] scores in it.
#[derive(Clone, Copy)]
struct Windows<'a> {
    patch: &'a [f32],
    /// Patch row length (padded).
    sxp: usize,
    /// Patch size actually sampled.
    size: (usize, usize),
    /// Offsets per row and rows of offsets.
    n: (usize, usize),
    zero_mean: bool,
}

/// Divides each raw dot product in `scores` by its window's energy (and
/// removes its mean for ZNCC), from integral images of the patch. With AVX
/// where the machine has it, as [`dot_products`].
fn normalise(w: Windows, integral: (&mut [f64], &mut [f64]), scores: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX, checked on the line above.
        unsafe { normalise_avx(w, integral, scores) };
        return;
    }
    normalise_any(w, integral, scores);
}

/// [`normalise`] with AVX: the integral images four rows at a time
/// ([`integral_avx`]) and the windows four offsets at a time
/// ([`windows_avx`]), the same arithmetic lane by lane.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn normalise_avx(w: Windows, (sum, sq): (&mut [f64], &mut [f64]), scores: &mut [f32]) {
    let Windows { patch, sxp, size: (sx, sy), n: (nx, ny), zero_mean } = w;
    let iw = integral_width(sx);
    integral(patch, sxp, (sx, sy), (&mut *sum, &mut *sq));
    // The windows of whole blocks of 4 offsets are read.
    let reads = (ny + TSIDE - 1) * iw + nx.div_ceil(4) * 4 + TSIDE;
    if nx > 0 && ny > 0 && reads <= sum.len().min(sq.len()) && scores.len() >= nx * ny {
        // SAFETY: AVX is enabled here; the reads fit (checked above).
        unsafe { windows_avx((sum, sq), iw, (nx, ny), zero_mean, scores) };
    } else {
        windows_any((sum, sq), iw, (nx, ny), zero_mean, scores);
    }
}

/// [`normalise`] for any CPU.
fn normalise_any(w: Windows, (sum, sq): (&mut [f64], &mut [f64]), scores: &mut [f32]) {
    let Windows { patch, sxp, size: (sx, sy), n: (nx, ny), zero_mean } = w;
    // Integral images of the patch for window sums (f64: no cancellation).
    integral_any(patch, sxp, (sx, sy), (&mut *sum, &mut *sq));
    windows_any((sum, sq), integral_width(sx), (nx, ny), zero_mean, scores);
}

/// Each window's sum and energy from the integral images (rows of `iw`),
/// and the raw dot product in `scores` divided by the window's norm (0
/// for a flat window).
fn windows_any(
    (sum, sq): (&[f64], &[f64]),
    iw: usize,
    (nx, ny): (usize, usize),
    zero_mean: bool,
    scores: &mut [f32],
) {
    for dy in 0..ny {
        let (top, bot) = (&sum[dy * iw..], &sum[(dy + TSIDE) * iw..]);
        let (qtop, qbot) = (&sq[dy * iw..], &sq[(dy + TSIDE) * iw..]);
        for (dx, out) in scores[dy * nx..(dy + 1) * nx].iter_mut().enumerate() {
            let x1 = dx + TSIDE;
            let s = bot[x1] - top[x1] - bot[dx] + top[dx];
            let q = qbot[x1] - qtop[x1] - qbot[dx] + qtop[dx];
            let var = if zero_mean { q - s * s / TN as f64 } else { q };
            *out = if var > 1e-3 { *out / (var.sqrt() as f32) } else { 0.0 };
        }
    }
}

/// [`windows_any`] four offsets at a time (IEEE square roots and divisions
/// are exact, so the same values). Safety: the CPU has AVX, `scores` holds
/// `nx · ny`, and the images hold the windows of whole blocks of 4 offsets:
/// `(ny + TSIDE − 1)·iw + ⌈nx/4⌉·4 + TSIDE` values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn windows_avx(
    (sum, sq): (&[f64], &[f64]),
    iw: usize,
    (nx, ny): (usize, usize),
    zero_mean: bool,
    scores: &mut [f32],
) {
    use std::arch::x86_64::*;
    let (ps, pq) = (sum.as_ptr(), sq.as_ptr());
    let (tn, floor) = (_mm256_set1_pd(TN as f64), _mm256_set1_pd(1e-3));
    for dy in 0..ny {
        for dx in (0..nx).step_by(4) {
            // SAFETY: inside the images by this function's contract.
            let (s, q) = unsafe {
                let at = |p: *const f64, y: usize, x: usize| _mm256_loadu_pd(p.add(y * iw + x));
                let (y0, y1, x1) = (dy, dy + TSIDE, dx + TSIDE);
                let s = _mm256_add_pd(
                    _mm256_sub_pd(_mm256_sub_pd(at(ps, y1, x1), at(ps, y0, x1)), at(ps, y1, dx)),
                    at(ps, y0, dx),
                );
                let q = _mm256_add_pd(
                    _mm256_sub_pd(_mm256_sub_pd(at(pq, y1, x1), at(pq, y0, x1)), at(pq, y1, dx)),
                    at(pq, y0, dx),
                );
                (s, q)
            };
            let var = if zero_mean { _mm256_sub_pd(q, _mm256_div_pd(_mm256_mul_pd(s, s), tn)) } else { q };
            // `var > 1e-3` (false for NaN), as 32-bit lanes: the low halves.
            let big = _mm256_castpd_ps(_mm256_cmp_pd::<_CMP_GT_OQ>(var, floor));
            let big =
                _mm_shuffle_ps::<0b10_00_10_00>(_mm256_castps256_ps128(big), _mm256_extractf128_ps::<1>(big));
            let norm = _mm256_cvtpd_ps(_mm256_sqrt_pd(var));
            let out = &mut scores[dy * nx + dx..(dy + 1) * nx];
            let n = out.len().min(4);
            let mut raw = [0f32; 4];
            raw[..n].copy_from_slice(&out[..n]);
            // SAFETY: `raw` has 4 floats.
            unsafe {
                let v = _mm_and_ps(_mm_div_ps(_mm_loadu_ps(raw.as_ptr()), norm), big);
                _mm_storeu_ps(raw.as_mut_ptr(), v);
            }
            out[..n].copy_from_slice(&raw[..n]);
        }
    }
}

/// Row length of [`integral`]'s images of a patch `sx` wide: one more than
/// whole blocks of 4 columns, so [`integral_avx`] writes rows whole.
fn integral_width(sx: usize) -> usize {
    sx.div_ceil(4) * 4 + 1
}

/// Integral images of the `sx × sy` patch (row length `sxp`) into `sum` and
/// `sq` (rows of [`integral_width`]): entry `(y + 1, x + 1)` is entry `(y, x
/// + 1)` plus row `y`'s running sum to `x` (of the values, or of their
/// squares), in f64; row and column 0 are zero. With AVX where the machine
/// has it ([`integral_avx`], the same additions); [`integral_any`] else.
fn integral(patch: &[f32], sxp: usize, (sx, sy): (usize, usize), (sum, sq): (&mut [f64], &mut [f64])) {
    #[cfg(target_arch = "x86_64")]
    {
        let iw = integral_width(sx);
        // Whole blocks of 4 rows and 4 columns are read.
        let reads = (sy.div_ceil(4) * 4).saturating_sub(1) * sxp + sx.div_ceil(4) * 4;
        if sx > 0
            && sy > 0
            && reads <= patch.len()
            && (sy + 1) * iw <= sum.len().min(sq.len())
            && std::arch::is_x86_feature_detected!("avx")
        {
            // SAFETY: AVX is present; the reads and writes fit (checked above).
            unsafe { integral_avx(patch, sxp, (sx, sy), (sum, sq)) };
            return;
        }
    }
    integral_any(patch, sxp, (sx, sy), (sum, sq));
}

/// [`integral`] for any CPU: two rows per pass, their running row sums
/// being independent chains, which the serial f64 adds need to overlap.
fn integral_any(patch: &[f32], sxp: usize, (sx, sy): (usize, usize), (sum, sq): (&mut [f64], &mut [f64])) {
    let iw = integral_width(sx);
    sum[..iw].fill(0.0);
    sq[..iw].fill(0.0);
    let mut y = 0;
    while y + 2 <= sy {
        let (done, rest) = sum.split_at_mut((y + 1) * iw);
        let (row0, rest) = rest.split_at_mut(iw);
        let (above, row1) = (&done[y * iw..], &mut rest[..iw]);
        let (qdone, qrest) = sq.split_at_mut((y + 1) * iw);
        let (qrow0, qrest) = qrest.split_at_mut(iw);
        let (qabove, qrow1) = (&qdone[y * iw..], &mut qrest[..iw]);
        let (src0, src1) = (&patch[y * sxp..y * sxp + sx], &patch[(y + 1) * sxp..(y + 1) * sxp + sx]);
        let (mut rs0, mut rq0, mut rs1, mut rq1) = (0f64, 0f64, 0f64, 0f64);
        (row0[0], qrow0[0], row1[0], qrow1[0]) = (0.0, 0.0, 0.0, 0.0);
        for x in 0..sx {
            let (v0, v1) = (f64::from(src0[x]), f64::from(src1[x]));
            rs0 += v0;
            rq0 += v0 * v0;
            rs1 += v1;
            rq1 += v1 * v1;
            let (a, q) = (above[x + 1] + rs0, qabove[x + 1] + rq0);
            row0[x + 1] = a;
            qrow0[x + 1] = q;
            row1[x + 1] = a + rs1;
            qrow1[x + 1] = q + rq1;
        }
        y += 2;
    }
    if y < sy {
        let (done, rest) = sum.split_at_mut((y + 1) * iw);
        let (above, row) = (&done[y * iw..], &mut rest[..iw]);
        let (qdone, qrest) = sq.split_at_mut((y + 1) * iw);
        let (qabove, qrow) = (&qdone[y * iw..], &mut qrest[..iw]);
        let src = &patch[y * sxp..y * sxp + sx];
        let (mut rs, mut rq) = (0f64, 0f64);
        row[0] = 0.0;
        qrow[0] = 0.0;
        for x in 0..sx {
            let v = f64::from(src[x]);
            rs += v;
            rq += v * v;
            row[x + 1] = above[x + 1] + rs;
            qrow[x + 1] = qabove[x + 1] + rq;
        }
    }
}

/// [`integral`] with AVX, four rows at a time: their running row sums in
/// the lanes of one register (each lane the scalar chain of its row, in
/// column order), four columns of them turned by a 4 × 4 transpose into four
/// rows' runs, each added to the row above it, as [`integral_any`] does.
/// Rows past `sy` and columns past `sx` of the last blocks are read but
/// never stored (rows) or never used (columns: a row's running sum only
/// flows rightward). Safety: the CPU has AVX, the patch holds whole blocks
/// of 4 rows and 4 columns, and `sum` and `sq` hold `sy + 1` rows of
/// [`integral_width`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn integral_avx(
    patch: &[f32],
    sxp: usize,
    (sx, sy): (usize, usize),
    (sum, sq): (&mut [f64], &mut [f64]),
) {
    use std::arch::x86_64::*;
    let iw = integral_width(sx);
    let (p, ps, pq) = (patch.as_ptr(), sum.as_mut_ptr(), sq.as_mut_ptr());
    // SAFETY (every access below): inside the buffers by this function's contract.
    unsafe {
        for x in 0..iw {
            *ps.add(x) = 0.0;
            *pq.add(x) = 0.0;
        }
        for y0 in (0..sy).step_by(4) {
            let rows = (sy - y0).min(4);
            for r in 1..=rows {
                *ps.add((y0 + r) * iw) = 0.0;
                *pq.add((y0 + r) * iw) = 0.0;
            }
            let (mut rs, mut rq) = (_mm256_setzero_pd(), _mm256_setzero_pd());
            for x0 in (0..sx).step_by(4) {
                let a: [__m128; 4] = [
                    _mm_loadu_ps(p.add(y0 * sxp + x0)),
                    _mm_loadu_ps(p.add((y0 + 1) * sxp + x0)),
                    _mm_loadu_ps(p.add((y0 + 2) * sxp + x0)),
                    _mm_loadu_ps(p.add((y0 + 3) * sxp + x0)),
                ];
                // Columns x0 .. x0 + 3, each across the four rows.
                let (t0, t1) = (_mm_unpacklo_ps(a[0], a[1]), _mm_unpackhi_ps(a[0], a[1]));
                let (t2, t3) = (_mm_unpacklo_ps(a[2], a[3]), _mm_unpackhi_ps(a[2], a[3]));
                let cols = [
                    _mm_movelh_ps(t0, t2),
                    _mm_movehl_ps(t2, t0),
                    _mm_movelh_ps(t1, t3),
                    _mm_movehl_ps(t3, t1),
                ];
                let mut s = [_mm256_setzero_pd(); 4];
                let mut q = [_mm256_setzero_pd(); 4];
                for i in 0..4 {
                    let v = _mm256_cvtps_pd(cols[i]);
                    rs = _mm256_add_pd(rs, v);
                    rq = _mm256_add_pd(rq, _mm256_mul_pd(v, v));
                    (s[i], q[i]) = (rs, rq);
                }
                // Back to rows: row r's runs at columns x0 .. x0 + 3.
                let turn = |m: [__m256d; 4]| {
                    let (t0, t1) = (_mm256_unpacklo_pd(m[0], m[1]), _mm256_unpackhi_pd(m[0], m[1]));
                    let (t2, t3) = (_mm256_unpacklo_pd(m[2], m[3]), _mm256_unpackhi_pd(m[2], m[3]));
                    [
                        _mm256_permute2f128_pd::<0x20>(t0, t2),
                        _mm256_permute2f128_pd::<0x20>(t1, t3),
                        _mm256_permute2f128_pd::<0x31>(t0, t2),
                        _mm256_permute2f128_pd::<0x31>(t1, t3),
                    ]
                };
                let (s, q) = (turn(s), turn(q));
                let mut above = _mm256_loadu_pd(ps.add(y0 * iw + x0 + 1));
                let mut qabove = _mm256_loadu_pd(pq.add(y0 * iw + x0 + 1));
                for r in 0..rows {
                    above = _mm256_add_pd(above, s[r]);
                    qabove = _mm256_add_pd(qabove, q[r]);
                    _mm256_storeu_pd(ps.add((y0 + r + 1) * iw + x0 + 1), above);
                    _mm256_storeu_pd(pq.add((y0 + r + 1) * iw + x0 + 1), qabove);
                }
            }
        }
    }
}

/// Rows of search offsets [`search_rect`] scores together.
const ROWS: usize = 4;

/// The template's dot products with the windows at offsets `bx..bx+LANES`
/// of patch rows `dy..dy+R` (row length `sxp`): `R` rows of `LANES` sums,
/// each over the 121 taps in row-major order.
#[inline(always)]
fn dot_rows<const R: usize>(
    patch: &[f32],
    sxp: usize,
    dy: usize,
    bx: usize,
    tv: &[f32; TN],
) -> [[f32; LANES]; R] {
    let mut acc = [[0f32; LANES]; R];
    for ty in 0..TSIDE {
        let trow = &tv[ty * TSIDE..(ty + 1) * TSIDE];
        let rows: [&[f32]; R] = std::array::from_fn(|r| {
            let k = (dy + r + ty) * sxp + bx;
            &patch[k..k + LANES + TSIDE - 1]
        });
        for (cx, &w) in trow.iter().enumerate() {
            for (a, row) in acc.iter_mut().zip(&rows) {
                let src: &[f32; LANES] = row[cx..cx + LANES].try_into().unwrap_or(&[0.0; LANES]);
                for (v, &s) in a.iter_mut().zip(src) {
                    *v += w * s;
                }
            }
        }
    }
    acc
}

/// The best entry of the last square search: `(dx, dy, score)`, offsets in −r..=r.
pub fn best(scores: &[f32], n: usize) -> (isize, isize, f32) {
    best_rect(scores, n, n)
}

/// The best entry of the last rectangular search.
pub fn best_rect(scores: &[f32], nx: usize, ny: usize) -> (isize, isize, f32) {
    let (rx, ry) = ((nx / 2) as isize, (ny / 2) as isize);
    let mut b = (0, 0, f32::NEG_INFINITY);
    for (k, &s) in scores[..nx * ny].iter().enumerate() {
        if s > b.2 {
            b = ((k % nx) as isize - rx, (k / nx) as isize - ry, s);
        }
    }
    b
}

/// Vertex of the parabola through (−1, a), (0, b), (1, c), clamped to ±0.5.
#[inline]
pub fn parabola(a: f32, b: f32, c: f32) -> f32 {
    let den = a - 2.0 * b + c;
    if den < -1e-9 { (0.5 * (a - c) / den).clamp(-0.5, 0.5) } else { 0.0 }
}

/// Refines a match to sub-pixel precision by Gauss–Newton on the ZNCC
/// objective (Lucas–Kanade for a translation, with the patch normalised as
/// the template is), sampling with Lanczos-2: its fixed point is the true
/// correlation peak, where a parabola through three scores, or bilinear
/// sampling, is biased by up to ~0.1 px. Start from [`peak_offset`]'s
/// estimate; `steps` Gauss–Newton steps, the last taken without re-scoring
/// (it moves the point by hundredths of a pixel). Returns the refined
/// canonical position and its ZNCC score.
/// `fine: false` samples bilinearly (4× cheaper; for templates cut the same way).
pub fn refine(
    frame: &Frame,
    map: &Affine,
    start: [f32; 2],
    t: &Template,
    steps: usize,
    fine: bool,
    scratch: &mut Scratch,
) -> ([f32; 2], f32) {
    refine_with(frame, map, start, t, steps.max(1), fine, false, scratch)
}

/// Sub-pixel offset of the peak at `(dx, dy)` of the last search (offsets
/// −r..=r), from parabolas through its neighbours: a cheap first estimate.
pub fn peak_offset(scores: &[f32], nx: usize, ny: usize, dx: isize, dy: isize) -> [f32; 2] {
    let (cx, cy) = ((dx + (nx / 2) as isize) as usize, (dy + (ny / 2) as isize) as usize);
    let at = |x: usize, y: usize| scores[y * nx + x];
    let ox = if cx >= 1 && cx + 1 < nx { parabola(at(cx - 1, cy), at(cx, cy), at(cx + 1, cy)) } else { 0.0 };
    let oy = if cy >= 1 && cy + 1 < ny { parabola(at(cx, cy - 1), at(cx, cy), at(cx, cy + 1)) } else { 0.0 };
    [ox, oy]
}

/// One Gauss–Newton step's sums of [`refine_with`] on a `(TSIDE + 2)²`
/// patch (its border gives the gradients) against template values `tv`,
/// with pixel weights `w` summing to `cnt`: the normal equations `[h11,
/// h12, h22, b1, b2]` (zeros unless `step`: the score alone) and the score
/// `n·t`; `None` for a flat patch. Every
/// sum is a serial chain in pixel order, as ever; the independent chains
/// run side by side ([`crate::simd::serial_sums`]).
#[inline(always)]
fn gauss_newton(
    patch: &[f32],
    tv: &[f32; TN],
    w: impl Fn(usize) -> f32,
    cnt: f32,
    step: bool,
) -> Option<([f32; 5], f32)> {
    const S: usize = TSIDE + 2;
    let inner = |i: usize, j: usize| patch[(j + 1) * S + i + 1];
    let mut mean = 0f32;
    for j in 0..TSIDE {
        for i in 0..TSIDE {
            mean += w(j * TSIDE + i) * inner(i, j);
        }
    }
    mean /= cnt;
    let mut e = 0f32;
    for j in 0..TSIDE {
        for i in 0..TSIDE {
            e += w(j * TSIDE + i) * (inner(i, j) - mean).powi(2);
        }
    }
    let e = e.sqrt();
    if e < 1e-3 {
        return None;
    }
    // Normalised patch n, its gradient g (canonical axes), and n·t:
    // element-wise first (the divisions vectorise), then the sums in
    // their original order.
    let mut n = [0f32; TN];
    let mut gx = [0f32; TN];
    let mut gy = [0f32; TN];
    for j in 0..TSIDE {
        for i in 0..TSIDE {
            let k = j * TSIDE + i;
            let c = (j + 1) * S + i + 1;
            let wk = w(k);
            n[k] = wk * (patch[c] - mean) / e;
            gx[k] = wk * 0.5 * (patch[c + 1] - patch[c - 1]) / e;
            gy[k] = wk * 0.5 * (patch[c + S] - patch[c - S]) / e;
        }
    }
    let nt_k: [f32; TN] = std::array::from_fn(|k| n[k] * tv[k]);
    let ngx_k: [f32; TN] = std::array::from_fn(|k| n[k] * gx[k]);
    let ngy_k: [f32; TN] = std::array::from_fn(|k| n[k] * gy[k]);
    let [nt, ngx, ngy, gxs, gys] = crate::simd::serial_sums([&nt_k, &ngx_k, &ngy_k, &gx, &gy]);
    if !step {
        return Some(([0.0; 5], nt));
    }
    // d n / d shift = (g − mean g) − n (n·g): the exact Jacobian of the
    // normalised patch, so a perfect match is a fixed point.
    let (mgx, mgy) = (gxs / cnt, gys / cnt);
    let jx: [f32; TN] = std::array::from_fn(|k| gx[k] - w(k) * mgx - n[k] * ngx);
    let jy: [f32; TN] = std::array::from_fn(|k| gy[k] - w(k) * mgy - n[k] * ngy);
    let r: [f32; TN] = std::array::from_fn(|k| n[k] - tv[k]);
    let t0: [f32; TN] = std::array::from_fn(|k| jx[k] * jx[k]);
    let t1: [f32; TN] = std::array::from_fn(|k| jx[k] * jy[k]);
    let t2: [f32; TN] = std::array::from_fn(|k| jy[k] * jy[k]);
    let t3: [f32; TN] = std::array::from_fn(|k| jx[k] * r[k]);
    let t4: [f32; TN] = std::array::from_fn(|k| jy[k] * r[k]);
    Some((crate::simd::serial_sums([&t0, &t1, &t2, &t3, &t4]), nt))
}

#[allow(clippy::too_many_arguments)]
fn refine_with(
    frame: &Frame,
    map: &Affine,
    start: [f32; 2],
    t: &Template,
    iters: usize,
    fine: bool,
    rescore: bool,
    scratch: &mut Scratch,
) -> ([f32; 2], f32) {
    const S: usize = TSIDE + 2;
    let mut p = start;
    let mut score = f32::NEG_INFINITY;
    for it in 0..=iters {
        let patch = &mut scratch.patch[..S * S];
        if fine {
            sample_patch_fine(frame, map, p, S, patch);
        } else {
            sample_patch(frame, map, p, S, patch);
        }
        // Weights: all 1 (the compiler drops the multiplications by the
        // constant: `1·x` is `x` exactly).
        let step = gauss_newton(patch, &t.v, |_| 1.0, TN as f32, it < iters);
        let Some(([h11, h12, h22, b1, b2], nt)) = step else { break };
        score = nt;
        if it == iters {
            break;
        }
        let det = h11 * h22 - h12 * h12;
        if det.abs() < 1e-12 {
            break;
        }
        let dx = (-(h22 * b1 - h12 * b2) / det).clamp(-1.0, 1.0);
        let dy = (-(h11 * b2 - h12 * b1) / det).clamp(-1.0, 1.0);
        p = [p[0] + dx, p[1] + dy];
        if (!rescore && it + 1 == iters) || (dx.abs() < 2e-3 && dy.abs() < 2e-3) {
            // Converged: a step this small leaves the score as computed.
            break;
        }
    }
    (p, score)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn textured(w: usize, h: usize) -> Frame {
        let data = (0..w * h)
            .map(|k| {
                let (x, y) = ((k % w) as f32, (k / w) as f32);
                128.0 + 60.0 * (x * 0.31).sin() * (y * 0.17).cos() + 30.0 * ((x + 2.0 * y) * 0.11).sin()
            })
            .collect();
        Frame::new(w, h, data).unwrap()
    }

    #[test]
    fn finds_integer_offset_with_score_one() {
        let f = textured(80, 80);
        let t = Template::cut(&f, &Affine::IDENTITY, [40.0, 40.0], true);
        let mut s = Scratch::default();
        let n = search(&f, &Affine::IDENTITY, [37.0, 42.0], 5, &t, &mut s);
        let (dx, dy, sc) = best(&s.scores, n);
        assert_eq!((dx, dy), (3, -2));
        assert!((sc - 1.0).abs() < 1e-4, "{sc}");
    }

    /// The dispatching [`dot_products`] and [`normalise`] (AVX where the
    /// CPU has it) give exactly the portable code's scores.
    #[test]
    fn the_avx_search_is_the_portable_search_bit_for_bit() {
        let f = textured(80, 80);
        let t = Template::cut(&f, &Affine::IDENTITY, [40.3, 39.6], true);
        let rot = Affine { a: 0.99, b: -0.12, c: 0.12, d: 0.99, tx: 5.1, ty: -4.7 };
        for (rx, ry) in [(3, 3), (6, 6), (6, 15), (0, 2)] {
            let (sx, sy) = (2 * rx + TSIDE, 2 * ry + TSIDE);
            let (nx, ny) = (2 * rx + 1, 2 * ry + 1);
            let nxp = nx.div_ceil(LANES) * LANES;
            let sxp = nxp + TSIDE - 1;
            let mut patch = vec![0f32; sxp * sy];
            sample_rect(&f, &rot, [40.0, 40.0], sxp, sy, &mut patch);
            let mut s = Scratch::default();
            // The patch in a buffer the size of the search's, as there.
            let mut room = vec![0f32; (MAX_SIDE + LANES) * (MAX_SIDE + 4)];
            room[..patch.len()].copy_from_slice(&patch);
            for zero_mean in [true, false] {
                let mut got = vec![0f32; nx * ny];
                dot_products(&patch, sxp, (nx, ny, nxp), &t.v, &mut got);
                let w = Windows { patch: &room, sxp, size: (sx, sy), n: (nx, ny), zero_mean };
                normalise(w, (&mut s.sum, &mut s.sq), &mut got);
                let mut want = vec![0f32; nx * ny];
                dot_products_any(&patch, sxp, (nx, ny, nxp), &t.v, &mut want);
                normalise_any(w, (&mut s.sum, &mut s.sq), &mut want);
                assert_eq!(
                    got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    want.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "radius {rx}×{ry}, zero mean {zero_mean}"
                );
                assert!(got.iter().any(|&v| v > if zero_mean { 0.5 } else { 0.05 }), "not all zero");
            }
        }
    }

    /// [`integral`] (AVX where the CPU has it) gives exactly the portable
    /// code's integral images, for patch sizes on and off the blocks of 4.
    #[test]
    fn the_avx_integral_is_the_portable_integral_bit_for_bit() {
        let f = textured(80, 80);
        let rot = Affine { a: 0.99, b: -0.12, c: 0.12, d: 0.99, tx: 5.1, ty: -4.7 };
        for (sx, sy) in [(17, 17), (23, 23), (23, 41), (11, 15), (12, 16), (1, 1), (59, 59)] {
            let sxp = sx + 7;
            let mut patch = vec![f32::NAN; (MAX_SIDE + LANES) * (MAX_SIDE + 4)];
            sample_rect(&f, &rot, [40.0, 40.0], sxp, sy, &mut patch[..sxp * sy]);
            let (mut s, mut t) = (Scratch::default(), Scratch::default());
            integral(&patch, sxp, (sx, sy), (&mut s.sum, &mut s.sq));
            integral_any(&patch, sxp, (sx, sy), (&mut t.sum, &mut t.sq));
            let iw = integral_width(sx);
            for y in 0..=sy {
                for x in 0..=sx {
                    let k = y * iw + x;
                    assert_eq!(s.sum[k].to_bits(), t.sum[k].to_bits(), "{sx}×{sy}: sum at ({x}, {y})");
                    assert_eq!(s.sq[k].to_bits(), t.sq[k].to_bits(), "{sx}×{sy}: squares at ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn parabola_vertex() {
        assert_eq!(parabola(1.0, 2.0, 1.0), 0.0);
        assert!((parabola(0.0, 1.0, 1.0) - 0.5).abs() < 1e-6);
    }
}
