//! A ready-made receiver for a stream: builds the model from the stream
//! header (the exact neutral FCPs of the codec header, the JPEG keyframe if
//! any) and turns each decoded frame's FCPs into a picture. This is what a
//! viewer (`salam view --out`, the demo) needs, in one call per frame.

use crate::model::{FaceModel, Mode, ModelError};
use crate::render::{self, RenderOptions, Texture};
use fap::FcpSet;
use fap::packet::StreamHeader;
use image::RgbImage;
use thiserror::Error;

/// Why a stream header cannot drive a player.
#[derive(Debug, Error)]
pub enum PlayerError {
    /// The codec header inside the stream header is invalid.
    #[error("stream header: {0}")]
    Codec(#[from] fap::codec::CodecError),
    /// The neutral FCPs do not make a model.
    #[error("stream header: {0}")]
    Model(#[from] ModelError),
    /// The keyframe is not a decodable image.
    #[error("stream header keyframe: {0}")]
    Keyframe(#[from] image::ImageError),
}

/// Renders the frames of one stream.
#[derive(Debug, Clone)]
pub struct Player {
    model: FaceModel,
    texture: Option<Texture>,
    /// Renderer options (wireframe, cavity grey).
    pub options: RenderOptions,
}

impl Player {
    /// Builds the model from `header`: texture mode when the header carries
    /// a keyframe, the cartoon otherwise.
    pub fn from_header(header: &StreamHeader, mode: Mode) -> Result<Self, PlayerError> {
        let dec = fap::codec::Decoder::new(header)?;
        let neutral = dec.codec_header().model.fcps;
        let texture = match &header.keyframe_jpeg {
            Some(j) => Some(Texture::from_image(&image::load_from_memory(j)?)),
            None => None,
        };
        let (w, h) = match &texture {
            Some(t) if header.width == 0 || header.height == 0 => (t.width(), t.height()),
            _ => (u32::from(header.width), u32::from(header.height)),
        };
        let model = FaceModel::from_neutral(&neutral, w, h, mode)?;
        Ok(Player { model, texture, options: RenderOptions::default() })
    }

    /// A player for a known first frame (tracks files, tests).
    pub fn from_neutral(
        neutral: &FcpSet,
        width: u32,
        height: u32,
        mode: Mode,
        texture: Option<Texture>,
    ) -> Result<Self, PlayerError> {
        Ok(Player {
            model: FaceModel::from_neutral(neutral, width, height, mode)?,
            texture,
            options: RenderOptions::default(),
        })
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

    /// Renders one frame's FCPs at `size` (default: the stream's frame size).
    pub fn render(&self, fcps: &FcpSet, size: Option<(u32, u32)>) -> RgbImage {
        let (w, h) = size.unwrap_or_else(|| self.size());
        let mesh = self.model.pose(fcps);
        match &self.texture {
            Some(t) => render::textured(&mesh, self.model.neutral_mesh(), t, w, h, &self.options),
            None => render::cartoon(&mesh, w, h, &self.options),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plays_an_encoded_stream_with_and_without_keyframe() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam");
        let t =
            fap::Tracks::from_json(&std::fs::read_to_string(format!("{dir}/fcp_gt.json")).unwrap()).unwrap();
        let jpeg = std::fs::read(format!("{dir}/frames/000001.jpg")).unwrap();
        let mut enc = fap::codec::Encoder::new(fap::codec::Params::default(), &t.frames[0], 25.0, 640, 490);
        let fap::packet::Packet::Header(with_key) = enc.header(Some(jpeg)) else { panic!("not a header") };
        let mut packets = vec![fap::packet::Packet::Header(with_key.clone())];
        for (k, f) in t.frames.iter().enumerate().take(10) {
            packets.extend(enc.push(f, None, k as u64 * 40_000));
        }
        packets.extend(enc.flush());
        let (_, frames) = fap::codec::decode_packets(&packets).unwrap();
        let p = Player::from_header(&with_key, Mode::Independent).unwrap();
        assert!(p.is_textured());
        assert_eq!(p.size(), (640, 490));
        let img = p.render(&frames[5].fcps, Some((320, 245)));
        assert_eq!(img.dimensions(), (320, 245));
        let mut no_key = with_key.clone();
        no_key.keyframe_jpeg = None;
        let c = Player::from_header(&no_key, Mode::Mirrored).unwrap();
        assert!(!c.is_textured());
        assert_eq!(c.render(&frames[5].fcps, None).dimensions(), (640, 490));
        let mut bad = with_key;
        bad.keyframe_jpeg = Some(vec![1, 2, 3]);
        assert!(matches!(Player::from_header(&bad, Mode::Independent), Err(PlayerError::Keyframe(_))));
    }
}
