//! Per-channel uniform quantiser (MPEG-4 style): level 0 for |x| ≤ step/2,
//! otherwise ⌊(|x| + step/2) / step⌋ with the sign of x. Decoding is the
//! integer product level × step, so it is exact in any language.

use crate::faps::{Channel, Group, Unit};
use crate::mapping::NeutralModel;

/// Largest step a header may carry: keeps level × step inside i32 for any
/// legal level (ranges ≤ 8191).
pub const MAX_STEP: u32 = 65_535;

/// The step (in the channel's unit) of a channel at a global `qscale`.
///
/// Deliberately *not* MPEG-4's QP × fap_quant: the standard's QP ratios
/// assume its own FAPU definitions on a 3-D model, and with our 2-D points
/// they give pixel steps that differ by 3× between channels (eyelids in
/// IRISD very fine, lips in MNS coarse) — for a bound on the worst point
/// error that wastes bits on the fine channels. Instead every distance
/// channel gets the same step in pixels, `qscale` ES units (qscale × ES0 /
/// 1024 px), converted into its own unit; roll and scale move a point ES0
/// from the pivot by that much, yaw/pitch move the nose tip by it; head
/// channels use `1 / head_div` of it, since a head step moves every point.
/// The steps travel in the stream header, so decoders never compute this.
pub fn step_for(c: &Channel, qscale: u16, model: &NeutralModel) -> u32 {
    let fapu = &model.fapu;
    let es = f64::from(fapu.es0);
    let mut px = f64::from(qscale) * es / 1024.0;
    if c.group == Group::Head {
        px /= HEAD_DIV;
    }
    let step = match (c.unit, c.fap) {
        (Unit::Au, 48 | 49) => 1e5 * px / f64::from(model.nose_depth),
        (Unit::Au, _) => 1e5 * px / es,
        (u, _) => px / fapu.px_per_unit(u),
    };
    if step.is_finite() { (step.round() as u32).clamp(1, MAX_STEP) } else { 1 }
}

/// Head steps are this many times finer than expression steps (3 rather
/// than 4 with a wider head hold band, [`crate::codec::HEAD_HOLD`]: same
/// band, fewer magnitude bits per move; −4 % payload on the busiest real
/// clips for +0.01 % IOD mean error).
pub const HEAD_DIV: f64 = 3.0;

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
