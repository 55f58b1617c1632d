//! The evaluation behind `salam eval` (and the shared parts of `salam bench
//! fidelity` and `bench wire`): what a codec user needs to trust the numbers
//! — tracking accuracy, rates, rate–distortion, rendering fidelity and the
//! H.264 baseline — as `report.json` (keys in `proto/REPORT.md`) and a
//! self-contained `report.html`.

pub mod coding;
pub mod fidelity;
pub mod h264;
pub mod html;
pub mod plots;
pub mod report;
pub mod run;
pub mod sequence;
pub mod strip;
