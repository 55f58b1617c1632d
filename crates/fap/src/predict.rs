//! Closed-loop I/P prediction: an I-frame quantises each value absolutely, a
//! P-frame quantises the difference from the previously *decoded* value, so
//! encoder and decoder hold the same reconstruction and nothing drifts.
//!
//! The state is kept in quantiser steps (`acc`, so value = acc × step); both
//! ends check every level against the channel's I/P ranges, which bounds the
//! values and catches corrupt streams.

use crate::quant::{dequantize, quantize};

/// A channel's quantiser step and ranges (in levels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Step in the channel's unit.
    pub step: u32,
    /// Largest |accumulated level| (I range).
    pub irange: i32,
    /// Largest |P difference| in levels.
    pub prange: i32,
}

/// A level that no valid encoder writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OutOfRange {
    /// Index of the channel in coding order.
    pub channel: usize,
    /// The level read.
    pub level: i32,
}

/// The reconstruction both ends keep.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Predictor {
    acc: Vec<i32>,
}

impl Predictor {
    /// State for `n` channels, all neutral.
    pub fn new(n: usize) -> Self {
        Predictor { acc: vec![0; n] }
    }

    /// Encoder: the level to send for channel `k` so the reconstruction is
    /// nearest `target`, within the ranges.
    pub fn choose(&self, k: usize, target: f64, lim: &Limits, intra: bool) -> i32 {
        if intra {
            return quantize(target, lim.step).clamp(-lim.irange, lim.irange);
        }
        let prev = f64::from(dequantize(self.acc[k], lim.step));
        let r = self.acc[k];
        quantize(target - prev, lim.step)
            .clamp(-lim.prange, lim.prange)
            .clamp(-lim.irange - r, lim.irange - r)
    }

    /// Both ends: applies a level and returns the decoded value.
    pub fn apply(&mut self, k: usize, level: i32, lim: &Limits, intra: bool) -> Result<i32, OutOfRange> {
        let bad = OutOfRange { channel: k, level };
        let acc = if intra {
            level
        } else {
            if level.unsigned_abs() > lim.prange.unsigned_abs() {
                return Err(bad);
            }
            self.acc[k] + level
        };
        if acc.unsigned_abs() > lim.irange.unsigned_abs() {
            return Err(bad);
        }
        self.acc[k] = acc;
        Ok(dequantize(acc, lim.step))
    }

    /// The value `apply` would return for a level chosen by `choose`,
    /// without changing the state.
    pub fn peek(&self, k: usize, level: i32, lim: &Limits, intra: bool) -> i32 {
        let acc = if intra { level } else { self.acc[k].saturating_add(level) };
        dequantize(acc, lim.step)
    }

    /// The current accumulated level of channel `k`.
    pub fn acc(&self, k: usize) -> i32 {
        self.acc[k]
    }

    /// The current decoded value of channel `k`.
    pub fn value(&self, k: usize, lim: &Limits) -> i32 {
        dequantize(self.acc[k], lim.step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_loop_tracks_a_ramp_without_drift() {
        let lim = Limits { step: 10, irange: 1000, prange: 3 };
        let mut enc = Predictor::new(1);
        let mut dec = Predictor::new(1);
        for i in 0..500 {
            let target = (f64::from(i) * 0.37).sin() * 200.0 + f64::from(i) * 0.7;
            let intra = i % 100 == 0;
            let l = enc.choose(0, target, &lim, intra);
            let a = enc.apply(0, l, &lim, intra).unwrap();
            let b = dec.apply(0, l, &lim, intra).unwrap();
            assert_eq!(a, b);
        }
        // A ramp slower than prange·step per frame is followed within half a step.
        let mut p = Predictor::new(1);
        for i in 0..300 {
            let t = f64::from(i) * 7.3;
            let l = p.choose(0, t, &lim, i == 0);
            let v = p.apply(0, l, &lim, i == 0).unwrap();
            assert!((f64::from(v) - t).abs() <= 5.0, "frame {i}: {v} vs {t}");
        }
    }

    #[test]
    fn rejects_out_of_range_levels() {
        let lim = Limits { step: 2, irange: 10, prange: 4 };
        let mut p = Predictor::new(1);
        assert!(p.apply(0, 11, &lim, true).is_err());
        assert_eq!(p.apply(0, 8, &lim, true), Ok(16));
        assert!(p.apply(0, 5, &lim, false).is_err());
        assert!(p.apply(0, 3, &lim, false).is_err()); // 8 + 3 > 10
        assert_eq!(p.choose(0, 1e9, &lim, false), 2);
    }
}
