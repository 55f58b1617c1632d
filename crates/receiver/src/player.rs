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
/// rectangle of a `width` × `height` frame (black outside, where the model
/// never samples: the rectangle holds the face).
pub fn keyframe_texture(blob: &[u8], width: u32, height: u32) -> Result<Texture, PlayerError> {
    Ok(Texture::from_image(&keyframe_canvas(blob, width, height)?))
}

/// The image behind [`keyframe_texture`] (a frame of `width` × `height`, or
/// just large enough for the rectangle when those are 0).
pub fn keyframe_canvas(blob: &[u8], width: u32, height: u32) -> Result<image::DynamicImage, PlayerError> {
    let k = KeyframeImage::decode(blob)?;
    let img = image::load_from_memory(&k.jpeg)?;
    let [x, y, w, h] = k.rect;
    let (width, height) = if width == 0 || height == 0 { (x + w, y + h) } else { (width, height) };
    let scaled = if (img.width(), img.height()) == (w, h) {
        img
    } else {
        img.resize_exact(w, h, image::imageops::FilterType::Triangle)
    };
    let mut canvas = image::DynamicImage::new(width, height, scaled.color());
    image::imageops::overlay(&mut canvas, &scaled, i64::from(x), i64::from(y));
    Ok(canvas)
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
        self.texture = Some(keyframe_texture(blob, w, h)?);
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
}
