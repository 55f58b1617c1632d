//! Adaptive binary range coder (integer only) and the signed-symbol
//! binarisation built on it.
//!
//! The coder is LZMA's carry-less-cache range coder with 12-bit
//! probabilities: `bound = (range >> 12) · p0`, renormalise while
//! `range < 2^24`. Two changes make it cheap on packets of a few bytes:
//! the always-zero first output byte is not written, and the flush picks the
//! value with the most trailing zero bits in the final interval and drops up
//! to 4 trailing zero bytes (the decoder reads zeros past the end). Every
//! operation is 32-bit unsigned integer arithmetic, so a JS port is exact.
//!
//! Models adapt with a shift that grows with their use count (1 for the first
//! symbol, up to 5), so a freshly reset model learns within a few frames —
//! models are reset at every I-frame. Symbol models start from typical
//! statistics ([`INIT_ZERO`] etc.) rather than 1/2, at use count 2.

/// Probability precision in bits.
pub const PROB_BITS: u32 = 12;
const PROB_ONE: u32 = 1 << PROB_BITS;
const TOP: u32 = 1 << 24;
/// Most zero bytes the flush drops, hence the most a decoder may read past the end.
pub const MAX_PAD: usize = 4;

/// An adaptive probability that the next bit is 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BitModel {
    p0: u16,
    count: u8,
}

impl Default for BitModel {
    fn default() -> Self {
        BitModel { p0: (PROB_ONE / 2) as u16, count: 0 }
    }
}

impl BitModel {
    fn shift(&self) -> u32 {
        match self.count {
            0 => 1,
            1..=2 => 2,
            3..=6 => 3,
            7..=14 => 4,
            _ => 5,
        }
    }

    fn update(&mut self, bit: bool) {
        let s = self.shift();
        let p = u32::from(self.p0);
        let p = if bit { p - (p >> s) } else { p + ((PROB_ONE - p) >> s) };
        self.p0 = p as u16;
        if self.count < 15 {
            self.count += 1;
        }
    }

    /// Cost of coding `bit` now, in bits (statistics only; not used to code).
    pub fn cost(&self, bit: bool) -> f64 {
        let p0 = f64::from(self.p0) / f64::from(PROB_ONE);
        -(if bit { 1.0 - p0 } else { p0 }).log2()
    }
}

/// Writes bits into a byte vector.
#[derive(Debug, Clone)]
pub struct RangeEncoder {
    low: u64,
    range: u32,
    cache: u8,
    cache_size: u64,
    skip_first: bool,
    out: Vec<u8>,
}

impl Default for RangeEncoder {
    fn default() -> Self {
        Self::new()
    }
}

impl RangeEncoder {
    /// A fresh encoder.
    pub fn new() -> Self {
        RangeEncoder { low: 0, range: u32::MAX, cache: 0, cache_size: 1, skip_first: true, out: Vec::new() }
    }

    fn emit(&mut self, b: u8) {
        if self.skip_first {
            // The first byte is the integer part of a number below 1: always 0.
            self.skip_first = false;
        } else {
            self.out.push(b);
        }
    }

    fn shift_low(&mut self) {
        if self.low < 0xFF00_0000 || self.low >= 1 << 32 {
            let carry = (self.low >> 32) as u8;
            let mut temp = self.cache;
            loop {
                self.emit(temp.wrapping_add(carry));
                temp = 0xFF;
                self.cache_size -= 1;
                if self.cache_size == 0 {
                    break;
                }
            }
            self.cache = ((self.low >> 24) & 0xFF) as u8;
        }
        self.cache_size += 1;
        self.low = (self.low & 0x00FF_FFFF) << 8;
    }

    fn code(&mut self, bit: bool, p0: u32) {
        let bound = (self.range >> PROB_BITS) * p0;
        if bit {
            self.low += u64::from(bound);
            self.range -= bound;
        } else {
            self.range = bound;
        }
        while self.range < TOP {
            self.range <<= 8;
            self.shift_low();
        }
    }

    /// Codes one bit with an adaptive model.
    pub fn bit(&mut self, m: &mut BitModel, bit: bool) {
        self.code(bit, u32::from(m.p0));
        m.update(bit);
    }

