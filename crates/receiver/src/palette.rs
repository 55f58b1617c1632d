//! The cartoon's colours taken from the keyframe: the sender's own skin,
//! lip, brow and hair tones instead of one stock face. `web/palette.js`
//! computes the same from the same samples (the browser's conformance test
//! holds the two within a few grey levels: JPEG decoders differ slightly).

use crate::model::{Mesh, Region};
use crate::render::{Texture, region_colour};
use fap::Point;

/// Regions in the order of [`Palette::colours`] (the browser's `Region`).
pub const REGIONS: [Region; 8] = [
    Region::Background,
    Region::Skin,
    Region::Nose,
    Region::UpperLip,
    Region::LowerLip,
    Region::MouthInside,
    Region::EyeWhite,
    Region::Brow,
];

/// One colour per region for the cartoon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Palette {
    /// Indexed as [`REGIONS`].
    pub colours: [[u8; 3]; 8],
}

impl Default for Palette {
    /// The stock colours, for a stream without a keyframe.
    fn default() -> Self {
        Palette { colours: REGIONS.map(region_colour) }
    }
}

impl Palette {
    /// The colour of region `r`.
    pub fn colour(&self, r: Region) -> [u8; 3] {
        self.colours[REGIONS.iter().position(|&q| q == r).unwrap_or(0)]
    }

    /// Tones sampled from `keyframe` (a frame-size texture) under the
    /// `neutral` mesh: each of skin, nose, lips and brows is the mean of
    /// four samples per triangle of it (the centroid and half-way from it
    /// to each corner, clear of the region's edges); the background is the
    /// hair's: the triangles that touch the head ring above the eyes. The
    /// mouth's inside and the eye whites keep their stock colours (a
    /// closed mouth and a lid have no such texture). A region with no
    /// samples keeps its stock colour.
    pub fn from_keyframe(neutral: &Mesh, keyframe: &Texture) -> Palette {
        let mesh = if (keyframe.width(), keyframe.height()) == (neutral.width, neutral.height) {
            neutral.clone()
        } else {
            neutral.scaled(keyframe.width(), keyframe.height())
        };
        let topo = &mesh.topology;
        let eye_line = mesh.irises[0].centre[1].min(mesh.irises[1].centre[1]);
        let mut sums = [[0f64; 4]; 8];
        for (t, &region) in topo.triangles.iter().zip(&topo.regions) {
            let v: [Point; 3] = t.map(|i| mesh.vertices[usize::from(i)]);
            let c = [(v[0][0] + v[1][0] + v[2][0]) / 3.0, (v[0][1] + v[1][1] + v[2][1]) / 3.0];
            let wanted = match region {
                Region::Skin | Region::Nose | Region::UpperLip | Region::LowerLip | Region::Brow => true,
                Region::Background => {
                    c[1] < eye_line && t.iter().any(|&i| topo.labels[usize::from(i)].starts_with("ring"))
                }
                Region::MouthInside | Region::EyeWhite => false,
            };
            if !wanted {
                continue;
            }
            let k = REGIONS.iter().position(|&q| q == region).unwrap_or(0);
            let points = [c, mid(c, v[0]), mid(c, v[1]), mid(c, v[2])];
            for p in points {
                let s = keyframe.sample(p[0], p[1]);
                for ch in 0..3 {
                    sums[k][ch] += f64::from(s[ch]);
                }
                sums[k][3] += 1.0;
            }
        }
        let mut out = Palette::default();
        for (k, s) in sums.iter().enumerate() {
            if s[3] > 0.0 {
                out.colours[k] = [0, 1, 2].map(|ch| (s[ch] / s[3]).round().clamp(0.0, 255.0) as u8);
            }
        }
        out
    }
}

fn mid(a: Point, b: Point) -> Point {
    [(a[0] + b[0]) * 0.5, (a[1] + b[1]) * 0.5]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FaceModel, Mode};

    #[test]
    fn the_tones_come_from_the_picture_under_each_region() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam");
        let t =
            fap::Tracks::from_json(&std::fs::read_to_string(format!("{dir}/fcp_gt.json")).unwrap()).unwrap();
        let model = FaceModel::from_neutral(&t.frames[0], 640, 490, Mode::Independent).unwrap();
        // A picture that is one colour above the eyes and another below.
        let eye_y = model.neutral_mesh().irises[0].centre[1].min(model.neutral_mesh().irises[1].centre[1]);
        let img = image::RgbImage::from_fn(640, 490, |_, y| {
            if (y as f32) < eye_y - 40.0 { image::Rgb([90, 60, 30]) } else { image::Rgb([200, 150, 120]) }
        });
        let p = Palette::from_keyframe(
            model.neutral_mesh(),
            &Texture::from_image(&image::DynamicImage::ImageRgb8(img)),
        );
        assert_eq!(p.colour(Region::UpperLip), [200, 150, 120]);
        assert!(p.colour(Region::Skin)[2] > 90, "skin {:?}", p.colour(Region::Skin));
        let hair = p.colour(Region::Background);
        assert!(hair[0] < 145 && hair[2] < 75, "hair from above the forehead: {hair:?}");
        assert_eq!(p.colour(Region::MouthInside), region_colour(Region::MouthInside));
        assert_eq!(Palette::default().colour(Region::Brow), region_colour(Region::Brow));
    }
}
