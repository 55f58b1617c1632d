//! Salam's offline tools, kept out of the crate a call runs (`sender`):
//! training the automatic start ([`face`], [`pdm`], [`sdm`]), the tuning
//! split's two halves of the shared clips ([`clips`]), and tracking accuracy
//! against references ([`eval`]). `salam init-eval`, `salam eval` and the
//! tracker's accuracy tests use them; `salam send` never does.

pub mod clips;
pub mod eval;
pub mod face;
pub mod pdm;
pub mod sdm;
pub mod track;
