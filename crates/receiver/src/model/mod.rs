//! The deformable 2-D face model of the seed paper's section IV, extended to
//! both halves of the face: a mouth, two eyes with irises, two brows, a nose
//! and the face outline (whose jaw follows the lower lip), sitting in a skin
//! and background mesh that covers the whole frame so texture mode can move
//! the whole head.
//!
//! Every vertex follows one [`VertexRule`]. Rigid head motion (a similarity
//! estimated from the nose tip and the lower eyelids) is factored out first,
//! so the feature rules are written in the neutral (first-frame) frame; the
//! vertices tied to tracked FCPs are then set to those FCPs exactly.

use crate::geom::{self, Similarity, add, cross3, dot, inside_polygon, len, lerp, scale, sub, unit_or};
use crate::triangulate::{self, TriangulateError};
use fap::schema::fcp;
use fap::{FcpSet, Point};
use std::sync::Arc;
use thiserror::Error;

mod fold;
mod pose;
mod topology;

pub use fold::MIN_AREA2;

/// Why a model could not be built from a first frame.
#[derive(Debug, Error)]
pub enum ModelError {
    /// The first-frame points are degenerate (coincident, non-finite...).
    #[error("first-frame FCPs are degenerate: {0}")]
    Degenerate(&'static str),
    /// The neutral points do not make a valid triangulation.
    #[error("cannot triangulate the neutral face ({0:?}); are the first-frame FCPs plausible?")]
    Triangulation(TriangulateError),
    /// Frame size is zero or absurd.
    #[error("bad frame size {0}x{1}")]
    FrameSize(u32, u32),
}

/// How the two halves of the face are driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// Each half follows its own tracked points (a wink stays a wink).
    #[default]
    Independent,
    /// The paper's model: the subject's left half mirrors the motion of the
    /// right half (points 3, 6, 7, 10, 11 drive 23, 24, 25, 28, 29).
    Mirrored,
}

/// What a triangle depicts; the cartoon renderer colours by it and texture
/// mode paints [`Region::MouthInside`] as a cavity (it has no texture in a
/// closed-mouth keyframe).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Region {
    /// Outside the face outline (hair, neck, backdrop).
    Background,
    /// Face skin.
    Skin,
    /// The nose patch between the bridge, the wings and the tip.
    Nose,
    /// Upper lip.
    UpperLip,
    /// Lower lip.
    LowerLip,
    /// Between the inner lip contours (dark when the mouth opens).
    MouthInside,
    /// Between the eyelids (the iris is shaded inside it).
    EyeWhite,
    /// Eyebrow band.
    Brow,
}

/// How a vertex moves; public so tests and tools can check the contract.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VertexRule {
    /// Equal to FCP `index` (0-based) every frame.
    Tied(usize),
    /// Placed by a feature rule from the tracked points and first-frame
    /// features (lip contours, eyelid curves, brow band, nose wings).
    Feature,
    /// Skin, outline and head ring: rigid head motion plus a smooth share
    /// of nearby feature motion and of the jaw.
    Field,
    /// Moves rigidly with the head (eye corners, nose bridge).
    Rigid,
    /// Fixed to the frame (the border ring: the background stays put).
    Fixed,
}

/// The fixed connectivity of a model: shared by every posed [`Mesh`].
#[derive(Debug, Clone)]
pub struct Topology {
    /// Triangles as vertex indices, oriented so that [`geom::cross3`] is
    /// positive on the neutral face (a flip shows up as a sign change).
    pub triangles: Vec<[u16; 3]>,
    /// Region of each triangle.
    pub regions: Vec<Region>,
    /// Motion rule of each vertex.
    pub rules: Vec<VertexRule>,
    /// Short human-readable vertex names (for the documentation picture).
    pub labels: Vec<String>,
    /// Per-vertex shading factor in 0..1 for the cartoon (darker to the rim).
    pub shade: Vec<f32>,
}

/// One iris: a disc shaded inside the eye-white triangles, so the lids clip
/// it and a blink hides it with no extra geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iris {
    /// Centre in pixels.
    pub centre: Point,
    /// Radius in pixels (a quarter of the eye width: iris width = EW / 2).
    pub radius: f32,
}

/// A posed model: vertex positions in pixels of a `width` x `height` frame.
#[derive(Debug, Clone)]
pub struct Mesh {
    /// Vertex positions.
    pub vertices: Vec<Point>,
    /// Connectivity, regions and rules.
    pub topology: Arc<Topology>,
    /// Frame width the positions refer to.
    pub width: u32,
    /// Frame height the positions refer to.
    pub height: u32,
    /// Subject's right and left iris.
    pub irises: [Iris; 2],
}

