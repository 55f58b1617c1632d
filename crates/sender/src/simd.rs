//! Small fixed-width vector kernels for the tracker's hot loops.
//!
//! The compiler does not vectorise the interpolation loops on its own (the
//! 4×4 neighbourhood's bounds checks, the bilinear row's scattered loads),
//! and sampling was the larger part of the tracker's time. Each kernel here
//! has a safe signature and a vector version on x86-64 — SSE, part of that
//! target, or AVX2 checked at run time — with the scalar code as the
//! fallback, and computes exactly the scalar formula lane by lane (no fused
//! multiply-add, no reordered sums): results are bit-identical, which the
//! tests check.

/// One output row of a 2×2 box filter: `out[i] = 0.25 · ((r0[2i] +
/// r0[2i+1]) + (r1[2i] + r1[2i+1]))`, [`crate::input::Frame::half_into`]'s
/// formula, four outputs at a time with SSE (x86-64's baseline). Reads
/// `2 · out.len()` values of each row.
pub fn half_row(r0: &[f32], r1: &[f32], out: &mut [f32]) {
    let n = out.len();
    assert!(r0.len() >= 2 * n && r1.len() >= 2 * n, "half_row: rows shorter than twice the output");
    let mut i = 0;
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is present; the lengths are asserted above.
            i = unsafe { half_row_avx2(r0, r1, out) };
        }
        // SAFETY: lanes 2i .. 2i + 8 of both rows and i .. i + 4 of `out`
        // are within the lengths asserted above while i + 4 ≤ n.
        unsafe {
            let q = _mm_set1_ps(0.25);
            while i + 4 <= n {
                let pair = |r: &[f32]| {
                    let (lo, hi) =
                        (_mm_loadu_ps(r.as_ptr().add(2 * i)), _mm_loadu_ps(r.as_ptr().add(2 * i + 4)));
                    // Even lanes plus odd lanes: r[2i] + r[2i+1], in that order.
                    _mm_add_ps(_mm_shuffle_ps(lo, hi, 0b10_00_10_00), _mm_shuffle_ps(lo, hi, 0b11_01_11_01))
                };
                let v = _mm_mul_ps(q, _mm_add_ps(pair(r0), pair(r1)));
                _mm_storeu_ps(out.as_mut_ptr().add(i), v);
                i += 4;
            }
        }
    }
    for j in i..n {
        out[j] = 0.25 * ((r0[2 * j] + r0[2 * j + 1]) + (r1[2 * j] + r1[2 * j + 1]));
    }
}

/// [`half_row`]'s formula eight outputs at a time; returns how many it wrote.
/// Callers ensure `r0` and `r1` hold at least `2 · out.len()` values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn half_row_avx2(r0: &[f32], r1: &[f32], out: &mut [f32]) -> usize {
    use std::arch::x86_64::*;
    let (n, mut i) = (out.len(), 0);
    let q = _mm256_set1_ps(0.25);
    // Within each 128-bit half, shuffling 16 inputs (a = 0..8, b = 8..16)
    // gives the pairs of outputs 0, 1, 4, 5 | 2, 3, 6, 7; the 64-bit
    // permute puts them in order. Lane by lane the arithmetic is the
    // scalar formula's.
    let pair = |r: &[f32], i: usize| {
        // SAFETY: 2i + 16 ≤ 2n ≤ r.len() while i + 8 ≤ n.
        let (a, b) =
            unsafe { (_mm256_loadu_ps(r.as_ptr().add(2 * i)), _mm256_loadu_ps(r.as_ptr().add(2 * i + 8))) };
        _mm256_add_ps(_mm256_shuffle_ps(a, b, 0b10_00_10_00), _mm256_shuffle_ps(a, b, 0b11_01_11_01))
    };
    while i + 8 <= n {
        let v = _mm256_mul_ps(q, _mm256_add_ps(pair(r0, i), pair(r1, i)));
        let v = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(v), 0b11_01_10_00));
        // SAFETY: i + 8 ≤ n = out.len().
        unsafe { _mm256_storeu_ps(out.as_mut_ptr().add(i), v) };
        i += 8;
    }
    i
}

