//! The tracks layout shared by `tracks.json`, `decoded.json` and `fcp_gt.json`:
//! `{"schema":"fcp29","fps":F,"frames":[{"1":[x,y],…,"29":[x,y]},…]}` with an
//! optional per-frame `"confidence"` list (29 numbers in 0..1 per frame) and
//! an optional source frame size `"width"`, `"height"`.
//!
//! Kept here, in the pure crate, because the tracker writes it, the decoder
//! writes it, the receiver and the evaluator read it, and they must agree.

use crate::schema::{FcpSet, NUM_FCP};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use thiserror::Error;

/// Why a tracks document was rejected.
#[derive(Debug, Error)]
pub enum TracksError {
    /// Not JSON, or not the expected shape.
    #[error("not a tracks file: {0}")]
    Json(#[from] serde_json::Error),
    /// The document names another schema.
    #[error("schema is {0:?}, expected \"fcp29\"")]
    Schema(String),
    /// A frame lacks a point or has a malformed/non-finite one.
    #[error("frame {frame}: point {id}: {what}")]
    Point {
        /// 1-based frame number.
        frame: usize,
        /// 1-based FCP id.
        id: usize,
        /// What is wrong.
        what: &'static str,
    },
    /// No frames at all.
    #[error("no frames")]
    Empty,
    /// The confidence list does not match the frames.
    #[error("confidence has {got} entries for {frames} frames (or a row without 29 values)")]
    Confidence {
        /// Entries present.
        got: usize,
        /// Frames present.
        frames: usize,
    },
}

/// FCP positions for every frame of a clip.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracks {
    /// Frames per second of the clip.
    pub fps: f64,
    /// One [`FcpSet`] per frame; entry k belongs to frame k+1.
    pub frames: Vec<FcpSet>,
    /// Optional tracking confidence per frame and point, 0 (lost) ..= 1.
    pub confidence: Option<Vec<[f32; NUM_FCP]>>,
    /// The source frame size (width, height) the points are in, when the
    /// writer knew it: `encode` puts it in the stream header and `render`
    /// draws at it instead of guessing. Files without it still read.
    pub size: Option<(u32, u32)>,
}

#[derive(Serialize, Deserialize)]
struct Doc {
    schema: String,
    #[serde(default = "default_fps")]
    fps: f64,
    frames: Vec<Map<String, Value>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    confidence: Option<Vec<Vec<f32>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    width: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    height: Option<u32>,
}

fn default_fps() -> f64 {
    25.0
}

/// Reads one `{"1":[x,y],…}` object into an [`FcpSet`]; `frame` is 1-based and
/// only used in errors.
pub fn points_from_map(m: &Map<String, Value>, frame: usize) -> Result<FcpSet, TracksError> {
    let mut out = [[0.0f32; 2]; NUM_FCP];
    for (i, o) in out.iter_mut().enumerate() {
        let id = i + 1;
        let err = |what| TracksError::Point { frame, id, what };
        let v = m.get(&id.to_string()).ok_or(err("missing"))?;
        let a = v.as_array().filter(|a| a.len() == 2).ok_or(err("not an [x, y] pair"))?;
        let x = a[0].as_f64().ok_or(err("x is not a number"))?;
        let y = a[1].as_f64().ok_or(err("y is not a number"))?;
        if !x.is_finite() || !y.is_finite() {
            return Err(err("not finite"));
        }
        *o = [x as f32, y as f32];
    }
    Ok(out)
}

/// Writes an [`FcpSet`] as a `{"1":[x,y],…}` object, rounded to 1/1000 px so
/// files stay small and diff well.
pub fn points_to_map(p: &FcpSet) -> Map<String, Value> {
    let r = |v: f32| ((f64::from(v)) * 1000.0).round() / 1000.0;
    p.iter().enumerate().map(|(i, q)| ((i + 1).to_string(), serde_json::json!([r(q[0]), r(q[1])]))).collect()
}

