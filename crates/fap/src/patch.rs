//! Appearance patches (`proto/SPEC.md` §4.8, issue 29): a small grey image of
//! one face region (the mouth, an eye) as the camera saw it at one FAP state,
//! in the face's own normalised coordinates (the neutral frame's pixels, head
//! motion removed). A receiver keeps a bounded bank of them and draws the one
//! whose FAP state is nearest the current frame's, warped by the mesh, so
//! teeth, the mouth's cavity and closed lids come from the person rather than
//! from frame 1.
//!
//! The pixels are luma levels (`round(v / step)`), predicted from their
//! neighbours (the median edge detector of LOCO-I) and range coded with the
//! codec's own signed symbol model (§6.3): a few hundred bytes per patch and
//! a decoder the browser already has.

use crate::entropy::{RangeDecoder, RangeEncoder, SymbolModel};
use crate::packet::{PacketError, get_varint, put_varint};

/// Bank slots a stream may use: a patch names its slot, and a new patch in a
/// slot replaces the old one, so a receiver's bank is bounded by this.
pub const BANK_SLOTS: u8 = 16;
/// Most FAP values a patch's state may list.
pub const MAX_KEY: usize = 16;
/// Largest patch side in samples.
pub const MAX_SIDE: u16 = 128;

/// Which part of the face a patch shows; the receiver draws it over that
/// region's triangles only.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PatchRegion {
    /// Lips and the mouth's inside.
    Mouth = 0,
    /// The subject's right eye (on the image's left) and its lids.
    RightEye = 1,
    /// The subject's left eye and its lids.
    LeftEye = 2,
}

impl PatchRegion {
    /// Every region, in wire order.
    pub const ALL: [PatchRegion; 3] = [PatchRegion::Mouth, PatchRegion::RightEye, PatchRegion::LeftEye];

    /// The region of wire value `v`.
    pub fn from_u8(v: u8) -> Option<Self> {
        Self::ALL.get(usize::from(v)).copied()
    }

    /// The coded FAPs that shape this region: a patch's state lists these,
    /// and nearness is measured on them.
    pub fn faps(self) -> &'static [u8] {
        match self {
            PatchRegion::Mouth => &[51, 52, 53, 54, 59, 60, 15, 72],
            PatchRegion::RightEye => &[20, 22, 74, 76],
            PatchRegion::LeftEye => &[19, 21, 73, 75],
        }
    }

    /// Short name for logs and reports.
    pub fn name(self) -> &'static str {
        match self {
            PatchRegion::Mouth => "mouth",
            PatchRegion::RightEye => "right eye",
            PatchRegion::LeftEye => "left eye",
        }
    }
}

/// One appearance patch as it travels (tag `0x12`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Patch {
    /// Bank slot, below [`BANK_SLOTS`]: replaces what the slot held.
    pub slot: u8,
    /// The region it shows.
    pub region: PatchRegion,
    /// Frame number it was taken at (informative: a late joiner gets it
    /// with the replay, whatever the frame).
    pub frame: u32,
    /// The decoded FAP values (FAP units, as §6.5 gives them) of the region's
    /// channels at that frame: the state to match and the pose of the mesh
    /// the pixels were taken under.
    pub key: Vec<(u8, i32)>,
    /// Top-left of the patch in the neutral frame's pixels (head motion removed).
    pub origin: [i32; 2],
    /// Samples across and down, 1..=[`MAX_SIDE`].
    pub size: [u16; 2],
    /// Neutral-frame pixels per sample, in quarter pixels (4 = full resolution).
    pub pitch: u8,
    /// Luma quantisation step, 1..=64.
    pub step: u8,
    /// The range-coded levels (§4.8).
    pub data: Vec<u8>,
}

fn zigzag(v: i32) -> u32 {
    ((v << 1) ^ (v >> 31)) as u32
}

fn unzigzag(v: u32) -> i32 {
    ((v >> 1) as i32) ^ -((v & 1) as i32)
}

/// The median edge detector: the left or top neighbour, or their plane
/// through the top-left, whichever an edge between them suggests.
fn predict(left: i32, top: i32, topleft: i32) -> i32 {
    if topleft >= left.max(top) {
        left.min(top)
    } else if topleft <= left.min(top) {
        left.max(top)
    } else {
        left + top - topleft
    }
}