/// One sample of a 4×4 separable kernel: the vertical pass
/// `col = Σ_r wy[r] · block[r·stride .. r·stride + 4]` (rows added in order
/// r = 0..3 starting from zero), then `(col₀wx₀ + col₁wx₁) + (col₂wx₂ +
/// col₃wx₃)`. `None` when the 4×4 block runs past `block`'s end.
#[inline(always)]
pub fn sample4x4(block: &[f32], stride: usize, wx: &[f32; 4], wy: &[f32; 4]) -> Option<f32> {
    let end = stride.checked_mul(3)?.checked_add(4)?;
    if end > block.len() {
        return None;
    }
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        // SAFETY: rows r·stride .. r·stride + 4 for r ≤ 3 end at `end`,
        // checked to be within `block` above; unaligned loads.
        unsafe {
            let p = block.as_ptr();
            let mut acc = _mm_setzero_ps();
            for (r, &w) in wy.iter().enumerate() {
                let row = _mm_loadu_ps(p.add(r * stride));
                acc = _mm_add_ps(acc, _mm_mul_ps(_mm_set1_ps(w), row));
            }
            // Products with wx, then pairwise sums: lanes [m0+m1, m1+m0,
            // m2+m3, m3+m2], and lane 0 + lane 2 (addition commutes
            // exactly, so this is the scalar order).
            let m = _mm_mul_ps(acc, _mm_loadu_ps(wx.as_ptr()));
            let pairs = _mm_add_ps(m, _mm_shuffle_ps(m, m, 0b10_11_00_01));
            Some(_mm_cvtss_f32(pairs) + _mm_cvtss_f32(_mm_movehl_ps(pairs, pairs)))
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        Some(sample4x4_scalar(block, stride, wx, wy))
    }
}

/// The portable [`sample4x4`] (and the reference its SSE version is tested against).
#[inline(always)]
pub fn sample4x4_scalar(block: &[f32], stride: usize, wx: &[f32; 4], wy: &[f32; 4]) -> f32 {
    let mut col = [0f32; 4];
    for (r, &w) in wy.iter().enumerate() {
        for (c, v) in col.iter_mut().enumerate() {
            *v += w * block[r * stride + c];
        }
    }
    (col[0] * wx[0] + col[1] * wx[1]) + (col[2] * wx[2] + col[3] * wx[3])
}

/// Bilinear samples along a row in 16.16 fixed point — start `(x, y)`,
/// step `(ax, ay)` — into `out`, eight at a time with AVX2 gathers where
/// the CPU has them; returns how many it wrote (a multiple of 8; the caller
/// does the rest, and everything on other CPUs). Every sample position must
/// lie inside `d` (width `w`) with its right and lower neighbours.
pub fn bilinear_row(d: &[f32], w: usize, start: (i64, i64), step: (i64, i64), out: &mut [f32]) -> usize {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        let n = out.len() / 8 * 8;
        // Positions in i32 and every gathered index below 2³¹, checked
        // before any gather: the first and last sample bound the row.
        let last = (start.0 + (n as i64) * step.0, start.1 + (n as i64) * step.1);
        let fits = |v: i64| (0..i32::MAX as i64).contains(&v);
        let max_k = ((start.1.max(last.1) >> 16) + 1) * w as i64 + (start.0.max(last.0) >> 16) + 1;
        if n == 0
            || !fits(start.0)
            || !fits(start.1)
            || !fits(last.0)
            || !fits(last.1)
            || max_k >= d.len() as i64
        {
            return 0;
        }
        // SAFETY: AVX2 is present (checked above); every index the
        // gathers read is below d.len() (max_k, checked above).
        unsafe { bilinear_row_avx2(d, w, start, step, &mut out[..n]) };
        return n;
    }
    0
}

/// [`bilinear_row`]'s AVX2 loop. Safety: the CPU has AVX2, and for every
/// sample position (x, y) of the row, `(y/2¹⁶ + 1)·w + x/2¹⁶ + 1 < d.len()`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn bilinear_row_avx2(d: &[f32], w: usize, start: (i64, i64), step: (i64, i64), out: &mut [f32]) {
    use std::arch::x86_64::*;
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let (sx, sy) = (_mm256_set1_epi32(step.0 as i32), _mm256_set1_epi32(step.1 as i32));
    let mut xs = _mm256_add_epi32(_mm256_set1_epi32(start.0 as i32), _mm256_mullo_epi32(lanes, sx));
    let mut ys = _mm256_add_epi32(_mm256_set1_epi32(start.1 as i32), _mm256_mullo_epi32(lanes, sy));
    let (sx8, sy8) = (_mm256_slli_epi32(sx, 3), _mm256_slli_epi32(sy, 3));
    let (frac, one) = (_mm256_set1_epi32(0xffff), _mm256_set1_ps(1.0 / 65536.0));
    let wv = _mm256_set1_epi32(w as i32);
    let p = d.as_ptr();
    for chunk in out.chunks_exact_mut(8) {
        let k =
            _mm256_add_epi32(_mm256_mullo_epi32(_mm256_srli_epi32(ys, 16), wv), _mm256_srli_epi32(xs, 16));
        let fx = _mm256_mul_ps(_mm256_cvtepi32_ps(_mm256_and_si256(xs, frac)), one);
        let fy = _mm256_mul_ps(_mm256_cvtepi32_ps(_mm256_and_si256(ys, frac)), one);
        // SAFETY: the indices k, k + 1, k + w, k + w + 1 are in bounds by
        // this function's contract.
        let v = unsafe { blend8(p, k, wv, (fx, fy)) };
        // SAFETY: `chunk` has exactly 8 floats.
        unsafe { _mm256_storeu_ps(chunk.as_mut_ptr(), v) };
        xs = _mm256_add_epi32(xs, sx8);
        ys = _mm256_add_epi32(ys, sy8);
    }
}

