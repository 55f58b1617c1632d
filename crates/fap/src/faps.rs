//! The FAP set this codec carries: which MPEG-4 FAPs (and which extension
//! channels) exist, their units, standard quantiser steps and ranges, and the
//! decoded per-frame value type [`FapFrame`].
//!
//! One table drives the mapping, the quantiser, the bitstream and the `.fap`
//! export, so the stages cannot disagree about a FAP's unit or range.

/// Highest channel id: FAPs 1..=68 are MPEG-4's, 69..=78 are our extensions.
pub const MAX_FAP: usize = 78;

/// Number of slots in a [`FapFrame`] (index = FAP number; slot 0 unused).
pub const FAP_SLOTS: usize = MAX_FAP + 1;

/// The unit a channel's integer value counts (MPEG-4 FAPU, or an angle unit).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Unit {
    /// Mouth–nose separation / 1024.
    Mns,
    /// Mouth width / 1024.
    Mw,
    /// Eye–nose separation / 1024.
    Ens,
    /// Eye separation / 1024.
    Es,
    /// Iris diameter (eyelid gap) / 1024.
    Irisd,
    /// 1e-5 rad (also used for ln(scale) by the head-scale extension).
    Au,
}

/// Channels are coded group by group; an unchanged group costs one cheap
/// flag in a P-frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Group {
    /// Head pose: roll, scale, translation, yaw, pitch.
    Head = 0,
    /// Lips and lip corners.
    Mouth = 1,
    /// Eyelids.
    Eyes = 2,
    /// Eyebrows.
    Brows = 3,
}

/// Number of [`Group`]s.
pub const NUM_GROUPS: usize = 4;

/// One codable channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel {
    /// FAP number (1..=68 MPEG-4, 69..=78 extension).
    pub fap: u8,
    /// MPEG-4 name (or our name for extensions).
    pub name: &'static str,
    /// Unit of the integer value.
    pub unit: Unit,
    /// Standard quantiser step (QP) in units.
    pub qp: u16,
    /// Largest |level| in an I-frame (quantised units).
    pub irange: u16,
    /// Largest |level| of a P-frame difference (quantised units).
    pub prange: u16,
    /// Coding group.
    pub group: Group,
}

const fn ch(
    fap: u8,
    name: &'static str,
    unit: Unit,
    qp: u16,
    irange: u16,
    prange: u16,
    group: Group,
) -> Channel {
    Channel { fap, name, unit, qp, irange, prange, group }
}

/// Every channel this codec can code, in the default coding order. QP and
/// I/P ranges of the MPEG-4 FAPs are the reference codec's (mpeg4-fap.md §3.2).
pub const CHANNELS: [Channel; 30] = [
    ch(50, "head_roll", Unit::Au, 170, 1860, 600, Group::Head),
    ch(71, "head_scale", Unit::Au, 170, 1860, 600, Group::Head),
    ch(69, "head_tx", Unit::Es, 1, 8191, 2047, Group::Head),
    ch(70, "head_ty", Unit::Es, 1, 8191, 2047, Group::Head),
    ch(49, "head_yaw", Unit::Au, 170, 1860, 600, Group::Head),
    ch(48, "head_pitch", Unit::Au, 170, 1860, 600, Group::Head),
    ch(51, "lower_t_midlip_o", Unit::Mns, 2, 600, 180, Group::Mouth),
    ch(52, "raise_b_midlip_o", Unit::Mns, 2, 1860, 600, Group::Mouth),
    ch(53, "stretch_l_cornerlip_o", Unit::Mw, 2, 600, 180, Group::Mouth),
    ch(54, "stretch_r_cornerlip_o", Unit::Mw, 2, 600, 180, Group::Mouth),
    ch(59, "raise_l_cornerlip_o", Unit::Mns, 2, 600, 180, Group::Mouth),
    ch(60, "raise_r_cornerlip_o", Unit::Mns, 2, 600, 180, Group::Mouth),
    ch(15, "shift_jaw", Unit::Mw, 1, 1080, 360, Group::Mouth),
    ch(72, "shift_t_midlip_o", Unit::Mw, 1, 1080, 360, Group::Mouth),
    ch(19, "close_t_l_eyelid", Unit::Irisd, 1, 1080, 600, Group::Eyes),
    ch(20, "close_t_r_eyelid", Unit::Irisd, 1, 1080, 600, Group::Eyes),
    ch(21, "close_b_l_eyelid", Unit::Irisd, 1, 600, 240, Group::Eyes),
    ch(22, "close_b_r_eyelid", Unit::Irisd, 1, 600, 240, Group::Eyes),
    ch(73, "shift_t_l_eyelid", Unit::Es, 1, 600, 240, Group::Eyes),
    ch(74, "shift_t_r_eyelid", Unit::Es, 1, 600, 240, Group::Eyes),
    ch(75, "shift_b_l_eyelid", Unit::Es, 1, 600, 240, Group::Eyes),
    ch(76, "shift_b_r_eyelid", Unit::Es, 1, 600, 240, Group::Eyes),
    ch(31, "raise_l_i_eyebrow", Unit::Ens, 2, 900, 360, Group::Brows),
    ch(32, "raise_r_i_eyebrow", Unit::Ens, 2, 900, 360, Group::Brows),
    ch(35, "raise_l_o_eyebrow", Unit::Ens, 2, 900, 360, Group::Brows),
    ch(36, "raise_r_o_eyebrow", Unit::Ens, 2, 900, 360, Group::Brows),
    ch(37, "squeeze_l_eyebrow", Unit::Es, 1, 900, 300, Group::Brows),
    ch(38, "squeeze_r_eyebrow", Unit::Es, 1, 900, 300, Group::Brows),
    ch(77, "shift_l_o_eyebrow", Unit::Es, 1, 900, 300, Group::Brows),
    ch(78, "shift_r_o_eyebrow", Unit::Es, 1, 900, 300, Group::Brows),
];

