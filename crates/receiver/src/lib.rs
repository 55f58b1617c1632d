//! Salam receiver: the deformable 2-D triangle face model (mouth, eyes,
//! eyebrows, outline; the jaw follows the lower lip), animated from FCPs and
//! rendered on the CPU, as a cartoon or texture-mapped from a keyframe.
//!
//! ```no_run
//! # fn demo(first: &fap::FcpSet, now: &fap::FcpSet) -> Result<(), receiver::ModelError> {
//! use receiver::{FaceModel, Mode, render};
//! let model = FaceModel::from_neutral(first, 640, 490, Mode::Independent)?;
//! let mesh = model.pose(now);
//! let img = render::cartoon(&mesh, 640, 490, &render::RenderOptions::default());
//! # let _ = img; Ok(()) }
//! ```

pub mod bank;
pub mod geom;
pub mod metrics;
pub mod model;
pub mod palette;
pub mod player;
pub mod raster;
pub mod render;
pub mod triangulate;

pub use bank::Bank;
pub use model::{FaceModel, Iris, Mesh, Mode, ModelError, Region, Topology, VertexRule};
pub use player::{Player, PlayerError};
pub use render::{RenderOptions, Texture};
