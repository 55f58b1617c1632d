//! A ready-made receiver for a stream: builds the model from the stream
//! header (the exact neutral FCPs of the codec header) and turns each
//! decoded frame's FCPs into a picture: the cartoon from the first frame,
//! the texture once the keyframe image has arrived. This is what a viewer
//! (`salam view --out`, the demo) needs, in one call per frame.

use crate::bank::Bank;
use crate::model::{FaceModel, Mode, ModelError};
use crate::render::{self, RenderOptions, Texture};
use fap::FcpSet;
use fap::packet::{KeyframeImage, StreamHeader};
use image::RgbImage;
use thiserror::Error;

/// Why a stream header or keyframe cannot drive a player.
#[derive(Debug, Error)]
pub enum PlayerError {
    /// The codec header inside the stream header is invalid.
    #[error("stream header: {0}")]
    Codec(#[from] fap::codec::CodecError),
    /// The neutral FCPs do not make a model.
    #[error("stream header: {0}")]
    Model(#[from] ModelError),
    /// The keyframe blob is malformed.
    #[error("keyframe: {0}")]
    Blob(#[from] fap::packet::PacketError),
    /// The keyframe is not a decodable image.
    #[error("keyframe: {0}")]
    Keyframe(#[from] image::ImageError),
    /// The keyframe's rectangle is larger than any frame this model takes.
    #[error("keyframe: rectangle {0:?} is beyond a 16384 × 16384 frame")]
    Rect([u32; 4]),
}

/// Renders the frames of one stream.
#[derive(Debug, Clone)]
pub struct Player {
    model: FaceModel,
    /// The stream's neutral model: a patch's FAP state becomes FCPs through it.
    neutral: fap::mapping::NeutralModel,
    bank: Bank,
    texture: Option<Texture>,
    /// Renderer options (wireframe, cavity grey).
    pub options: RenderOptions,
}

/// The frame-size texture a keyframe gives: its JPEG scaled into its
/// rectangle of a `width` × `height` frame.
pub fn keyframe_texture(blob: &[u8], width: u32, height: u32) -> Result<Texture, PlayerError> {
    Ok(Texture::from_image(&keyframe_canvas(blob, width, height)?))
}

/// The image behind [`keyframe_texture`] (a frame of `width` × `height`, or
/// just large enough for the rectangle when those are 0). Today's keyframes
/// cover the whole frame; an older stream's face crop is extended by its
/// edge pixels, as the browser's clamped texture does, so texture mode
/// never shows a hole (or a cartoon) around the face.
pub fn keyframe_canvas(blob: &[u8], width: u32, height: u32) -> Result<image::DynamicImage, PlayerError> {
    let k = KeyframeImage::decode(blob)?;
    let [x, y, w, h] = k.rect;
    if k.rect.iter().any(|&v| v > 16384) {
        return Err(PlayerError::Rect(k.rect));
    }
    let img = image::load_from_memory(&k.jpeg)?;
    let (width, height) = if width == 0 || height == 0 { (x + w, y + h) } else { (width, height) };
    let scaled = if (img.width(), img.height()) == (w, h) {
        img
    } else {
        img.resize_exact(w, h, image::imageops::FilterType::Triangle)
    };
    if (x, y, w, h) == (0, 0, width, height) {
        return Ok(scaled);
    }
    let at = |px: u32, py: u32| {
        let sx = i64::from(px).saturating_sub(i64::from(x)).clamp(0, i64::from(w) - 1) as u32;
        let sy = i64::from(py).saturating_sub(i64::from(y)).clamp(0, i64::from(h) - 1) as u32;
        (sx, sy)
    };
    Ok(if scaled.color().has_color() {
        let src = scaled.to_rgb8();
        image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(width, height, |px, py| {
            let (sx, sy) = at(px, py);
            *src.get_pixel(sx, sy)
        }))
    } else {
        let src = scaled.to_luma8();
        image::DynamicImage::ImageLuma8(image::GrayImage::from_fn(width, height, |px, py| {
            let (sx, sy) = at(px, py);
            *src.get_pixel(sx, sy)
        }))
    })
}

impl Player {
    /// Builds the model from `header` (the cartoon until
    /// [`Player::set_keyframe`]).
    pub fn from_header(header: &StreamHeader, mode: Mode) -> Result<Self, PlayerError> {
        let dec = fap::codec::Decoder::new(header)?;
        let neutral = dec.codec_header().model.clone();
        let model =
            FaceModel::from_neutral(&neutral.fcps, u32::from(header.width), u32::from(header.height), mode)?;
        let bank = Bank::new(&model);
        Ok(Player { model, neutral, bank, texture: None, options: RenderOptions::default() })
    }

    /// Switches to texture mode with a whole keyframe blob (what
    /// [`fap::packet::KeyframeAssembler`] returns); on error the player
    /// stays as it was.
    pub fn set_keyframe(&mut self, blob: &[u8]) -> Result<(), PlayerError> {
        let (w, h) = self.size();
        let texture = keyframe_texture(blob, w, h)?;
        // The cartoon (the viewer's other mode) wears the sender's tones.
        self.options.palette = crate::palette::Palette::from_keyframe(self.model.neutral_mesh(), &texture);
        self.texture = Some(texture);
        Ok(())
    }

    /// A player for a known first frame (tracks files, tests).
    pub fn from_neutral(
        neutral: &FcpSet,
        width: u32,
        height: u32,
        mode: Mode,
        texture: Option<Texture>,
    ) -> Result<Self, PlayerError> {
        let model = FaceModel::from_neutral(neutral, width, height, mode)?;
        Ok(Player {
            bank: Bank::new(&model),
            neutral: fap::mapping::NeutralModel::for_stream(neutral),
            model,
            texture,
            options: RenderOptions::default(),
        })
    }

    /// Puts an appearance patch in the bank (texture mode draws it where its
    /// state is nearest); a corrupt one is an error and changes nothing.
    pub fn add_patch(&mut self, p: fap::patch::Patch) -> Result<(), PlayerError> {
        Ok(self.bank.add(p, &self.model, &self.neutral)?)
    }

    /// The stream's neutral model (what a patch's FAP state is synthesised with).
    pub fn neutral(&self) -> &fap::mapping::NeutralModel {
        &self.neutral
    }

    /// The patch bank.
    pub fn bank(&self) -> &Bank {
        &self.bank
    }

    /// The model in use.
    pub fn model(&self) -> &FaceModel {
        &self.model
    }

    /// Whether frames are texture-mapped (a keyframe is present).
    pub fn is_textured(&self) -> bool {
        self.texture.is_some()
    }

    /// The frame size of the stream.
    pub fn size(&self) -> (u32, u32) {
        let m = self.model.neutral_mesh();
        (m.width, m.height)
    }

    /// The pixels `[x0, x0 + w) × [y0, y0 + h)` of the frame-size texture-mode
    /// render of `fcps` (posed as `mesh`), bank included: what a sender
    /// compares with the camera, at the cost of the window only. `None` in
    /// cartoon mode.
    pub fn render_window(&self, fcps: &FcpSet, mesh: &crate::Mesh, window: [u32; 4]) -> Option<RgbImage> {
        let t = self.texture.as_ref()?;
        let [x0, y0, w, h] = window;
        let moved = crate::Mesh {
            vertices: mesh.vertices.iter().map(|v| [v[0] - x0 as f32, v[1] - y0 as f32]).collect(),
            width: w,
            height: h,
            ..mesh.clone()
        };
        let overlays = self.bank.overlays(&self.model, fcps);
        Some(render::textured_with(&moved, self.model.neutral_mesh(), t, w, h, &self.options, &overlays))
    }

    /// Renders one frame's FCPs at `size` (default: the stream's frame size).
    pub fn render(&self, fcps: &FcpSet, size: Option<(u32, u32)>) -> RgbImage {
        let (w, h) = size.unwrap_or_else(|| self.size());
        let mesh = self.model.pose(fcps);
        match &self.texture {
            Some(t) => {
                let overlays = self.bank.overlays(&self.model, fcps);
                render::textured_with(&mesh, self.model.neutral_mesh(), t, w, h, &self.options, &overlays)
            }
            None => render::cartoon(&mesh, w, h, &self.options),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plays_an_encoded_stream_cartoon_first_then_textured() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam");
        let t =
            fap::Tracks::from_json(&std::fs::read_to_string(format!("{dir}/fcp_gt.json")).unwrap()).unwrap();
        let jpeg = std::fs::read(format!("{dir}/frames/000001.jpg")).unwrap();
        let mut enc = fap::codec::Encoder::new(fap::codec::Params::default(), &t.frames[0], 25.0, 640, 490);
        let fap::packet::Packet::Header(header) = enc.header() else { panic!("not a header") };
        let mut packets = vec![fap::packet::Packet::Header(header.clone())];
        for (k, f) in t.frames.iter().enumerate().take(10) {
            packets.extend(enc.push(f, None, k as u64 * 40_000));
        }
        packets.extend(enc.finish());
        let (_, frames) = fap::codec::decode_packets(&packets).unwrap();
        let mut p = Player::from_header(&header, Mode::Independent).unwrap();
        assert!(!p.is_textured());
        assert_eq!(p.size(), (640, 490));
        let cartoon = p.render(&frames[5].fcps, Some((320, 245)));
        assert_eq!(cartoon.dimensions(), (320, 245));
        // The whole frame as the "crop": texture mode, same size.
        let blob = KeyframeImage { rect: [0, 0, 640, 490], jpeg }.encode();
        p.set_keyframe(&blob).unwrap();
        assert!(p.is_textured());
        let textured = p.render(&frames[5].fcps, Some((320, 245)));
        assert_ne!(textured, cartoon);
        let bad = KeyframeImage { rect: [0, 0, 10, 10], jpeg: vec![1, 2, 3] }.encode();
        assert!(matches!(p.set_keyframe(&bad), Err(PlayerError::Keyframe(_))));
        assert!(matches!(p.set_keyframe(&[0x80]), Err(PlayerError::Blob(_))));
        assert!(p.is_textured(), "a bad keyframe leaves the player as it was");
    }

    #[test]
    fn an_old_face_crop_is_extended_by_its_edge_not_black() {
        // An older stream's keyframe: a 50 × 40 crop of a 640 × 490 frame.
        let crop = image::RgbImage::from_pixel(50, 40, image::Rgb([180, 120, 90]));
        let mut jpeg = Vec::new();
        image::DynamicImage::ImageRgb8(crop)
            .write_with_encoder(image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95))
            .unwrap();
        let blob = KeyframeImage { rect: [300, 200, 50, 40], jpeg }.encode();
        let canvas = keyframe_canvas(&blob, 640, 490).unwrap().to_rgb8();
        assert_eq!(canvas.dimensions(), (640, 490));
        for (x, y) in [(0, 0), (639, 489), (320, 0), (0, 220)] {
            let c = canvas.get_pixel(x, y);
            let d: u32 = [180u8, 120, 90].iter().zip(c.0).map(|(a, b)| u32::from(a.abs_diff(b))).sum();
            assert!(d < 12, "({x}, {y}) is {c:?}, not the crop's edge");
        }
        let huge = KeyframeImage { rect: [0, 0, 100_000, 10], jpeg: vec![0xFF, 0xD8] }.encode();
        assert!(matches!(keyframe_canvas(&huge, 0, 0), Err(PlayerError::Rect(_))));
    }

    #[test]
    fn hair_follows_the_head_and_the_frame_border_stays_put() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam");
        let t =
            fap::Tracks::from_json(&std::fs::read_to_string(format!("{dir}/fcp_gt.json")).unwrap()).unwrap();
        let model = FaceModel::from_neutral(&t.frames[0], 640, 490, Mode::Independent).unwrap();
        let moved = t.frames[0].map(|p| [p[0] + 6.0, p[1] + 4.0]);
        let (n, m) = (model.neutral_mesh(), model.pose(&moved));
        let topo = model.topology();
        let mut rings = 0;
        for (i, label) in topo.labels.iter().enumerate() {
            let d = [m.vertices[i][0] - n.vertices[i][0], m.vertices[i][1] - n.vertices[i][1]];
            if label.starts_with("ring") {
                rings += 1;
                assert!((d[0] - 6.0).abs() < 0.5 && (d[1] - 4.0).abs() < 0.5, "{label} moved {d:?}");
            }
            if label.starts_with("frame") {
                assert_eq!(d, [0.0, 0.0], "{label} moved");
            }
        }
        assert!(rings >= 5, "{rings} ring vertices");
    }
}