/// Eight bilinear samples: the pixels at `k`, `k + 1`, `k + w`, `k + w + 1`
/// (`wv` = w in every lane) blended by the fractions `(fx, fy)` — top, then
/// bottom, then between them, as the scalar formula. Safety: the CPU has
/// AVX2, and every `k + w + 1` lane indexes inside the buffer at `p`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn blend8(
    p: *const f32,
    k: std::arch::x86_64::__m256i,
    wv: std::arch::x86_64::__m256i,
    (fx, fy): (std::arch::x86_64::__m256, std::arch::x86_64::__m256),
) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    // SAFETY: the four corners' indices are in bounds by this function's contract.
    let (p00, p01, p10, p11) = unsafe {
        let right = _mm256_add_epi32(k, _mm256_set1_epi32(1));
        (
            _mm256_i32gather_ps::<4>(p, k),
            _mm256_i32gather_ps::<4>(p, right),
            _mm256_i32gather_ps::<4>(p, _mm256_add_epi32(k, wv)),
            _mm256_i32gather_ps::<4>(p, _mm256_add_epi32(right, wv)),
        )
    };
    let top = _mm256_add_ps(p00, _mm256_mul_ps(fx, _mm256_sub_ps(p01, p00)));
    let bot = _mm256_add_ps(p10, _mm256_mul_ps(fx, _mm256_sub_ps(p11, p10)));
    _mm256_add_ps(top, _mm256_mul_ps(fy, _mm256_sub_ps(bot, top)))
}

/// Bilinear samples at scattered points `(cx + ox[i], cy + oy[i])` of a
/// `w`×`h` image `d`, as [`crate::input::Frame::bilinear`] computes them
/// inside the image (floor, fractions, then top, bottom and their blend),
/// eight at a time with AVX2 gathers; stops at the first eight with a
/// point whose 2×2 neighbourhood is not inside and returns how many it
/// wrote (a multiple of 8: the caller samples the rest, and everything on
/// other CPUs). The wide look's grid ([`crate::wide`]) goes through the
/// head map, so its points are not a row this could step along.
pub fn bilinear_points(
    d: &[f32],
    (w, h): (usize, usize),
    c: [f32; 2],
    ox: &[f32],
    oy: &[f32],
    out: &mut [f32],
) -> usize {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        let n = out.len().min(ox.len()).min(oy.len()) / 8 * 8;
        // Every index below w·h ≤ d.len(), and w·h in i32.
        if n == 0 || w < 2 || h < 2 || d.len() < w * h || w * h > i32::MAX as usize {
            return 0;
        }
        // SAFETY: AVX2 is present (checked above); the kernel gathers only
        // from lanes it has checked inside the image, whose indices are
        // below w·h ≤ d.len().
        return unsafe { bilinear_points_avx2(d, (w, h), c, &ox[..n], &oy[..n], &mut out[..n]) };
    }
    0
}

/// [`bilinear_points`]' AVX2 loop. Safety: the CPU has AVX2, `d.len() ≥ w·h`,
/// `w·h < 2³¹`, and the three slices are as long, a multiple of 8.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn bilinear_points_avx2(
    d: &[f32],
    (w, h): (usize, usize),
    c: [f32; 2],
    ox: &[f32],
    oy: &[f32],
    out: &mut [f32],
) -> usize {
    use std::arch::x86_64::*;
    let (cx, cy) = (_mm256_set1_ps(c[0]), _mm256_set1_ps(c[1]));
    let zero = _mm256_setzero_ps();
    // x0 + 1 < w ⇔ x0 < w − 1 (integers, exact in f32 below 2²⁴).
    let (xmax, ymax) = (_mm256_set1_ps((w - 1) as f32), _mm256_set1_ps((h - 1) as f32));
    let wv = _mm256_set1_epi32(w as i32);
    let p = d.as_ptr();
    let mut done = 0;
    for ((xo, yo), dst) in ox.chunks_exact(8).zip(oy.chunks_exact(8)).zip(out.chunks_exact_mut(8)) {
        // SAFETY: each chunk has exactly 8 floats.
        let (x, y) = unsafe {
            (_mm256_add_ps(cx, _mm256_loadu_ps(xo.as_ptr())), _mm256_add_ps(cy, _mm256_loadu_ps(yo.as_ptr())))
        };
        let (x0, y0) = (_mm256_floor_ps(x), _mm256_floor_ps(y));
        // Ordered compares: a NaN lane is outside (the scalar path's).
        let ok = _mm256_and_ps(
            _mm256_and_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(x0, zero), _mm256_cmp_ps::<_CMP_GE_OQ>(y0, zero)),
            _mm256_and_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(x0, xmax), _mm256_cmp_ps::<_CMP_LT_OQ>(y0, ymax)),
        );
        if _mm256_movemask_ps(ok) != 0xff {
            break;
        }
        let (fx, fy) = (_mm256_sub_ps(x, x0), _mm256_sub_ps(y, y0));
        let k = _mm256_add_epi32(_mm256_mullo_epi32(_mm256_cvttps_epi32(y0), wv), _mm256_cvttps_epi32(x0));
        // SAFETY: every lane is inside (checked above), so k + w + 1 < w·h.
        let v = unsafe { blend8(p, k, wv, (fx, fy)) };
        // SAFETY: `dst` has exactly 8 floats.
        unsafe { _mm256_storeu_ps(dst.as_mut_ptr(), v) };
        done += 8;
    }
    done
}

