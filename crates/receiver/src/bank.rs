//! The patch bank (issue 29, `proto/SPEC.md` §4.8): appearance patches of
//! the mouth and the eyes taken from the person, each at one FAP state. In
//! texture mode the renderer draws, per region, the patch whose state is
//! nearest the current frame's, warped by the mesh from the pose it was taken
//! at to the current one (Cosatto and Graf's sample-based mouths); frame 1's
//! keyframe is the neutral sample and wins when it is nearest.
//!
//! The sender runs the same code on what it sends (`sender::patches`), so
//! both ends pick the same patch for every frame.

use crate::model::{FaceModel, Mesh, Region};
use crate::render::{Overlay, Texture};
use fap::faps::FapFrame;
use fap::mapping::NeutralModel;
use fap::packet::PacketError;
use fap::patch::{BANK_SLOTS, Patch, PatchRegion};
use fap::{FcpSet, Point};
use image::{DynamicImage, GrayImage};

/// FCP ids (1-based) whose head-relative positions say how a region looks:
/// nearness between two states is their mean distance in pixels.
pub fn region_fcps(r: PatchRegion) -> &'static [usize] {
    match r {
        PatchRegion::Mouth => &[1, 2, 3, 4, 5, 23],
        PatchRegion::RightEye => &[6, 7],
        PatchRegion::LeftEye => &[24, 25],
    }
}

/// Which triangles of `model` each region's patches draw: the lips and the
/// mouth's inside; an eye's opening and the ring of lid triangles sharing an
/// edge with it (a closed lid covers the opening).
pub fn region_triangles(model: &FaceModel) -> [Vec<bool>; 3] {
    let topo = model.topology();
    let neutral = model.neutral_mesh();
    let n = model.neutral_fcps();
    let bridge_x = n[20][0];
    let mouth: Vec<bool> = topo
        .regions
        .iter()
        .map(|r| matches!(r, Region::UpperLip | Region::LowerLip | Region::MouthInside))
        .collect();
    let centre = |t: &[u16; 3]| t.iter().map(|&i| neutral.vertices[usize::from(i)][0]).sum::<f32>() / 3.0;
    let eye = |right: bool| -> Vec<bool> {
        let open: Vec<bool> = topo
            .triangles
            .iter()
            .zip(&topo.regions)
            .map(|(t, r)| *r == Region::EyeWhite && (centre(t) < bridge_x) == right)
            .collect();
        let mut ring = vec![false; topo.rules.len()];
        for (t, _) in topo.triangles.iter().zip(&open).filter(|(_, o)| **o) {
            for &i in t {
                ring[usize::from(i)] = true;
            }
        }
        topo.triangles
            .iter()
            .zip(&topo.regions)
            .zip(&open)
            .map(|((t, r), &o)| {
                o || (*r == Region::Skin
                    && t.iter().filter(|&&i| ring[usize::from(i)]).count() >= 2
                    && (centre(t) < bridge_x) == right)
            })
            .collect()
    };
    [mouth, eye(true), eye(false)]
}

/// `fcps` with the head motion the model sees in them undone: the face's
/// own normalised coordinates, where patches are compared and taken.
pub fn normalised(model: &FaceModel, fcps: &FcpSet) -> FcpSet {
    let sim = model.head_motion(fcps);
    fcps.map(|p| sim.invert(p))
}

/// Mean distance (px) between two normalised states on a region's points.
pub fn distance(r: PatchRegion, a: &FcpSet, b: &FcpSet) -> f32 {
    let ids = region_fcps(r);
    ids.iter().map(|&i| (a[i - 1][0] - b[i - 1][0]).hypot(a[i - 1][1] - b[i - 1][1])).sum::<f32>()
        / ids.len() as f32
}

