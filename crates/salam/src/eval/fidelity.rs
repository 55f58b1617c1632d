//! How close a picture comes to the real frame over the face: PSNR and SSIM
//! inside the dilated convex hull of the FCPs. The texture-mode renders
//! and the H.264 decodes are scored by the same code on the same masks,
//! so the bitrate comparison is at equal fidelity.

use anyhow::{Context, Result};
use fap::FcpSet;
use image::{DynamicImage, GrayImage};
use receiver::metrics::{Gray, Mask, psnr, ssim};
use receiver::{Mode, Player};
use std::path::Path;

/// Face-region dilation, as a fraction of the inter-ocular distance.
pub const DILATE_IOD: f32 = 0.1;

/// Mean PSNR (dB) and SSIM.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Score {
    /// Mean over frames with a finite PSNR.
    pub psnr: f64,
    /// Mean SSIM.
    pub ssim: f64,
}

/// The real frames and the face region of each.
pub struct Frames {
    /// Grey frames, entry k = frame k+1.
    pub images: Vec<GrayImage>,
    /// Face region of each frame.
    pub masks: Vec<Mask>,
}

impl Frames {
    /// Reads the first `points.len()` frames of `seq` and builds each
    /// face region from `points` (the reference where there is one).
    pub fn load(seq: &Path, points: &[FcpSet], dilate: f32) -> Result<Frames> {
        let mut images = Vec::with_capacity(points.len());
        for k in 0..points.len() {
            let p = crate::cmd::render::seq_frame(seq, k)?;
            images.push(image::open(&p).with_context(|| format!("cannot read {}", p.display()))?.to_luma8());
        }
        Ok(Frames::new(images, points, dilate))
    }

    /// Frames already in memory.
    pub fn new(images: Vec<GrayImage>, points: &[FcpSet], dilate: f32) -> Frames {
        let (w, h) = images.first().map_or((0, 0), |i| i.dimensions());
        let masks = points
            .iter()
            .map(|f| Mask::hull(f, dilate * fap::schema::iod(f), w as usize, h as usize))
            .collect();
        Frames { images, masks }
    }

    /// Frame size.
    pub fn size(&self) -> (u32, u32) {
        self.images.first().map_or((0, 0), |i| i.dimensions())
    }

    /// Scores `img` against frame `k` over its face.
    pub fn score(&self, k: usize, img: &GrayImage) -> Score {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let a = Gray { width: w, height: h, data: img.as_raw() };
        let b = Gray { width: w, height: h, data: self.images[k].as_raw() };
        Score { psnr: psnr(&a, &b, &self.masks[k]), ssim: ssim(&a, &b, &self.masks[k]) }
    }

    /// Mean score of `pictures` (entry j = frame j+2) against frames 2..N:
    /// frame 1 is the keyframe itself.
    pub fn score_from_second(&self, pictures: impl Iterator<Item = GrayImage>) -> Score {
        let scores: Vec<Score> = pictures.enumerate().map(|(j, img)| self.score(j + 1, &img)).collect();
        mean(&scores)
    }
}

/// The mean of per-frame scores; PSNR in dB over frames where it is finite.
pub fn mean(scores: &[Score]) -> Score {
    let finite: Vec<f64> = scores.iter().map(|s| s.psnr).filter(|p| p.is_finite()).collect();
    Score {
        psnr: finite.iter().sum::<f64>() / finite.len().max(1) as f64,
        ssim: scores.iter().map(|s| s.ssim).sum::<f64>() / scores.len().max(1) as f64,
    }
}

/// What `salam encode --keyframe` sends: frame 1 of `seq` (in colour when
/// it has colour) as a JPEG within the keyframe budget.
pub fn keyframe_blob(seq: &Path, neutral: &FcpSet) -> Result<Vec<u8>> {
    let p = crate::cmd::render::seq_frame(seq, 0)?;
    let img = image::open(&p).with_context(|| format!("cannot read {}", p.display()))?;
    Ok(sender::keyframe::keyframe(&img, neutral, sender::keyframe::KEYFRAME_BUDGET)?.encode())
}

/// A viewer's player for a stream: the model from `neutral`, textured with
/// the keyframe `blob` when given (the cartoon otherwise).
pub fn player(neutral: &FcpSet, size: (u32, u32), blob: Option<&[u8]>) -> Result<Player> {
    let mut p = Player::from_neutral(neutral, size.0, size.1, Mode::Independent, None)
        .context("building the face model")?;
    if let Some(b) = blob {
        p.set_keyframe(b).context("the keyframe")?;
    }
    Ok(p)
}

/// Texture-mode renders of `fcps` (frames 2..N) scored against the real frames.
pub fn score_texture(frames: &Frames, player: &Player, fcps: &[FcpSet]) -> Score {
    frames.score_from_second(
        fcps.iter().skip(1).map(|q| DynamicImage::ImageRgb8(player.render(q, None)).to_luma8()),
    )
}