    /// Codes one equiprobable bit.
    pub fn direct(&mut self, bit: bool) {
        self.code(bit, PROB_ONE / 2);
    }

    /// Ends the stream and returns its bytes.
    pub fn finish(mut self) -> Vec<u8> {
        let hi = self.low + u64::from(self.range);
        for k in (0..=32u32).rev() {
            let mask = (1u64 << k) - 1;
            let v = (self.low + mask) & !mask;
            if v < hi {
                self.low = v;
                break;
            }
        }
        for _ in 0..5 {
            self.shift_low();
        }
        let mut dropped = 0;
        while dropped < MAX_PAD && self.out.last() == Some(&0) {
            self.out.pop();
            dropped += 1;
        }
        self.out
    }
}

/// Reads bits back; never panics, reads zeros past the end and counts them.
#[derive(Debug, Clone)]
pub struct RangeDecoder<'a> {
    data: &'a [u8],
    pos: usize,
    code: u32,
    range: u32,
    overrun: usize,
}

impl<'a> RangeDecoder<'a> {
    /// Starts decoding `data`.
    pub fn new(data: &'a [u8]) -> Self {
        let mut d = RangeDecoder { data, pos: 0, code: 0, range: u32::MAX, overrun: 0 };
        for _ in 0..4 {
            d.code = (d.code << 8) | u32::from(d.next());
        }
        d
    }

    fn next(&mut self) -> u8 {
        match self.data.get(self.pos) {
            Some(&b) => {
                self.pos += 1;
                b
            }
            None => {
                self.overrun += 1;
                0
            }
        }
    }

    fn decode(&mut self, p0: u32) -> bool {
        let bound = (self.range >> PROB_BITS) * p0;
        let bit = if self.code < bound {
            self.range = bound;
            false
        } else {
            self.code -= bound;
            self.range -= bound;
            true
        };
        while self.range < TOP {
            self.range <<= 8;
            self.code = (self.code << 8) | u32::from(self.next());
        }
        bit
    }

    /// Decodes one bit with an adaptive model.
    pub fn bit(&mut self, m: &mut BitModel) -> bool {
        let b = self.decode(u32::from(m.p0));
        m.update(b);
        b
    }

    /// Decodes one equiprobable bit.
    pub fn direct(&mut self) -> bool {
        self.decode(PROB_ONE / 2)
    }

    /// True when the decoder had to read further past the end than any
    /// valid stream needs (the payload was truncated or corrupt).
    pub fn overran(&self) -> bool {
        self.overrun > MAX_PAD
    }
}

/// Magnitude classes: |v| − 1 + 1 lies in [2^k, 2^(k+1)), k ≤ MAX_CLASS.
pub const MAX_CLASS: usize = 20;
const CLASS_CTX: usize = 14;

/// Adaptive models for one signed integer source (one FAP's residuals).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SymbolModel {
    zero: [BitModel; 2],
    sign: [BitModel; 3],
    class: [BitModel; CLASS_CTX],
    /// The previous value of this source was non-zero (selects `zero`):
    /// changes come in bursts.
    prev_nz: bool,
    /// Sign of the last non-zero value: 0 none, 1 positive, 2 negative
    /// (selects `sign`): tracker jitter flips back, real motion keeps going.
    last_sign: u8,
}

impl Default for SymbolModel {
    /// Starts from typical statistics instead of 1/2 (models are reset at
    /// every I-frame, so what they would otherwise relearn each time costs
    /// bits): a zero after a zero is likely, signs tend to flip (jitter),
    /// large magnitudes are rare; `count` 2 keeps the first symbols from
    /// wiping the prior.
    fn default() -> Self {
        let b = |p0: u16| BitModel { p0, count: INIT_COUNT };
        let mut class = [b(INIT_CLASS); CLASS_CTX];
        class[0] = b(INIT_CLASS0);
        SymbolModel {
            zero: [b(INIT_ZERO[0]), b(INIT_ZERO[1])],
            sign: [b(INIT_SIGN[0]), b(INIT_SIGN[1]), b(INIT_SIGN[2])],
            class,
            prev_nz: false,
            last_sign: 0,
        }
    }
}

