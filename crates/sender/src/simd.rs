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
    let (wv, w1) = (_mm256_set1_epi32(w as i32), _mm256_set1_epi32(w as i32 + 1));
    let p = d.as_ptr();
    for chunk in out.chunks_exact_mut(8) {
        let k =
            _mm256_add_epi32(_mm256_mullo_epi32(_mm256_srli_epi32(ys, 16), wv), _mm256_srli_epi32(xs, 16));
        let fx = _mm256_mul_ps(_mm256_cvtepi32_ps(_mm256_and_si256(xs, frac)), one);
        let fy = _mm256_mul_ps(_mm256_cvtepi32_ps(_mm256_and_si256(ys, frac)), one);
        // SAFETY: the indices k, k + 1, k + w, k + w + 1 are in bounds by
        // this function's contract.
        let (p00, p01, p10, p11) = unsafe {
            (
                _mm256_i32gather_ps::<4>(p, k),
                _mm256_i32gather_ps::<4>(p, _mm256_add_epi32(k, _mm256_set1_epi32(1))),
                _mm256_i32gather_ps::<4>(p, _mm256_add_epi32(k, wv)),
                _mm256_i32gather_ps::<4>(p, _mm256_add_epi32(k, w1)),
            )
        };
        let top = _mm256_add_ps(p00, _mm256_mul_ps(fx, _mm256_sub_ps(p01, p00)));
        let bot = _mm256_add_ps(p10, _mm256_mul_ps(fx, _mm256_sub_ps(p11, p10)));
        let v = _mm256_add_ps(top, _mm256_mul_ps(fy, _mm256_sub_ps(bot, top)));
        // SAFETY: `chunk` has exactly 8 floats.
        unsafe { _mm256_storeu_ps(chunk.as_mut_ptr(), v) };
        xs = _mm256_add_epi32(xs, sx8);
        ys = _mm256_add_epi32(ys, sy8);
    }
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
    fn sample4x4_refuses_a_block_that_is_too_short() {
        let block = [1f32; 15];
        assert!(sample4x4(&block, 4, &[0.25; 4], &[0.25; 4]).is_none());
        assert_eq!(sample4x4(&block, 3, &[0.25; 4], &[0.25; 4]), Some(1.0));
    }
}