/// The FCPs of a patch's state: its listed FAP values, the head at rest.
pub fn key_fcps(neutral: &NeutralModel, key: &[(u8, i32)]) -> FcpSet {
    let mut f = FapFrame::default();
    for &(fap, v) in key {
        if let Some(slot) = f.values.get_mut(usize::from(fap)) {
            *slot = v;
        }
    }
    neutral.faps_to_fcps(&f)
}

/// Where each vertex of `mesh` (normalised frame px) falls in a patch's
/// sample grid (SPEC §4.8: sample i is at `origin + (i + ½)·pitch/4 − ½`).
pub fn grid_coords(mesh: &Mesh, origin: [i32; 2], pitch: u8) -> Vec<Point> {
    let k = 4.0 / f32::from(pitch.max(1));
    let o = [origin[0] as f32, origin[1] as f32];
    mesh.vertices.iter().map(|v| [(v[0] + 0.5 - o[0]) * k - 0.5, (v[1] + 0.5 - o[1]) * k - 0.5]).collect()
}

/// A patch is drawn only while its state is within this share of the
/// inter-ocular distance of the current one (mean over the region's points):
/// further away, its warp stretches a smaller mouth over a larger one and the
/// keyframe with the painted cavity is the better guess. Chosen on the tuning
/// clips (docs/patches.md).
pub const FIT_IOD: f32 = 0.06;

struct Entry {
    patch: Patch,
    texture: Texture,
    coords: Vec<Point>,
    shape: FcpSet,
}

/// A receiver's bank: the last patch of every slot, ready to draw.
pub struct Bank {
    slots: Vec<Option<Entry>>,
    triangles: [Vec<bool>; 3],
    neutral_shape: FcpSet,
    /// [`FIT_IOD`] in this face's pixels.
    fit: f32,
}

impl std::fmt::Debug for Bank {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Bank({} patches)", self.len())
    }
}

impl Clone for Bank {
    fn clone(&self) -> Self {
        Bank {
            slots: self
                .slots
                .iter()
                .map(|e| {
                    e.as_ref().map(|e| Entry {
                        patch: e.patch.clone(),
                        texture: e.texture.clone(),
                        coords: e.coords.clone(),
                        shape: e.shape,
                    })
                })
                .collect(),
            triangles: self.triangles.clone(),
            neutral_shape: self.neutral_shape,
            fit: self.fit,
        }
    }
}

impl Bank {
    /// An empty bank for `model`'s stream.
    pub fn new(model: &FaceModel) -> Bank {
        Bank {
            slots: (0..BANK_SLOTS).map(|_| None).collect(),
            triangles: region_triangles(model),
            neutral_shape: normalised(model, model.neutral_fcps()),
            fit: FIT_IOD * fap::schema::iod(model.neutral_fcps()),
        }
    }

    /// Patches held.
    pub fn len(&self) -> usize {
        self.slots.iter().flatten().count()
    }

    /// No patch held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Forgets every patch (a new stream header).
    pub fn clear(&mut self) {
        self.slots.iter_mut().for_each(|s| *s = None);
    }

    /// Stores `p` in its slot (decoding its samples); on error the bank is
    /// unchanged.
    pub fn add(&mut self, p: Patch, model: &FaceModel, neutral: &NeutralModel) -> Result<(), PacketError> {
        let px = p.pixels()?;
        let img = GrayImage::from_raw(u32::from(p.size[0]), u32::from(p.size[1]), px)
            .ok_or_else(|| PacketError::Invalid("patch size".into()))?;
        let fcps = key_fcps(neutral, &p.key);
        let mesh = model.pose(&fcps);
        let entry = Entry {
            texture: Texture::from_image(&DynamicImage::ImageLuma8(img)),
            coords: grid_coords(&mesh, p.origin, p.pitch),
            shape: normalised(model, &fcps),
            patch: p,
        };
        let slot = usize::from(entry.patch.slot);
        if let Some(s) = self.slots.get_mut(slot) {
            *s = Some(entry);
        }
        Ok(())
    }