impl Tracks {
    /// Parses a tracks document; validates every point of every frame.
    pub fn from_json(text: &str) -> Result<Self, TracksError> {
        let doc: Doc = serde_json::from_str(text)?;
        if doc.schema != "fcp29" {
            return Err(TracksError::Schema(doc.schema));
        }
        if doc.frames.is_empty() {
            return Err(TracksError::Empty);
        }
        let frames = doc
            .frames
            .iter()
            .enumerate()
            .map(|(k, m)| points_from_map(m, k + 1))
            .collect::<Result<Vec<_>, _>>()?;
        let confidence = match doc.confidence {
            None => None,
            Some(c) => {
                let bad = TracksError::Confidence { got: c.len(), frames: frames.len() };
                if c.len() != frames.len() {
                    return Err(bad);
                }
                let rows = c
                    .into_iter()
                    .map(|row| <[f32; NUM_FCP]>::try_from(row.as_slice()).ok())
                    .collect::<Option<Vec<_>>>()
                    .ok_or(bad)?;
                Some(rows)
            }
        };
        let fps = if doc.fps.is_finite() && doc.fps > 0.0 { doc.fps } else { default_fps() };
        let size = match (doc.width, doc.height) {
            (Some(w), Some(h)) if w > 0 && h > 0 => Some((w, h)),
            _ => None,
        };
        Ok(Tracks { fps, frames, confidence, size })
    }

    /// Serialises to the shared layout.
    pub fn to_json(&self) -> String {
        let r = |v: f32| (v * 1000.0).round() / 1000.0;
        let doc = Doc {
            schema: "fcp29".into(),
            fps: self.fps,
            frames: self.frames.iter().map(points_to_map).collect(),
            confidence: self
                .confidence
                .as_ref()
                .map(|c| c.iter().map(|row| row.iter().map(|&v| r(v)).collect()).collect()),
            width: self.size.map(|s| s.0),
            height: self.size.map(|s| s.1),
        };
        // Serialising plain maps and numbers cannot fail.
        serde_json::to_string(&doc).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Tracks {
        let mut f = [[0.0f32; 2]; NUM_FCP];
        for (i, p) in f.iter_mut().enumerate() {
            *p = [i as f32 + 0.25, 100.0 - i as f32 * 0.5];
        }
        Tracks {
            fps: 30.0,
            frames: vec![f, f],
            confidence: Some(vec![[1.0; NUM_FCP], [0.5; NUM_FCP]]),
            size: Some((640, 480)),
        }
    }

    #[test]
    fn round_trips() {
        let t = sample();
        let back = Tracks::from_json(&t.to_json()).unwrap();
        assert_eq!(back, t);
    }

    #[test]
    fn the_frame_size_is_optional_and_kept() {
        let t = sample();
        assert!(t.to_json().contains("\"width\":640,\"height\":480"), "{}", t.to_json());
        let old = Tracks { size: None, ..t };
        let text = old.to_json();
        assert!(!text.contains("width"), "{text}");
        assert_eq!(Tracks::from_json(&text).unwrap().size, None);
    }

    #[test]
    fn rejects_missing_point_and_bad_schema() {
        let t = sample().to_json().replace("\"17\":", "\"99\":");
        let e = Tracks::from_json(&t).unwrap_err().to_string();
        assert_eq!(e, "frame 1: point 17: missing");
        let t = sample().to_json().replace("fcp29", "ibug68");
        assert!(matches!(Tracks::from_json(&t), Err(TracksError::Schema(_))));
        assert!(matches!(Tracks::from_json("{\"schema\":\"fcp29\",\"frames\":[]}"), Err(TracksError::Empty)));
    }

    #[test]
    fn reads_shared_ground_truth_layout() {
        // fcp_gt.json has no fps and may carry extra keys such as "occluded".
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/sample/speech_salam/fcp_gt.json"
        ))
        .unwrap();
        let t = Tracks::from_json(&text).unwrap();
        assert_eq!(t.frames.len(), 90);
    }
}
