//! The automatic initialisation on frame 1 of every clip in ../shared/data
//! (whatever the folders hold): one face found, the 29 points fitted within
//! 8 % IOD of the reference. The shipped model was trained on the
//! clips and the London Set (0.19–0.91 % IOD on the clips, 2026-12-25), but a clip added later is a face it has
//! not seen (held out, frame 1 reached 3.4 % on a real face and 7.2 % on an
//! unseen synthetic one), so the bound is loose: this guards against a
//! broken detector, model or fit, not accuracy. The held-out figures are
//! `salam init-eval`'s (README). Skips with a reason when ../shared is missing; CI fails.

use fap::schema::iod;
use std::path::Path;

#[test]
fn every_clip_frame_1_is_found_and_fitted() {
    let data = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data"));
    if !data.is_dir() {
        assert!(std::env::var_os("CI").is_none(), "{} is missing (CI needs it)", data.display());
        eprintln!("skipping: {} is missing", data.display());
        return;
    }
    let clips = train::clips::list(data).unwrap();
    assert!(!clips.is_empty(), "no clips under {}", data.display());
    for (c, _) in &clips {
        let frame = c.frame(0).unwrap();
        let p = sender::auto_init(&frame, None).unwrap_or_else(|e| panic!("{}: {e}", c.name));
        let r = c.reference.frames[0].unwrap();
        let e: f32 =
            p.iter().zip(&r).map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])).sum::<f32>() / (29.0 * iod(&r));
        eprintln!("{}: frame 1 auto init {:.2} % IOD", c.name, 100.0 * e);
        assert!(e < 0.08, "{}: frame 1 auto init {:.1} % IOD from the reference", c.name, 100.0 * e);
    }
}