/// Whether every 4×4 block of `count` samples along a 16.16 row — start
/// `start`, step `step`, block `((y/2¹⁶ − 1)·w + x/2¹⁶ − 1 ..)` as in
/// [`lanczos_rows`] — lies inside `len` floats, with positions and indices
/// in `i32`. The positions are linear, so the row's ends bound them all.
fn lanczos_fits(len: usize, w: usize, start: (i64, i64), step: (i64, i64), count: usize) -> bool {
    if count == 0 {
        return false;
    }
    let last = (start.0 + (count as i64 - 1) * step.0, start.1 + (count as i64 - 1) * step.1);
    let fits = |v: i64| (1 << 16..i32::MAX as i64).contains(&v);
    if ![start.0, start.1, last.0, last.1].into_iter().all(fits) {
        return false;
    }
    // The block's last float: row y/2¹⁶ + 2, column x/2¹⁶ + 2.
    let max_k = ((start.1.max(last.1) >> 16) + 2) * w as i64 + (start.0.max(last.0) >> 16) + 2;
    max_k < (len as i64).min(i32::MAX as i64)
}

/// Samples of the 4×4 tabulated kernel on rows of a patch in 16.16 fixed
/// point — row `j` starts at `starts[j]` and steps by `step`, `out.len() /
/// starts.len()` samples a row, row after row in `out` — with AVX where the
/// CPU has it: each sample at `(x, y)` is [`sample4x4_scalar`] of the block
/// whose top-left float is `(y/2¹⁶ − 1)·w + x/2¹⁶ − 1`, with weights
/// `table[(x mod 2¹⁶) / 2⁶]` across and the same of `y` down, bit for bit.
/// Two samples share a register (one per half) and eight are finished
/// together, across row ends, so the vertical pass runs at twice and the
/// horizontal sums at four times the scalar width. Returns false, having
/// written nothing, on other CPUs, when `out` is not whole rows, or when a
/// block is not inside `d`, or for more than [`LANCZOS_MAX`] samples (the
/// caller samples then). `table` needs 1024 entries.
pub fn lanczos_rows(
    d: &[f32],
    w: usize,
    table: &[[f32; 4]],
    starts: &[(i64, i64)],
    step: (i64, i64),
    out: &mut [f32],
) -> bool {
    #[cfg(target_arch = "x86_64")]
    if table.len() >= 1024
        && !starts.is_empty()
        && out.len().is_multiple_of(starts.len())
        && out.len() <= LANCZOS_MAX
        && starts.iter().all(|&s| lanczos_fits(d.len(), w, s, step, out.len() / starts.len()))
        && std::arch::is_x86_feature_detected!("avx")
    {
        // SAFETY: AVX is present (checked above); every block read lies
        // inside `d` (`lanczos_fits`, row by row), and every table index
        // is below 1024.
        unsafe { lanczos_rows_avx(d, w, table, starts, step, out) };
        return true;
    }
    false
}

/// Most samples [`lanczos_rows`] takes in one call (its index tables live
/// on the stack): the tracker's patches are 13 × 13 at most.
pub const LANCZOS_MAX: usize = 256;

/// Where one sample of [`lanczos_rows`] reads: its block's first float and
/// the first floats of its rows of the table across and down.
#[derive(Clone, Copy)]
struct Taps {
    block: u32,
    wx: u32,
    wy: u32,
}

