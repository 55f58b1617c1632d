//! Initial FCPs: `fcp_init.json` (schema `fcp29`), an iBUG-68 `.pts` file, or
//! a 68-point JSON (`landmarks_ref.json` frame 1, or `{"points": 68 × [x,y]}`),
//! so users with any 68-point detector can start the tracker.

use fap::schema::{FcpSet, NUM_FCP, Point, Schema};
use std::path::{Path, PathBuf};

/// Why an init file was rejected; names the file.
#[derive(Debug, thiserror::Error)]
pub enum InitError {
    /// Cannot read the file.
    #[error("{path}: cannot read: {msg}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS message.
        msg: String,
    },
    /// The content is not one of the accepted layouts, or a point is bad.
    #[error("{path}: {msg}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
}

/// Loads and validates the initial FCPs for a `width`×`height` frame: all 29
/// ids, finite, inside the frame.
pub fn load_init(path: &Path, width: usize, height: usize) -> Result<FcpSet, InitError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| InitError::Read { path: path.into(), msg: e.to_string() })?;
    let bad = |msg: String| InitError::Invalid { path: path.into(), msg };
    let pts = if text.trim_start().starts_with('{') {
        parse_json(&text).map_err(bad)?
    } else {
        parse_pts(&text).map_err(bad)?
    };
    validate(&pts, width, height).map_err(|msg| InitError::Invalid { path: path.into(), msg })?;
    Ok(pts)
}

/// Checks every point is finite and inside the frame (pixel centres run from
/// 0 to size-1; half a pixel of slack for the pixel's own extent).
pub fn validate(p: &FcpSet, width: usize, height: usize) -> Result<(), String> {
    for (i, q) in p.iter().enumerate() {
        if !q[0].is_finite() || !q[1].is_finite() {
            return Err(format!("point {}: not finite", i + 1));
        }
        if q[0] < -0.5 || q[1] < -0.5 || q[0] > width as f32 - 0.5 || q[1] > height as f32 - 0.5 {
            return Err(format!(
                "point {} at ({}, {}) is outside the {width}x{height} frame",
                i + 1,
                q[0],
                q[1]
            ));
        }
    }
    Ok(())
}

/// The `fcp_init.json` layout (`{"schema":"fcp29","frame":1,"points":{…}}`)
/// for points found automatically or corrected by hand, so they load back
/// through [`load_init`] like any marked file.
pub fn to_fcp29_json(p: &FcpSet) -> String {
    serde_json::json!({"schema": "fcp29", "frame": 1, "points": fap::tracks::points_to_map(p)}).to_string()
}

fn parse_json(text: &str) -> Result<FcpSet, String> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("not valid JSON: {e}"))?;
    let schema = v.get("schema").and_then(|s| s.as_str()).unwrap_or("fcp29");
    match schema {
        "fcp29" => {
            let m = v
                .get("points")
                .and_then(|p| p.as_object())
                .or_else(|| v.get("frames").and_then(|f| f.get(0)).and_then(|f| f.as_object()))
                .ok_or("fcp29 file without a \"points\" object")?;
            fap::tracks::points_from_map(m, 1).map_err(|e| e.to_string().replacen("frame 1: ", "", 1))
        }
        "ibug68" => {
            let arr = v
                .get("points")
                .or_else(|| v.get("frames").and_then(|f| f.get(0)))
                .and_then(|a| a.as_array())
                .ok_or("ibug68 file without \"points\" or a non-null first entry of \"frames\"")?;
            let lm = landmarks(arr.iter().map(|p| {
                let a = p.as_array()?;
                Some([a.first()?.as_f64()? as f32, a.get(1)?.as_f64()? as f32])
            }))?;
            Ok(Schema::get().from_ibug68(&lm))
        }
        other => Err(format!("schema {other:?} is neither fcp29 nor ibug68")),
    }
}

fn landmarks(it: impl Iterator<Item = Option<Point>>) -> Result<[Point; 68], String> {
    let v: Vec<Point> = it.collect::<Option<Vec<_>>>().ok_or("a landmark is not an [x, y] number pair")?;
    <[Point; 68]>::try_from(v.as_slice()).map_err(|_| format!("{} landmarks, expected 68", v.len()))
}

/// 300-W `.pts`: `version: 1`, `n_points: 68`, `{`, 68 lines `x y`, `}`;
/// coordinates are 1-based there, so one pixel is subtracted.
fn parse_pts(text: &str) -> Result<FcpSet, String> {
    let body = text.split_once('{').map(|(_, b)| b).ok_or("not a .pts file (no '{')")?;
    let body = body.split_once('}').map(|(b, _)| b).ok_or("not a .pts file (no '}')")?;
    let lm = landmarks(body.lines().filter(|l| !l.trim().is_empty()).map(|l| {
        let mut it = l.split_ascii_whitespace().map(|t| t.parse::<f32>().ok());
        Some([it.next()?? - 1.0, it.next()?? - 1.0])
    }))?;
    let out = Schema::get().from_ibug68(&lm);
    debug_assert_eq!(out.len(), NUM_FCP);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("sender-init-{}-{name}", std::process::id()));
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn pts_and_ibug_json_agree() {
        let lm: Vec<[f32; 2]> = (0..68).map(|i| [100.0 + i as f32, 50.0 + 0.5 * i as f32]).collect();
        let pts = format!(
            "version: 1\nn_points: 68\n{{\n{}\n}}\n",
            lm.iter().map(|p| format!("{} {}", p[0] + 1.0, p[1] + 1.0)).collect::<Vec<_>>().join("\n")
        );
        let a = load_init(&write("a.pts", &pts), 640, 480).unwrap();
        let json = serde_json::json!({"schema": "ibug68", "frames": [lm, null]}).to_string();
        let b = load_init(&write("b.json", &json), 640, 480).unwrap();
        assert_eq!(a, b);
        assert_eq!(a[0], [151.0, 75.5]);
    }

    #[test]
    fn fcp29_json_round_trips() {
        let mut p = [[0.0f32; 2]; NUM_FCP];
        for (i, q) in p.iter_mut().enumerate() {
            *q = [10.0 + i as f32, 20.5 + 2.0 * i as f32];
        }
        assert_eq!(load_init(&write("rt.json", &to_fcp29_json(&p)), 100, 100).unwrap(), p);
    }

    #[test]
    fn rejects_outside_and_missing() {
        let sample = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam/fcp_init.json");
        assert!(load_init(Path::new(sample), 640, 490).is_ok());
        let e = load_init(Path::new(sample), 200, 200).unwrap_err().to_string();
        assert!(e.contains("outside the 200x200 frame"), "{e}");
        let text = std::fs::read_to_string(sample).unwrap().replace("\"17\"", "\"77\"");
        let e = load_init(&write("c.json", &text), 640, 490).unwrap_err().to_string();
        assert!(e.ends_with("point 17: missing"), "{e}");
    }
}
