//! The `fcp29` point schema: ids, names, regions and the iBUG-68 mapping.
//!
//! The schema file (`fcp_schema.json`, copied from the shared data set) is part
//! of the product: it is embedded here so that every binary agrees on it and
//! so a user with any 68-point detector can initialise the tracker.

use serde::Deserialize;
use std::sync::OnceLock;

/// Number of FCPs in the `fcp29` schema.
pub const NUM_FCP: usize = 29;

/// A point in pixels: x right, y down, origin at the centre of the top-left pixel.
pub type Point = [f32; 2];

/// All 29 FCPs of one frame, indexed by `id - 1`.
pub type FcpSet = [Point; NUM_FCP];

/// The embedded schema text, byte for byte the shared `fcp_schema.json`.
pub const SCHEMA_JSON: &str = include_str!("../fcp_schema.json");

/// Which facial feature a point belongs to; regions are scored separately
/// because a tracker can be good on one and bad on another.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Region {
    /// Lips and mouth corners.
    Mouth,
    /// Eyelids and eye corners.
    Eye,
    /// Eyebrows.
    Brow,
    /// Face outline (jaw) and nose bridge.
    Outline,
    /// Nose tip.
    Nose,
}

/// One point of the schema.
#[derive(Debug, Clone, Deserialize)]
pub struct FcpInfo {
    /// 1-based id, as used in every JSON file.
    pub id: u8,
    /// Stable name, e.g. `mouth_corner_right` (subject's right).
    pub name: String,
    /// Facial region.
    pub region: Region,
    /// Followed frame to frame; the others are marked on frame 1 only and
    /// give model dimensions (the tracker still outputs them every frame).
    pub tracked: bool,
    /// 0-based iBUG-68 indices whose mean is this point.
    pub ibug68: Vec<usize>,
}

#[derive(Debug, Deserialize)]
struct SchemaFile {
    name: String,
    reference_point: u8,
    points: Vec<FcpInfo>,
}

/// The parsed `fcp29` schema.
#[derive(Debug)]
pub struct Schema {
    /// Schema name, `fcp29`.
    pub name: String,
    /// The point positions are normalised by (the nose tip, 22).
    pub reference_point: u8,
    /// Points in id order: `points[i].id == i + 1`.
    pub points: Vec<FcpInfo>,
}

impl Schema {
    /// The embedded schema, parsed once.
    pub fn get() -> &'static Schema {
        static SCHEMA: OnceLock<Schema> = OnceLock::new();
        SCHEMA.get_or_init(|| {
            // The text is compiled in and checked by a unit test, so failing
            // here is a build defect, not a user error.
            let f: SchemaFile = serde_json::from_str(SCHEMA_JSON).expect("embedded fcp_schema.json is valid");
            let mut points = f.points;
            points.sort_by_key(|p| p.id);
            Schema { name: f.name, reference_point: f.reference_point, points }
        })
    }

    /// Info for a 1-based id; `None` outside 1..=29.
    pub fn point(&self, id: u8) -> Option<&FcpInfo> {
        self.points.get(usize::from(id).checked_sub(1)?)
    }

    /// Converts one frame of 68 iBUG landmarks (0-based order) into FCPs: each
    /// FCP is the mean of the landmarks the schema lists for it.
    pub fn from_ibug68(&self, lm: &[Point; 68]) -> FcpSet {
        let mut out = [[0.0; 2]; NUM_FCP];
        for (o, p) in out.iter_mut().zip(&self.points) {
            let n = p.ibug68.len() as f32;
            let (sx, sy) = p.ibug68.iter().fold((0.0, 0.0), |(sx, sy), &i| (sx + lm[i][0], sy + lm[i][1]));
            *o = [sx / n, sy / n];
        }
        out
    }

    /// 0-based indices of the points followed frame to frame.
    pub fn tracked_indices(&self) -> Vec<usize> {
        self.points.iter().filter(|p| p.tracked).map(|p| usize::from(p.id) - 1).collect()
    }
}

/// 0-based index of a 1-based FCP id, for readable code (`fcp(22)` = nose tip).
pub const fn fcp(id: usize) -> usize {
    id - 1
}

/// Inter-ocular distance between the outer eye corners (points 9 and 27):
/// the normaliser of every error we report.
pub fn iod(p: &FcpSet) -> f32 {
    let a = p[fcp(9)];
    let b = p[fcp(27)];
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_schema_has_29_points_in_order() {
        let s = Schema::get();
        assert_eq!(s.name, "fcp29");
        assert_eq!(s.points.len(), NUM_FCP);
        for (i, p) in s.points.iter().enumerate() {
            assert_eq!(usize::from(p.id), i + 1);
            assert!(!p.ibug68.is_empty() && p.ibug68.iter().all(|&k| k < 68));
        }
        assert_eq!(s.point(22).map(|p| p.name.as_str()), Some("nose_tip"));
        assert!(s.point(0).is_none() && s.point(30).is_none());
        assert_eq!(s.tracked_indices().len(), 13);
    }

    #[test]
    fn ibug_mapping_takes_means() {
        let mut lm = [[0.0f32; 2]; 68];
        for (i, p) in lm.iter_mut().enumerate() {
            *p = [i as f32, 2.0 * i as f32];
        }
        let f = Schema::get().from_ibug68(&lm);
        assert_eq!(f[fcp(1)], [51.0, 102.0]);
        assert_eq!(f[fcp(6)], [37.5, 75.0]);
    }
}