/// The prediction of sample `i` of a `w`-wide grid of levels, first `mid`.
fn predicted(levels: &[i32], i: usize, w: usize, mid: i32) -> i32 {
    let (x, y) = (i % w, i / w);
    match (x, y) {
        (0, 0) => mid,
        (_, 0) => levels[i - 1],
        (0, _) => levels[i - w],
        _ => predict(levels[i - 1], levels[i - w], levels[i - w - 1]),
    }
}

fn max_level(step: u8) -> i32 {
    (255 + i32::from(step) / 2) / i32::from(step)
}

impl Patch {
    /// Codes `luma` (`size[0] × size[1]` samples, row by row) at `step`.
    /// Returns `None` when the sizes disagree or are out of range.
    #[allow(clippy::too_many_arguments)]
    pub fn code(
        slot: u8,
        region: PatchRegion,
        frame: u32,
        key: Vec<(u8, i32)>,
        origin: [i32; 2],
        size: [u16; 2],
        pitch: u8,
        step: u8,
        luma: &[u8],
    ) -> Option<Patch> {
        let (w, h) = (usize::from(size[0]), usize::from(size[1]));
        let ok = slot < BANK_SLOTS
            && key.len() <= MAX_KEY
            && (1..=MAX_SIDE).contains(&size[0])
            && (1..=MAX_SIDE).contains(&size[1])
            && pitch > 0
            && (1..=64).contains(&step)
            && luma.len() == w * h;
        if !ok {
            return None;
        }
        let s = i32::from(step);
        let top = max_level(step);
        let levels: Vec<i32> = luma.iter().map(|&v| ((i32::from(v) + s / 2) / s).min(top)).collect();
        let mut enc = RangeEncoder::new();
        let mut model = SymbolModel::default();
        let mid = 128 / s;
        for i in 0..levels.len() {
            model.encode(&mut enc, levels[i] - predicted(&levels, i, w, mid), false);
        }
        Some(Patch { slot, region, frame, key, origin, size, pitch, step, data: enc.finish() })
    }

    /// The decoded luma samples, row by row (`size[0] × size[1]`).
    pub fn pixels(&self) -> Result<Vec<u8>, PacketError> {
        let (w, h) = (usize::from(self.size[0]), usize::from(self.size[1]));
        let s = i32::from(self.step);
        let top = max_level(self.step);
        let mut dec = RangeDecoder::new(&self.data);
        let mut model = SymbolModel::default();
        let mut levels = vec![0i32; w * h];
        let bad = || PacketError::Invalid("patch samples out of range (corrupt patch)".into());
        for i in 0..levels.len() {
            let r = model.decode(&mut dec).map_err(|_| bad())?;
            let v = predicted(&levels, i, w, 128 / s).checked_add(r).ok_or_else(bad)?;
            if !(0..=top).contains(&v) {
                return Err(bad());
            }
            levels[i] = v;
        }
        if dec.overran() {
            return Err(PacketError::Invalid("patch data cut off".into()));
        }
        Ok(levels.iter().map(|&q| (q * s).min(255) as u8).collect())
    }

    /// The value of FAP `fap` in the patch's state (0 when not listed).
    pub fn key_value(&self, fap: u8) -> i32 {
        self.key.iter().find(|(f, _)| *f == fap).map_or(0, |(_, v)| *v)
    }

    /// The packet body after the tag byte.
    pub(crate) fn encode_body(&self, out: &mut Vec<u8>) {
        out.push(self.slot);
        out.push(self.region as u8);
        put_varint(out, self.frame);
        out.push(u8::try_from(self.key.len()).unwrap_or(u8::MAX));
        for (f, v) in &self.key {
            out.push(*f);
            put_varint(out, zigzag(*v));
        }
        put_varint(out, zigzag(self.origin[0]));
        put_varint(out, zigzag(self.origin[1]));
        put_varint(out, u32::from(self.size[0]));
        put_varint(out, u32::from(self.size[1]));
        out.extend([self.pitch, self.step]);
        out.extend_from_slice(&self.data);
    }