/// Initial `p0` (probability of a 0 bit, of 4096) of the zero-flag models:
/// after a zero, after a non-zero.
pub const INIT_ZERO: [u16; 2] = [3072, 2048];
/// Initial `p0` of the sign models (bit 1 = negative): no sign yet, last
/// positive, last negative.
pub const INIT_SIGN: [u16; 3] = [2048, 1638, 2458];
/// Initial `p0` of the first magnitude-class bit (1 = |v| ≥ 2).
pub const INIT_CLASS0: u16 = 2458;
/// Initial `p0` of the further magnitude-class bits.
pub const INIT_CLASS: u16 = 2867;
/// Initial use count of every symbol-model bit (adaptation shift 2).
pub const INIT_COUNT: u8 = 2;

/// Result of [`SymbolModel::decode`] on a stream that is not ours.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TooLarge;

impl SymbolModel {
    /// Records a zero that was implied, not coded (an unchanged group).
    pub fn skip(&mut self) {
        self.prev_nz = false;
    }

    fn remember(&mut self, v: i32) {
        self.prev_nz = v != 0;
        if v != 0 {
            self.last_sign = if v < 0 { 2 } else { 1 };
        }
    }

    /// Codes `v`: a zero flag (context: previous value zero or not), a sign
    /// (context: last non-zero sign), the magnitude class in unary (adaptive,
    /// one context per position), then the class's mantissa bits (direct).
    /// Returns the estimated cost in bits when `cost` is set.
    pub fn encode(&mut self, enc: &mut RangeEncoder, v: i32, cost: bool) -> f64 {
        let mut c = 0.0;
        let zero = &mut self.zero[usize::from(self.prev_nz)];
        if cost {
            c += zero.cost(v != 0);
        }
        enc.bit(zero, v != 0);
        if v == 0 {
            self.remember(v);
            return c;
        }
        let sign = &mut self.sign[usize::from(self.last_sign)];
        if cost {
            c += sign.cost(v < 0);
        }
        enc.bit(sign, v < 0);
        self.remember(v);
        let m = u64::from(v.unsigned_abs()); // ≥ 1
        let k = (63 - m.leading_zeros()) as usize; // m in [2^k, 2^(k+1))
        let k = k.min(MAX_CLASS);
        for i in 0..k {
            let ctx = &mut self.class[i.min(CLASS_CTX - 1)];
            if cost {
                c += ctx.cost(true);
            }
            enc.bit(ctx, true);
        }
        if k < MAX_CLASS {
            let ctx = &mut self.class[k.min(CLASS_CTX - 1)];
            if cost {
                c += ctx.cost(false);
            }
            enc.bit(ctx, false);
        }
        for b in (0..k).rev() {
            enc.direct((m >> b) & 1 == 1);
        }
        if cost {
            c += k as f64;
        }
        c
    }