/// The horizontal products `col[c]·wx[c]` of two samples, `a` in the low
/// half and `b` in the high, before they are summed ([`lanczos_rows`]).
/// Safety: the CPU has AVX, and both samples' blocks (rows `w` apart) and
/// table rows are inside the buffers at `p` and `t`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn lanczos_pair(
    p: *const f32,
    t: *const f32,
    w: usize,
    a: Taps,
    b: Taps,
) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    // SAFETY: in bounds by this function's contract.
    unsafe {
        let two = |pa: *const f32, pb: *const f32| {
            _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(_mm_loadu_ps(pa)), _mm_loadu_ps(pb))
        };
        let wy = two(t.add(a.wy as usize), t.add(b.wy as usize));
        let wx = two(t.add(a.wx as usize), t.add(b.wx as usize));
        let (pa, pb) = (p.add(a.block as usize), p.add(b.block as usize));
        // The vertical pass, rows added in order from zero.
        let mut acc = _mm256_setzero_ps();
        acc = _mm256_add_ps(acc, _mm256_mul_ps(_mm256_permute_ps::<0x00>(wy), two(pa, pb)));
        acc = _mm256_add_ps(acc, _mm256_mul_ps(_mm256_permute_ps::<0x55>(wy), two(pa.add(w), pb.add(w))));
        acc = _mm256_add_ps(
            acc,
            _mm256_mul_ps(_mm256_permute_ps::<0xaa>(wy), two(pa.add(2 * w), pb.add(2 * w))),
        );
        acc = _mm256_add_ps(
            acc,
            _mm256_mul_ps(_mm256_permute_ps::<0xff>(wy), two(pa.add(3 * w), pb.add(3 * w))),
        );
        _mm256_mul_ps(acc, wx)
    }
}

/// [`lanczos_rows`]'s AVX loop. Safety: the CPU has AVX, `table` has 1024
/// entries, `out` is whole rows of `starts` and at most [`LANCZOS_MAX`]
/// long, and every row passes [`lanczos_fits`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn lanczos_rows_avx(
    d: &[f32],
    w: usize,
    table: &[[f32; 4]],
    starts: &[(i64, i64)],
    step: (i64, i64),
    out: &mut [f32],
) {
    use std::arch::x86_64::*;
    let (p, t) = (d.as_ptr(), table.as_ptr().cast::<f32>());
    let side = out.len() / starts.len();
    // Every sample's reads first, row after row, four at a time in 32-bit
    // lanes (a row's last four may run past its end: the next row, or
    // nothing, takes those slots); then the samples eight at a time
    // regardless of where rows end.
    // Not zeroed (that would cost more than filling them): every slot read
    // below is written first.
    const M: usize = LANCZOS_MAX + 4;
    let mut slots = std::mem::MaybeUninit::<[u32; 3 * M]>::uninit();
    let (block, tx, ty) = {
        let s = slots.as_mut_ptr().cast::<u32>();
        // SAFETY: three disjoint runs of M inside `slots`.
        unsafe { (s, s.add(M), s.add(2 * M)) }
    };
    let (sx, sy) = (_mm_set1_epi32(step.0 as i32), _mm_set1_epi32(step.1 as i32));
    let lanes = _mm_setr_epi32(0, 1, 2, 3);
    let (sx4, sy4) = (_mm_slli_epi32(sx, 2), _mm_slli_epi32(sy, 2));
    let (wv, one, rows) = (_mm_set1_epi32(w as i32), _mm_set1_epi32(1), _mm_set1_epi32(0xffc));
    for (j, &(x, y)) in starts.iter().enumerate() {
        // Inside the image and below 2³¹ by `lanczos_fits` (the overhang
        // wraps harmlessly: its slots are overwritten or never read).
        let mut xs = _mm_add_epi32(_mm_set1_epi32(x as i32), _mm_mullo_epi32(lanes, sx));
        let mut ys = _mm_add_epi32(_mm_set1_epi32(y as i32), _mm_mullo_epi32(lanes, sy));
        let mut k = j * side;
        while k < (j + 1) * side {
            let b = _mm_add_epi32(
                _mm_mullo_epi32(_mm_sub_epi32(_mm_srai_epi32::<16>(ys), one), wv),
                _mm_sub_epi32(_mm_srai_epi32::<16>(xs), one),
            );
            // Table row × 4: fraction bits 6–15 to bits 2–11.
            let (rx, ry) =
                (_mm_and_si128(_mm_srli_epi32::<4>(xs), rows), _mm_and_si128(_mm_srli_epi32::<4>(ys), rows));
            // SAFETY: k + 4 ≤ side · rows + 3 < M.
            unsafe {
                _mm_storeu_si128(block.add(k).cast(), b);
                _mm_storeu_si128(tx.add(k).cast(), rx);
                _mm_storeu_si128(ty.add(k).cast(), ry);
            }
            xs = _mm_add_epi32(xs, sx4);
            ys = _mm_add_epi32(ys, sy4);
            k += 4;
        }
    }
    // SAFETY: k < out.len(): written above.
    let taps = |k: usize| unsafe { Taps { block: *block.add(k), wx: *tx.add(k), wy: *ty.add(k) } };
    let done = out.len() / 8 * 8;
    let mut chunks = out.chunks_exact_mut(8);
    for (c, chunk) in (&mut chunks).enumerate() {
        let q: [Taps; 8] = std::array::from_fn(|i| taps(8 * c + i));
        // Pairs (0, 4), (1, 5), (2, 6), (3, 7): two horizontal adds give
        // each sample's `(m₀ + m₁) + (m₂ + m₃)`, the scalar order, in place.
        // SAFETY: in bounds by this function's contract.
        unsafe {
            let m0 = lanczos_pair(p, t, w, q[0], q[4]);
            let m1 = lanczos_pair(p, t, w, q[1], q[5]);
            let m2 = lanczos_pair(p, t, w, q[2], q[6]);
            let m3 = lanczos_pair(p, t, w, q[3], q[7]);
            let v = _mm256_hadd_ps(_mm256_hadd_ps(m0, m1), _mm256_hadd_ps(m2, m3));
            _mm256_storeu_ps(chunk.as_mut_ptr(), v);
        }
    }
    for (k, v) in chunks.into_remainder().iter_mut().enumerate() {
        let a = taps(done + k);
        // SAFETY: in bounds by this function's contract.
        unsafe {
            let m = lanczos_pair(p, t, w, a, a);
            let h = _mm256_hadd_ps(m, m);
            *v = _mm256_cvtss_f32(_mm256_hadd_ps(h, h));
        }
    }
}

