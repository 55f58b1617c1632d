//! The payload syntax of one frame, on top of [`crate::entropy`].
//!
//! ```text
//! frame   := lost:bit(LOST) ( intra_values | p_values )
//! intra   := for each coded channel, in header order: level:sym(INTRA)
//! p_values:= for each group (head, mouth, eyes, brows) that has channels:
//!              changed:bit(GROUP[g]) [ for each channel of g: level:sym(P[channel]) ]
//! ```
//! `sym(M)` is [`crate::entropy::SymbolModel`]; every P channel has its own
//! model (per-FAP contexts), I-frames share one. All models are reset at an
//! I-frame, so a decoder can start at any intra packet.

use crate::entropy::{BitModel, RangeDecoder, RangeEncoder, SymbolModel, TooLarge};
use crate::faps::{Group, NUM_GROUPS, channel};

/// Coded channels in order and their grouping.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// FAP numbers in coding order.
    pub faps: Vec<u8>,
    /// For each group, indices into `faps`.
    pub groups: [Vec<usize>; NUM_GROUPS],
}

impl Layout {
    /// Groups `faps` (all must be known channels).
    pub fn new(faps: &[u8]) -> Layout {
        let mut groups: [Vec<usize>; NUM_GROUPS] = Default::default();
        for (i, &f) in faps.iter().enumerate() {
            let g = channel(f).map_or(Group::Head, |c| c.group);
            groups[g as usize].push(i);
        }
        Layout { faps: faps.to_vec(), groups }
    }
}

/// All adaptive models of a stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Contexts {
    lost: BitModel,
    group: [BitModel; NUM_GROUPS],
    intra: SymbolModel,
    chan: Vec<SymbolModel>,
}

impl Contexts {
    /// Fresh models for `n` channels.
    pub fn new(n: usize) -> Self {
        Contexts {
            lost: BitModel::default(),
            group: [BitModel::default(); NUM_GROUPS],
            intra: SymbolModel::default(),
            chan: vec![SymbolModel::default(); n],
        }
    }

    /// Back to the initial state (done at every I-frame).
    pub fn reset(&mut self) {
        *self = Contexts::new(self.chan.len());
    }
}

/// Estimated bits spent, per channel and on flags.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Costs {
    /// Per coded channel (coding order).
    pub channel: Vec<f64>,
    /// Lost and group flags.
    pub flags: f64,
}

impl Costs {
    /// All bits so far.
    pub fn total(&self) -> f64 {
        self.channel.iter().sum::<f64>() + self.flags
    }
}

/// Writes one frame's levels.
pub fn write_frame(
    enc: &mut RangeEncoder,
    ctx: &mut Contexts,
    layout: &Layout,
    levels: &[i32],
    intra: bool,
    lost: bool,
    mut costs: Option<&mut Costs>,
) {
    let track = costs.is_some();
    if let Some(c) = costs.as_deref_mut() {
        c.flags += ctx.lost.cost(lost);
    }
    enc.bit(&mut ctx.lost, lost);
    if intra {
        for (k, &l) in levels.iter().enumerate() {
            let c = ctx.intra.encode(enc, l, track);
            if let Some(cs) = costs.as_deref_mut() {
                cs.channel[k] += c;
            }
        }
        return;
    }
    for (g, members) in layout.groups.iter().enumerate() {
        if members.is_empty() {
            continue;
        }
        let changed = members.iter().any(|&k| levels[k] != 0);
        if let Some(c) = costs.as_deref_mut() {
            c.flags += ctx.group[g].cost(changed);
        }
        enc.bit(&mut ctx.group[g], changed);
        if changed {
            for &k in members {
                let c = ctx.chan[k].encode(enc, levels[k], track);
                if let Some(cs) = costs.as_deref_mut() {
                    cs.channel[k] += c;
                }
            }
        } else {
            for &k in members {
                ctx.chan[k].skip();
            }
        }
    }
}

/// Reads one frame's levels into `levels`; returns the face-lost flag.
pub fn read_frame(
    dec: &mut RangeDecoder,
    ctx: &mut Contexts,
    layout: &Layout,
    levels: &mut [i32],
    intra: bool,
) -> Result<bool, TooLarge> {
    let lost = dec.bit(&mut ctx.lost);
    if intra {
        for l in levels.iter_mut() {
            *l = ctx.intra.decode(dec)?;
        }
        return Ok(lost);
    }
    levels.fill(0);
    for (g, members) in layout.groups.iter().enumerate() {
        if members.is_empty() {
            continue;
        }
        if dec.bit(&mut ctx.group[g]) {
            for &k in members {
                levels[k] = ctx.chan[k].decode(dec)?;
            }
        } else {
            for &k in members {
                ctx.chan[k].skip();
            }
        }
    }
    Ok(lost)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::faps::CHANNELS;

    #[test]
    fn frames_round_trip() {
        let faps: Vec<u8> = CHANNELS.iter().map(|c| c.fap).collect();
        let layout = Layout::new(&faps);
        let n = faps.len();
        let mut seed = 5u64;
        let mut rnd = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
            (seed >> 33) as i32
        };
        let frames: Vec<(Vec<i32>, bool, bool)> = (0..200)
            .map(|i| {
                let intra = i % 50 == 0;
                let lv = (0..n).map(|_| if rnd() % 4 == 0 { rnd() % 41 - 20 } else { 0 }).collect();
                (lv, intra, i % 17 == 3)
            })
            .collect();
        let mut enc = RangeEncoder::new();
        let mut ctx = Contexts::new(n);
        let mut costs = Costs { channel: vec![0.0; n], flags: 0.0 };
        for (lv, intra, lost) in &frames {
            if *intra {
                ctx.reset();
            }
            write_frame(&mut enc, &mut ctx, &layout, lv, *intra, *lost, Some(&mut costs));
        }
        let bytes = enc.finish();
        let est: f64 = costs.channel.iter().sum::<f64>() + costs.flags;
        assert!((est / 8.0 - bytes.len() as f64).abs() < 8.0, "estimate {est} bits vs {} bytes", bytes.len());
        let mut dec = RangeDecoder::new(&bytes);
        let mut ctx = Contexts::new(n);
        let mut lv = vec![0; n];
        for (want, intra, lost) in &frames {
            if *intra {
                ctx.reset();
            }
            let l = read_frame(&mut dec, &mut ctx, &layout, &mut lv, *intra).unwrap();
            assert_eq!((&lv, l), (want, *lost));
        }
    }
}