impl Mesh {
    /// The same mesh in a frame of another size (for `--size`).
    pub fn scaled(&self, width: u32, height: u32) -> Mesh {
        let sx = width as f32 / self.width.max(1) as f32;
        let sy = height as f32 / self.height.max(1) as f32;
        let f = |p: Point| [(p[0] + 0.5) * sx - 0.5, (p[1] + 0.5) * sy - 0.5];
        Mesh {
            vertices: self.vertices.iter().map(|&p| f(p)).collect(),
            topology: self.topology.clone(),
            width,
            height,
            irises: self.irises.map(|i| Iris { centre: f(i.centre), radius: i.radius * (sx * sy).sqrt() }),
        }
    }

    /// Signed doubled areas of all triangles (> 0: unflipped).
    pub fn signed_areas(&self) -> Vec<f32> {
        let v = &self.vertices;
        self.topology
            .triangles
            .iter()
            .map(|t| cross3(v[usize::from(t[0])], v[usize::from(t[1])], v[usize::from(t[2])]))
            .collect()
    }
}

/// Per-side FCP indices: upper lid, lower lid, inner and outer eye corner,
/// brow inner and outer end.
struct Side {
    upper: usize,
    lower: usize,
    inner: usize,
    outer: usize,
    brow_in: usize,
    brow_out: usize,
    tag: char,
}

const SIDES: [Side; 2] = [
    Side {
        upper: fcp(6),
        lower: fcp(7),
        inner: fcp(8),
        outer: fcp(9),
        brow_in: fcp(10),
        brow_out: fcp(11),
        tag: 'r',
    },
    Side {
        upper: fcp(24),
        lower: fcp(25),
        inner: fcp(26),
        outer: fcp(27),
        brow_in: fcp(28),
        brow_out: fcp(29),
        tag: 'l',
    },
];

/// Points whose motion spreads into the skin around them.
const CONTROLS: [usize; 13] = [
    fcp(1),
    fcp(2),
    fcp(3),
    fcp(23),
    fcp(6),
    fcp(7),
    fcp(24),
    fcp(25),
    fcp(10),
    fcp(11),
    fcp(28),
    fcp(29),
    fcp(22),
];

/// First-frame features (the paper's MW, UL, LL, EW, EH, EBW, EBH...).
#[derive(Debug, Clone)]
struct Features {
    /// Upper / lower lip thickness at the centre (UL = |1-4|, LL = |5-2|).
    ul: f32,
    ll: f32,
    /// Brow band thickness and arch height, as fractions of EBW.
    brow_thick: [f32; 2],
    brow_arch: f32,
    /// Neutral nose wings relative to the nose tip.
    wings: [Point; 2],
    /// Least gap between the inner lip contours, so the mouth inside never
    /// has zero area (a closed mouth is a hairline, not a fold).
    lip_gap: f32,
}

/// Everything `pose` needs beyond the topology.
#[derive(Debug, Clone)]
struct Motion {
    /// Neutral position of every vertex (image pixels of the first frame).
    neutral: Vec<Point>,
    /// Field vertices: (vertex, jaw weight, control weights).
    field: Vec<(usize, f32, [f32; CONTROLS.len()])>,
    /// Number of feature vertices (they come first).
    n_feature: usize,
    /// The head-ring vertices and the outline vertex each one rides on.
    ring: Vec<(usize, usize)>,
    /// The face outline (kept inside the frame, inside the ring).
    outline: Vec<usize>,
    /// Per vertex, the FCPs (bit `j` for index `j`) whose motion moves it:
    /// what a local correction of a fold has to blend.
    drivers: Vec<u32>,
    /// Per vertex, its neighbours in the mesh (for untangling skin).
    neighbours: Vec<Vec<u16>>,
}

/// How far inside the frame the head ring stays.
fn ring_margin(width: u32, height: u32) -> f32 {
    (0.04 * width.min(height) as f32).max(6.0)
}

/// The face model built from a neutral first frame.
#[derive(Debug, Clone)]
pub struct FaceModel {
    mode: Mode,
    neutral_fcp: FcpSet,
    width: u32,
    height: u32,
    features: Features,
    topology: Arc<Topology>,
    motion: Motion,
    /// Neutral head axes: x from the right to the left outer eye corner.
    ex: Point,
    iris_neutral: [Iris; 2],
    neutral_mesh: Mesh,
    /// Interocular distance of the first frame: the unit of every
    /// plausibility rule in [`FaceModel::sanitise`].
    iod: f32,
}

impl FaceModel {
    /// The connectivity shared by every pose.
    pub fn topology(&self) -> &Arc<Topology> {
        &self.topology
    }

    /// The mesh of the first frame: the texture coordinates of texture mode.
    pub fn neutral_mesh(&self) -> &Mesh {
        &self.neutral_mesh
    }

    /// The driving mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The first-frame FCPs the model was built from.
    pub fn neutral_fcps(&self) -> &FcpSet {
        &self.neutral_fcp
    }
}