/// The sums `Σₖ cols[c][k]`, each a serial chain in order k = 0, 1, … from
/// zero — exactly `cols[c].iter().fold(0.0, |s, v| s + v)` — for up to 8
/// columns of equal length, with AVX where the CPU has it: lane `c` of one
/// register carries chain `c`, and an 8 × 8 transpose puts term `k` of
/// every column in lanes, so each step of all the chains is one vector add
/// (the chains are latency-bound, one add at a time, in scalar code).
pub fn serial_sums<const C: usize>(cols: [&[f32]; C]) -> [f32; C] {
    let n = cols.first().map_or(0, |c| c.len());
    let mut acc = [0f32; C];
    let mut k = 0;
    #[cfg(target_arch = "x86_64")]
    if C <= 8 && cols.iter().all(|c| c.len() == n) && std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: AVX is present (checked above); every column has `n` floats.
        k = unsafe { serial_sums_avx(&cols, n, &mut acc) };
    }
    for (a, c) in acc.iter_mut().zip(&cols) {
        for &v in &c[k..] {
            *a += v;
        }
    }
    acc
}

/// [`serial_sums`]'s AVX loop over the whole blocks of 8 terms; leaves the
/// partial sums in `acc` and returns how many terms it took. Safety: the
/// CPU has AVX, `C ≤ 8`, and every column has at least `n` floats.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn serial_sums_avx<const C: usize>(cols: &[&[f32]; C], n: usize, acc: &mut [f32; C]) -> usize {
    use std::arch::x86_64::*;
    let mut sum = _mm256_setzero_ps();
    let mut k = 0;
    while k + 8 <= n {
        // SAFETY: k + 8 ≤ n floats in every column.
        let r: [__m256; 8] = std::array::from_fn(|c| {
            if c < C { unsafe { _mm256_loadu_ps(cols[c].as_ptr().add(k)) } } else { _mm256_setzero_ps() }
        });
        // The transpose: column j of the result holds term k + j of every chain.
        let t = [
            _mm256_unpacklo_ps(r[0], r[1]),
            _mm256_unpackhi_ps(r[0], r[1]),
            _mm256_unpacklo_ps(r[2], r[3]),
            _mm256_unpackhi_ps(r[2], r[3]),
            _mm256_unpacklo_ps(r[4], r[5]),
            _mm256_unpackhi_ps(r[4], r[5]),
            _mm256_unpacklo_ps(r[6], r[7]),
            _mm256_unpackhi_ps(r[6], r[7]),
        ];
        let u = [
            _mm256_shuffle_ps::<0x44>(t[0], t[2]),
            _mm256_shuffle_ps::<0xee>(t[0], t[2]),
            _mm256_shuffle_ps::<0x44>(t[1], t[3]),
            _mm256_shuffle_ps::<0xee>(t[1], t[3]),
            _mm256_shuffle_ps::<0x44>(t[4], t[6]),
            _mm256_shuffle_ps::<0xee>(t[4], t[6]),
            _mm256_shuffle_ps::<0x44>(t[5], t[7]),
            _mm256_shuffle_ps::<0xee>(t[5], t[7]),
        ];
        // Terms k .. k + 3 from the low halves, k + 4 .. k + 7 from the high.
        for i in 0..4 {
            sum = _mm256_add_ps(sum, _mm256_permute2f128_ps::<0x20>(u[i], u[i + 4]));
        }
        for i in 0..4 {
            sum = _mm256_add_ps(sum, _mm256_permute2f128_ps::<0x31>(u[i], u[i + 4]));
        }
        k += 8;
    }
    let mut lanes = [0f32; 8];
    // SAFETY: `lanes` has 8 floats.
    unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), sum) };
    acc.copy_from_slice(&lanes[..C]);
    k
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample4x4_is_the_scalar_sum_bit_for_bit() {
        // Awkward values: mixed signs and magnitudes, so any reordering of
        // the additions would show in the low bits.
        let block: Vec<f32> =
            (0..64).map(|k| ((k * 37 % 23) as f32 - 11.3) * 1.7f32.powi(k % 9 - 4)).collect();
        for stride in [4, 5, 7, 12] {
            let ws = [[-0.05, 0.61, 0.52, -0.08], [0.0, 1.0, 0.0, 0.0], [1e-3, -2.5, 3.75, 0.33]];
            for wy in ws {
                for wx in ws {
                    let got = sample4x4(&block, stride, &wx, &wy).expect("inside");
                    let want = sample4x4_scalar(&block, stride, &wx, &wy);
                    assert_eq!(got.to_bits(), want.to_bits(), "stride {stride} {wx:?} {wy:?}");
                }
            }
        }
    }

    /// The scalar bilinear sample [`bilinear_row`] must reproduce.
    fn bilinear_at(d: &[f32], w: usize, x: i64, y: i64) -> f32 {
        let k = (y >> 16) as usize * w + (x >> 16) as usize;
        let (fx, fy) = ((x & 0xffff) as f32 * (1.0 / 65536.0), (y & 0xffff) as f32 * (1.0 / 65536.0));
        let top = d[k] + fx * (d[k + 1] - d[k]);
        let bot = d[k + w] + fx * (d[k + w + 1] - d[k + w]);
        top + fy * (bot - top)
    }

    #[test]
    fn bilinear_points_are_the_frames_bilinear_bit_for_bit() {
        let (w, h) = (64usize, 48usize);
        let d: Vec<f32> =
            (0..w * h).map(|k| ((k * 61 % 251) as f32) * 1.003 + ((k % 7) as f32) * 0.37).collect();
        let frame = crate::input::Frame::new(w, h, d.clone()).expect("frame");
        // A rotated, scaled grid with negative offsets and exact integers.
        let n = 45;
        let ox: Vec<f32> = (0..n).map(|i| (i % 9) as f32 * 2.3 - 9.0 + 0.01 * i as f32).collect();
        let oy: Vec<f32> = (0..n).map(|i| (i / 9) as f32 * 1.7 - 4.0 - 0.4 * (i % 9) as f32).collect();
        for c in [[30.25, 20.5], [10.0, 8.0], [31.0 + 1e-6, 24.999]] {
            let mut out = vec![f32::NAN; n];
            let done = bilinear_points(&d, (w, h), c, &ox, &oy, &mut out);
            assert_eq!(done % 8, 0);
            for i in 0..done {
                let want = frame.bilinear(c[0] + ox[i], c[1] + oy[i]);
                assert_eq!(out[i].to_bits(), want.to_bits(), "centre {c:?}, point {i}");
            }
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                assert_eq!(done, n / 8 * 8, "the vector path ran at {c:?}");
            }
        }
        // Points past the left or bottom edge: the vector path stops at
        // the first eight holding one, for the caller's clamped samples.
        let mut out = vec![0f32; n];
        assert_eq!(bilinear_points(&d, (w, h), [2.0, 20.0], &ox, &oy, &mut out), 0);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // Grid row 4 (points 36..) lies below the last row from y 45.5.
            assert_eq!(bilinear_points(&d, (w, h), [30.0, 45.5], &ox, &oy, &mut out), 32);
        }
        // A buffer shorter than the image: nothing read.
        assert_eq!(bilinear_points(&d[..w * h - 1], (w, h), [30.0, 20.0], &ox, &oy, &mut out), 0);
    }

    #[test]
    fn bilinear_row_is_the_scalar_formula_bit_for_bit() {
        let (w, h) = (64usize, 48usize);
        let d: Vec<f32> =
            (0..w * h).map(|k| ((k * 61 % 251) as f32) * 1.003 + ((k % 7) as f32) * 0.37).collect();
        // Rotated and scaled rows, stepping both ways, with row lengths
        // that leave a remainder for the caller.
        let rows = [
            ((10.3, 5.7), (0.98, 0.17), 37),
            ((50.9, 30.2), (-1.02, 0.05), 40),
            ((3.0, 40.5), (0.7, -0.71), 16),
            ((20.25, 20.75), (1.0, 0.0), 9),
        ];
        for ((x0, y0), (ax, ay), n) in rows {
            let fix = |v: f64| (v * 65536.0) as i64;
            let (start, step) = ((fix(x0), fix(y0)), (fix(ax), fix(ay)));
            let mut out = vec![f32::NAN; n];
            let done = bilinear_row(&d, w, start, step, &mut out);
            assert_eq!(done % 8, 0);
            for (i, &v) in out[..done].iter().enumerate() {
                let want = bilinear_at(&d, w, start.0 + i as i64 * step.0, start.1 + i as i64 * step.1);
                assert_eq!(v.to_bits(), want.to_bits(), "row from ({x0}, {y0}), sample {i}");
            }
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                assert_eq!(done, n / 8 * 8, "the vector path ran");
            }
        }
        // A row whose lower neighbours run past the buffer: nothing done
        // (memory safety is this function's to keep; staying inside the
        // image is the caller's, `sample_rect`'s corner test).
        let mut out = [0f32; 16];
        assert_eq!(bilinear_row(&d, w, (10 << 16, 47 << 16), (1 << 16, 0), &mut out), 0);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            assert_eq!(bilinear_row(&d, w, (10 << 16, 46 << 16), (1 << 16, 0), &mut out), 16);
        }
    }

    #[test]
    fn lanczos_rows_is_the_scalar_sample_bit_for_bit() {
        let (w, h) = (64usize, 48usize);
        let d: Vec<f32> =
            (0..w * h).map(|k| ((k * 61 % 251) as f32) * 1.003 + ((k % 7) as f32) * 0.37).collect();
        // A table of awkward weights (mixed signs), 1025 rows as the warp's.
        let table: Vec<[f32; 4]> = (0..1025)
            .map(|k| {
                let t = k as f32 / 1024.0;
                [-0.07 * t - 1e-3, 1.0 - 0.9 * t, 0.95 * t + 0.013, -0.03 * (1.0 - t) * t]
            })
            .collect();
        let want_at = |x: i64, y: i64| {
            let (wx, wy) = (&table[((x & 0xffff) >> 6) as usize], &table[((y & 0xffff) >> 6) as usize]);
            let base = ((y >> 16) as usize - 1) * w + (x >> 16) as usize - 1;
            sample4x4_scalar(&d[base..], w, wx, wy)
        };
        // Rotated and scaled patches both ways, of sides that leave
        // remainders past the chunks of eight (the tracker's 11 and 13: one).
        let patches = [
            ((10.3, 5.7), (0.98, 0.17), 13),
            ((50.9, 30.2), (-1.02, 0.05), 11),
            ((3.0, 40.5), (0.7, -0.71), 4),
            ((20.25, 20.75), (1.0, 0.0), 9),
            ((25.6, 12.1), (0.93, -0.31), 6),
            ((40.5, 31.9), (1.0, 0.0), 13),
        ];
        for ((x0, y0), (ax, ay), n) in patches {
            let fix = |v: f64| (v * 65536.0) as i64;
            let step = (fix(ax), fix(ay));
            // Rows go down the patch's other axis, perpendicular to the row.
            let starts: Vec<(i64, i64)> =
                (0..n).map(|j| (fix(x0 - j as f64 * ay), fix(y0 + j as f64 * ax))).collect();
            let mut out = vec![f32::NAN; n * n];
            let done = lanczos_rows(&d, w, &table, &starts, step, &mut out);
            for (k, &v) in out.iter().enumerate() {
                let (s, i) = (starts[k / n], (k % n) as i64);
                let want = want_at(s.0 + i * step.0, s.1 + i * step.1);
                if done {
                    assert_eq!(v.to_bits(), want.to_bits(), "patch at ({x0}, {y0}), sample {k}");
                }
            }
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx") {
                assert!(done, "the vector path ran");
            }
        }
        // A patch whose last row's blocks run past the buffer: nothing done.
        let mut out = [0f32; 13 * 2];
        let starts = [((50 << 16) + 3000, (44 << 16) + 100), ((50 << 16) + 3000, (45 << 16) + 100)];
        assert!(!lanczos_rows(&d, w, &table, &starts, (1 << 16, 0), &mut out));
        assert!(!lanczos_rows(&d, w, &table, &starts, (1 << 16, 0), &mut out[..25]), "not whole rows");
    }

    #[test]
    fn serial_sums_are_the_scalar_chains_bit_for_bit() {
        // Mixed signs and magnitudes: any reassociation shows in the low bits.
        let col = |c: usize, n: usize| -> Vec<f32> {
            (0..n).map(|k| ((k * 37 + c * 11) % 23) as f32 * 1.7f32.powi((k % 9) as i32 - 4) - 7.3).collect()
        };
        for n in [0, 1, 7, 8, 9, 121, 128] {
            let cols: Vec<Vec<f32>> = (0..8).map(|c| col(c, n)).collect();
            let want = |c: usize| cols[c].iter().fold(0f32, |s, v| s + v).to_bits();
            let five = serial_sums::<5>(std::array::from_fn(|c| cols[c].as_slice()));
            let eight = serial_sums::<8>(std::array::from_fn(|c| cols[c].as_slice()));
            for c in 0..8 {
                assert_eq!(eight[c].to_bits(), want(c), "n {n} column {c} of 8");
                if c < 5 {
                    assert_eq!(five[c].to_bits(), want(c), "n {n} column {c} of 5");
                }
            }
        }
    }

    #[test]
    fn sample4x4_refuses_a_block_that_is_too_short() {
        let block = [1f32; 15];
        assert!(sample4x4(&block, 4, &[0.25; 4], &[0.25; 4]).is_none());
        assert_eq!(sample4x4(&block, 3, &[0.25; 4], &[0.25; 4]), Some(1.0));
    }
}