    /// Whether a patch taken at `shape` could ever be drawn instead of
    /// frame 1: the state is at least [`FIT_IOD`] away from the neutral one
    /// (nearer, an error is lighting or pose, which no patch of it fixes).
    pub fn away_from_neutral(&self, r: PatchRegion, shape: &FcpSet) -> bool {
        distance(r, shape, &self.neutral_shape) >= self.fit
    }

    /// The patch of region `r` nearest the normalised state `shape`, with its
    /// distance, unless frame 1 (the keyframe) is at least as near or the
    /// nearest is further than [`FIT_IOD`].
    pub fn nearest(&self, r: PatchRegion, shape: &FcpSet) -> Option<(&Patch, f32)> {
        let base = distance(r, shape, &self.neutral_shape);
        self.slots
            .iter()
            .flatten()
            .filter(|e| e.patch.region == r)
            .map(|e| (e, distance(r, shape, &e.shape)))
            .filter(|(_, d)| *d < base && *d <= self.fit)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(e, d)| (&e.patch, d))
    }

    /// What to draw over the keyframe for a frame with these FCPs: per
    /// region, the nearest patch (none where the keyframe is nearest).
    pub fn overlays<'a>(&'a self, model: &FaceModel, fcps: &FcpSet) -> Vec<Overlay<'a>> {
        let shape = normalised(model, fcps);
        PatchRegion::ALL
            .iter()
            .filter_map(|&r| {
                let (p, _) = self.nearest(r, &shape)?;
                let e = self.slots.get(usize::from(p.slot))?.as_ref()?;
                Some(Overlay {
                    texture: &e.texture,
                    coords: &e.coords,
                    triangles: &self.triangles[r as usize],
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Mode;

    fn sample() -> fap::Tracks {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam");
        fap::Tracks::from_json(&std::fs::read_to_string(format!("{dir}/fcp_gt.json")).unwrap()).unwrap()
    }

    #[test]
    fn regions_are_disjoint_and_not_empty() {
        let t = sample();
        let model = FaceModel::from_neutral(&t.frames[0], 640, 490, Mode::Independent).unwrap();
        let [m, r, l] = region_triangles(&model);
        for (name, v) in [("mouth", &m), ("right", &r), ("left", &l)] {
            assert!(v.iter().any(|&b| b), "{name}");
        }
        assert!(m.iter().zip(&r).zip(&l).all(|((a, b), c)| u8::from(*a) + u8::from(*b) + u8::from(*c) <= 1));
    }

    #[test]
    fn the_nearest_patch_wins_and_the_keyframe_when_it_is_nearer() {
        let t = sample();
        let model = FaceModel::from_neutral(&t.frames[0], 640, 490, Mode::Independent).unwrap();
        let neutral = NeutralModel::for_stream(&t.frames[0]);
        let mut bank = Bank::new(&model);
        let open = |v: i32| vec![(52, v)];
        let mk =
            |slot, v| Patch::code(slot, PatchRegion::Mouth, 0, open(v), [250, 280], [8, 6], 16, 8, &[80; 48]);
        bank.add(mk(0, -400).unwrap(), &model, &neutral).unwrap();
        bank.add(mk(1, -900).unwrap(), &model, &neutral).unwrap();
        assert_eq!(bank.len(), 2);
        let at = |v| normalised(&model, &key_fcps(&neutral, &open(v)));
        assert_eq!(bank.nearest(PatchRegion::Mouth, &at(-450)).map(|p| p.0.slot), Some(0));
        assert_eq!(bank.nearest(PatchRegion::Mouth, &at(-1000)).map(|p| p.0.slot), Some(1));
        assert_eq!(bank.nearest(PatchRegion::Mouth, &at(-50)).map(|p| p.0.slot), None, "frame 1 is nearer");
        assert_eq!(bank.nearest(PatchRegion::LeftEye, &at(-900)), None);
        assert_eq!(bank.overlays(&model, &key_fcps(&neutral, &open(-900))).len(), 1);
        bank.clear();
        assert!(bank.is_empty());
    }
}
