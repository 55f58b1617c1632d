//! Small fixed-width vector kernels for the tracker's hot loops.
//!
//! The compiler does not vectorise the 4×4 interpolation neighbourhood on
//! its own (each row's bounds check stays in the loop), and that loop is a
//! fifth of the tracker's time. Each kernel here has a safe signature, an
//! SSE version on x86-64 (SSE2 is part of that target, so no run-time
//! detection is needed) and a portable one, and both add in the same order,
//! lane by lane, as the scalar code did: results are bit-identical, which a
//! test checks.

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

    #[test]
    fn sample4x4_refuses_a_block_that_is_too_short() {
        let block = [1f32; 15];
        assert!(sample4x4(&block, 4, &[0.25; 4], &[0.25; 4]).is_none());
        assert_eq!(sample4x4(&block, 3, &[0.25; 4], &[0.25; 4]), Some(1.0));
    }
}