/// FAPs that are not coded but filled in from coded ones (see
/// [`FapFrame::fill_derived`]), so `.fap` players that read only the inner
/// lip or the mid-brow FAPs still move.
pub const DERIVED: [u8; 9] = [3, 4, 5, 6, 7, 12, 13, 33, 34];

/// Looks a channel up by FAP number.
pub fn channel(fap: u8) -> Option<&'static Channel> {
    CHANNELS.iter().find(|c| c.fap == fap)
}

/// MPEG-4 names of FAPs 1..=68 that we fill in or code (others: `None`).
pub fn fap_name(fap: u8) -> Option<&'static str> {
    if let Some(c) = channel(fap) {
        return Some(c.name);
    }
    Some(match fap {
        3 => "open_jaw",
        4 => "lower_t_midlip",
        5 => "raise_b_midlip",
        6 => "stretch_l_cornerlip",
        7 => "stretch_r_cornerlip",
        12 => "raise_l_cornerlip",
        13 => "raise_r_cornerlip",
        33 => "raise_l_m_eyebrow",
        34 => "raise_r_m_eyebrow",
        _ => return None,
    })
}

/// Decoded integer values of one frame, indexed by FAP number (slot 0 and
/// FAPs not carried are 0 = neutral). Integers, so every decoder (Rust or JS)
/// gets exactly the same frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FapFrame {
    /// `values[fap]`, in the channel's unit.
    pub values: [i32; FAP_SLOTS],
}

impl Default for FapFrame {
    fn default() -> Self {
        FapFrame { values: [0; FAP_SLOTS] }
    }
}

impl FapFrame {
    /// Value of FAP `fap` (0 when out of range).
    pub fn get(&self, fap: u8) -> i32 {
        self.values.get(usize::from(fap)).copied().unwrap_or(0)
    }

    /// Sets FAP `fap` (ignored when out of range).
    pub fn set(&mut self, fap: u8, v: i32) {
        if let Some(s) = self.values.get_mut(usize::from(fap)) {
            *s = v;
        }
    }

    /// Fills the [`DERIVED`] FAPs: inner-lip FAPs copy their outer twins (our
    /// inner lip points are not tracked and move with the outer lip), open_jaw
    /// is the downward part of the lower lip's motion, and the mid-brow is
    /// the mean of the inner and outer brow (floor division, integer-exact).
    pub fn fill_derived(&mut self) {
        let g = |f: u8| self.get(f);
        let lower = g(52);
        let (v51, v53, v54, v59, v60) = (g(51), g(53), g(54), g(59), g(60));
        let m33 = (i64::from(g(31)) + i64::from(g(35))).div_euclid(2) as i32;
        let m34 = (i64::from(g(32)) + i64::from(g(36))).div_euclid(2) as i32;
        // raise_b_midlip_o is in MNS with QP 2 while open_jaw is MNS too: the
        // same unit, so the value carries over unchanged (positive = down).
        self.set(3, lower.saturating_neg().max(0));
        self.set(4, v51);
        self.set(5, lower);
        self.set(6, v53);
        self.set(7, v54);
        self.set(12, v59);
        self.set(13, v60);
        self.set(33, m33);
        self.set(34, m34);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_consistent() {
        let mut seen = [false; FAP_SLOTS];
        for c in &CHANNELS {
            assert!((1..=MAX_FAP as u8).contains(&c.fap));
            assert!(!seen[usize::from(c.fap)], "duplicate {}", c.fap);
            seen[usize::from(c.fap)] = true;
            assert!(c.qp > 0 && c.irange >= c.prange && c.prange > 0);
            assert!(!DERIVED.contains(&c.fap));
        }
        for d in DERIVED {
            assert!(fap_name(d).is_some());
        }
    }

    #[test]
    fn derived_values() {
        let mut f = FapFrame::default();
        f.set(52, -300);
        f.set(31, 3);
        f.set(35, 4);
        f.set(32, -3);
        f.set(36, 0);
        f.fill_derived();
        assert_eq!(f.get(3), 300);
        assert_eq!(f.get(5), -300);
        assert_eq!(f.get(33), 3);
        assert_eq!(f.get(34), -2);
        f.set(52, 10);
        f.fill_derived();
        assert_eq!(f.get(3), 0);
    }
}