    /// Decodes a value written by [`SymbolModel::encode`].
    pub fn decode(&mut self, dec: &mut RangeDecoder) -> Result<i32, TooLarge> {
        if !dec.bit(&mut self.zero[usize::from(self.prev_nz)]) {
            self.remember(0);
            return Ok(0);
        }
        let neg = dec.bit(&mut self.sign[usize::from(self.last_sign)]);
        let mut k = 0;
        while k < MAX_CLASS && dec.bit(&mut self.class[k.min(CLASS_CTX - 1)]) {
            k += 1;
        }
        let mut m: u64 = 1;
        for _ in 0..k {
            m = (m << 1) | u64::from(dec.direct());
        }
        let m = i32::try_from(m).map_err(|_| TooLarge)?;
        let v = if neg { -m } else { m };
        self.remember(v);
        Ok(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tiny deterministic generator so tests need no crate.
    pub(crate) struct Lcg(pub u64);
    impl Lcg {
        pub fn next(&mut self) -> u32 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (self.0 >> 33) as u32
        }
    }

    fn round_trip_bits(bits: &[bool], nctx: usize, ctx_of: impl Fn(usize) -> usize) {
        let mut enc = RangeEncoder::new();
        let mut m = vec![BitModel::default(); nctx];
        for (i, &b) in bits.iter().enumerate() {
            enc.bit(&mut m[ctx_of(i)], b);
        }
        let bytes = enc.finish();
        let mut dec = RangeDecoder::new(&bytes);
        let mut m = vec![BitModel::default(); nctx];
        for (i, &b) in bits.iter().enumerate() {
            assert_eq!(dec.bit(&mut m[ctx_of(i)]), b, "bit {i} of {}", bits.len());
        }
        assert!(!dec.overran());
    }

    #[test]
    fn random_bits_round_trip_at_all_skews() {
        let mut r = Lcg(7);
        for len in [0usize, 1, 2, 3, 7, 64, 1000, 20000] {
            for skew in [1u32, 50, 500, 990, 1000] {
                let bits: Vec<bool> = (0..len).map(|_| r.next() % 1000 < skew).collect();
                round_trip_bits(&bits, 3, |i| i % 3);
            }
        }
    }

    #[test]
    fn adversarial_patterns_round_trip() {
        // Long runs drive probabilities to their limits and force carries
        // through runs of 0xFF bytes; alternations fight the adaptation.
        let all0 = vec![false; 50_000];
        let all1 = vec![true; 50_000];
        let mut flip = vec![false; 30_000];
        flip.extend(vec![true; 30_000]);
        let alt: Vec<bool> = (0..40_000).map(|i| i % 2 == 0).collect();
        let rare: Vec<bool> = (0..40_000).map(|i| i % 997 == 0).collect();
        for bits in [all0, all1, flip, alt, rare] {
            round_trip_bits(&bits, 1, |_| 0);
        }
    }

    #[test]
    fn skewed_bits_compress() {
        let mut enc = RangeEncoder::new();
        let mut m = BitModel::default();
        for i in 0..10_000 {
            enc.bit(&mut m, i % 100 == 0);
        }
        let n = enc.finish().len();
        // Entropy of p = 0.01 is 0.081 bit: ~101 bytes; allow adaptation loss.
        assert!(n < 160, "{n} bytes");
    }

    #[test]
    fn empty_and_tiny_streams_are_short() {
        assert!(RangeEncoder::new().finish().is_empty());
        let mut enc = RangeEncoder::new();
        let mut m = BitModel::default();
        enc.bit(&mut m, false);
        assert!(enc.finish().len() <= 1);
    }

    #[test]
    fn symbols_round_trip() {
        let mut r = Lcg(11);
        let mut vals: Vec<i32> = (0..20_000)
            .map(|i| {
                let x = r.next();
                match i % 4 {
                    0 => 0,
                    1 => (x % 7) as i32 - 3,
                    2 => (x % 100_000) as i32 - 50_000,
                    _ => x as i32,
                }
            })
            .collect();
        vals.extend([i32::MAX, i32::MIN + 1, 1, -1, 0, 1 << 20, -(1 << 21) + 1]);
        let mut enc = RangeEncoder::new();
        let mut ms = [SymbolModel::default(); 4];
        for (i, &v) in vals.iter().enumerate() {
            ms[i % 4].encode(&mut enc, v, i % 2 == 0);
        }
        let bytes = enc.finish();
        let mut dec = RangeDecoder::new(&bytes);
        let mut ms = [SymbolModel::default(); 4];
        for (i, &v) in vals.iter().enumerate() {
            let got = ms[i % 4].decode(&mut dec).unwrap();
            // Values past the largest class are clipped by design (never
            // produced by the codec, whose ranges are far smaller).
            if v.unsigned_abs() < 1 << (MAX_CLASS + 1) {
                assert_eq!(got, v, "symbol {i}");
            }
        }
    }

    #[test]
    fn garbage_never_panics() {
        let mut r = Lcg(3);
        for len in 0..200 {
            let bytes: Vec<u8> = (0..len).map(|_| r.next() as u8).collect();
            let mut dec = RangeDecoder::new(&bytes);
            let mut m = SymbolModel::default();
            for _ in 0..100 {
                let _ = m.decode(&mut dec);
            }
            let _ = dec.overran();
        }
    }
}
