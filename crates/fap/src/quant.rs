//! Per-channel uniform quantiser (MPEG-4 style): level 0 for |x| ≤ step/2,
//! otherwise ⌊(|x| + step/2) / step⌋ with the sign of x. Decoding is the
//! integer product level × step, so it is exact in any language.

use crate::faps::Channel;

/// Largest step a header may carry: keeps level × step inside i32 for any
/// legal level (ranges ≤ 8191).
pub const MAX_STEP: u32 = 65_535;

/// The step (in the channel's unit) for a channel at a global `qscale`:
/// standard QP × the unit's balancing weight × qscale, clamped to 1..=MAX_STEP.
pub fn step_for(c: &Channel, qscale: u16) -> u32 {
    (u32::from(c.qp) * c.unit.weight() * u32::from(qscale)).clamp(1, MAX_STEP)
}

/// Quantises `x` (channel units) with `step`; non-finite input gives 0.
pub fn quantize(x: f64, step: u32) -> i32 {
    if !x.is_finite() || step == 0 {
        return 0;
    }
    let s = f64::from(step);
    let a = x.abs();
    if a <= s / 2.0 {
        return 0;
    }
    let l = ((a + s / 2.0) / s).floor().min(f64::from(i32::MAX));
    if x < 0.0 { -(l as i32) } else { l as i32 }
}

/// The value a level stands for (saturating; legal streams never saturate).
pub fn dequantize(level: i32, step: u32) -> i32 {
    (i64::from(level) * i64::from(step)).clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_half_a_step() {
        for step in [1u32, 2, 7, 170, 4000] {
            for k in -2000..2000 {
                let x = f64::from(k) * 0.37 * f64::from(step) / 10.0;
                let r = dequantize(quantize(x, step), step);
                assert!((f64::from(r) - x).abs() <= f64::from(step) / 2.0 + 1e-9, "x {x} step {step} -> {r}");
            }
        }
    }

    #[test]
    fn dead_zone_and_signs() {
        assert_eq!(quantize(5.0, 10), 0);
        assert_eq!(quantize(5.01, 10), 1);
        assert_eq!(quantize(-5.01, 10), -1);
        assert_eq!(quantize(f64::NAN, 10), 0);
        assert_eq!(quantize(1e30, 10), i32::MAX);
        assert_eq!(dequantize(i32::MAX, 10), i32::MAX);
    }
}