    /// Reads a packet body (after the tag); checks every field but the
    /// samples themselves (those need [`Patch::pixels`]).
    pub(crate) fn decode_body(bytes: &[u8], mut pos: usize) -> Result<Patch, PacketError> {
        let byte = |pos: &mut usize, what: &'static str| {
            let b = *bytes.get(*pos).ok_or(PacketError::Truncated(what))?;
            *pos += 1;
            Ok::<u8, PacketError>(b)
        };
        let slot = byte(&mut pos, "the patch slot")?;
        if slot >= BANK_SLOTS {
            return Err(PacketError::Invalid(format!("patch slot {slot} (0..{BANK_SLOTS})")));
        }
        let r = byte(&mut pos, "the patch region")?;
        let region = PatchRegion::from_u8(r)
            .ok_or_else(|| PacketError::Invalid(format!("patch region {r} (0 mouth, 1, 2 eyes)")))?;
        let frame = get_varint(bytes, &mut pos, "the patch frame")?;
        let n = usize::from(byte(&mut pos, "the patch state")?);
        if n > MAX_KEY {
            return Err(PacketError::Invalid(format!("patch state of {n} FAPs (at most {MAX_KEY})")));
        }
        let mut key = Vec::with_capacity(n);
        for _ in 0..n {
            let f = byte(&mut pos, "the patch state")?;
            if !(1..=78).contains(&f) || key.iter().any(|(g, _)| *g == f) {
                return Err(PacketError::Invalid(format!("patch state names FAP {f} (unknown or twice)")));
            }
            key.push((f, unzigzag(get_varint(bytes, &mut pos, "the patch state")?)));
        }
        let ox = unzigzag(get_varint(bytes, &mut pos, "the patch origin")?);
        let oy = unzigzag(get_varint(bytes, &mut pos, "the patch origin")?);
        let w = get_varint(bytes, &mut pos, "the patch size")?;
        let h = get_varint(bytes, &mut pos, "the patch size")?;
        let side = 1..=u32::from(MAX_SIDE);
        if !side.contains(&w) || !side.contains(&h) {
            return Err(PacketError::Invalid(format!("patch of {w}x{h} samples (1..={MAX_SIDE} each)")));
        }
        let pitch = byte(&mut pos, "the patch pitch")?;
        let step = byte(&mut pos, "the patch step")?;
        if pitch == 0 || !(1..=64).contains(&step) {
            return Err(PacketError::Invalid(format!("patch pitch {pitch} / step {step}")));
        }
        Ok(Patch {
            slot,
            region,
            frame,
            key,
            origin: [ox, oy],
            size: [w as u16, h as u16],
            pitch,
            step,
            data: bytes[pos..].to_vec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::packet::Packet;

    fn gradient(w: usize, h: usize) -> Vec<u8> {
        (0..w * h).map(|i| ((i % w) * 9 + (i / w) * 5 + (i * 7919 % 13)) as u8).collect()
    }

    #[test]
    fn round_trips_within_half_a_step() {
        let luma = gradient(40, 24);
        let p = Patch::code(
            3,
            PatchRegion::Mouth,
            77,
            vec![(52, -310), (53, 40)],
            [-5, 300],
            [40, 24],
            8,
            6,
            &luma,
        )
        .unwrap();
        let back = p.pixels().unwrap();
        assert!(luma.iter().zip(&back).all(|(a, b)| (i32::from(*a) - i32::from(*b)).abs() <= 3));
        assert_eq!(Packet::decode(&Packet::Patch(p.clone()).encode()).unwrap(), Packet::Patch(p.clone()));
        assert_eq!(p.key_value(52), -310);
        assert_eq!(p.key_value(19), 0);
        assert!(p.data.len() < 40 * 24 / 2, "{} bytes", p.data.len());
    }

    #[test]
    fn bad_patches_are_errors() {
        let p =
            Patch::code(0, PatchRegion::LeftEye, 1, vec![(19, 5)], [1, 2], [4, 3], 4, 8, &[100; 12]).unwrap();
        let good = Packet::Patch(p.clone()).encode();
        let e = |b: &[u8]| Packet::decode(b).unwrap_err();
        let mut b = good.clone();
        b[1] = BANK_SLOTS;
        assert!(matches!(e(&b), PacketError::Invalid(_)));
        let mut b = good.clone();
        b[2] = 3;
        assert!(matches!(e(&b), PacketError::Invalid(_)));
        for cut in 1..good.len() - p.data.len() {
            assert!(Packet::decode(&good[..cut]).is_err(), "cut {cut}");
        }
        // Garbage samples decode to an error, never a panic.
        let junk = Patch { data: vec![0xFF; 9], ..p.clone() };
        assert!(junk.pixels().is_err());
        assert!(Patch::code(0, PatchRegion::Mouth, 0, vec![], [0, 0], [4, 3], 4, 8, &[0; 11]).is_none());
        assert!(Patch::code(16, PatchRegion::Mouth, 0, vec![], [0, 0], [4, 3], 4, 8, &[0; 12]).is_none());
    }
}
