//! What the integration tests share.

/// The bundled sample's ground truth (`data/sample/speech_salam`).
pub fn sample() -> Vec<fap::FcpSet> {
    fap::Tracks::from_json(include_str!("../../../../data/sample/speech_salam/fcp_gt.json"))
        .expect("bundled sample parses")
        .frames
}
