//! `salam render`: animates the face model from a tracks file (or a `.salam`
//! stream) and writes the frames as PNGs, a `.y4m` video and/or a GIF, as
//! the cartoon model or texture-mapped from a keyframe, optionally beside the
//! original frames with the tracked points (the paper's Fig. 7).

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use fap::FcpSet;
use image::{DynamicImage, RgbImage};
use receiver::{FaceModel, Mode, RenderOptions, Texture, render};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Arguments of `salam render`.
#[derive(clap::Args)]
pub struct Args {
    /// A tracks file (tracks.json, decoded.json, fcp_gt.json) or a .salam stream.
    pub input: PathBuf,
    /// Output folder (created); frames go to DIR/000001.png, ...
    #[arg(long)]
    pub out: PathBuf,
    /// Texture mode: warp a keyframe. Without a value, the stream header's
    /// keyframe; with IMAGE, that (neutral, first-frame) picture — needed for
    /// a tracks file. (Give INPUT first, or write --texture=IMAGE.)
    #[arg(long, num_args = 0..=1, default_missing_value = "", value_name = "IMAGE")]
    pub texture: Option<String>,
    /// Put the original frames of SEQ with the tracked points on the left of
    /// each rendered frame. SEQ is any sequence form the other commands take:
    /// a sequence folder (frames/ inside), a folder of PNG/JPEG frames, or a .y4m file.
    #[arg(long, value_name = "SEQ")]
    pub side_by_side: Option<PathBuf>,
    /// Output size WxH (default: the input's frame size).
    #[arg(long, value_name = "WxH")]
    pub size: Option<String>,
    /// Frame size WxH of the input coordinates when the input does not say
    /// (a tracks file without a texture or SEQ); default 640x490.
    #[arg(long, value_name = "WxH")]
    pub frame_size: Option<String>,
    /// Output formats, comma separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "png")]
    pub format: Vec<Format>,
    /// The paper's mirrored model (the subject's right half drives both).
    #[arg(long)]
    pub mirrored: bool,
    /// Draw the triangle edges.
    #[arg(long)]
    pub wireframe: bool,
    /// A stream's patch bank for a tracks-file input (`salam view --out`
    /// renders what it received this way): the neutral model and the patches
    /// with the frame each is drawn from, over the --texture IMAGE keyframe.
    #[arg(skip)]
    pub patches: Option<(fap::mapping::NeutralModel, Vec<(usize, fap::patch::Patch)>)>,
}

/// Output formats.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum, Debug)]
pub enum Format {
    /// DIR/000001.png, ...
    Png,
    /// DIR/render.y4m (4:4:4, BT.601).
    Y4m,
    /// DIR/render.gif (animated, looping).
    Gif,
}

/// Parses `WxH`.
pub fn parse_size(s: &str) -> Result<(u32, u32)> {
    let (w, h) = s.split_once(['x', 'X']).with_context(|| format!("size {s:?} is not WxH"))?;
    let w: u32 = w.trim().parse().with_context(|| format!("size {s:?}: bad width"))?;
    let h: u32 = h.trim().parse().with_context(|| format!("size {s:?}: bad height"))?;
    if w == 0 || h == 0 || w > 8192 || h > 8192 {
        bail!("size {s:?} out of range (1..=8192)");
    }
    Ok((w, h))
}

/// What an input file gives the renderer.
pub struct Animation {
    /// Frames per second.
    pub fps: f64,
    /// FCPs per frame (the first is the neutral frame).
    pub frames: Vec<FcpSet>,
    /// Frame size from the stream header, if any.
    pub size: Option<(u32, u32)>,
    /// Keyframe from the stream header, if any.
    pub keyframe: Option<DynamicImage>,
    /// The exact neutral FCPs from the stream header (the keyframe's
    /// geometry); otherwise the first frame is the neutral one.
    pub neutral: Option<FcpSet>,
    /// The stream's appearance patches, each with the first frame it is
    /// drawn at (its own frame, or the first frame decoded after it arrived).
    pub patches: Vec<(usize, fap::patch::Patch)>,
    /// The stream's neutral model (the patches' states are synthesised with it).
    pub neutral_model: Option<fap::mapping::NeutralModel>,
}

impl Animation {
    /// The FCPs the model is built from.
    pub fn neutral(&self) -> FcpSet {
        self.neutral.unwrap_or(self.frames[0])
    }
}

/// Reads a tracks file or a `.salam` stream.
pub fn load_animation(path: &Path) -> Result<Animation> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    if bytes.starts_with(b"SALAM") {
        return load_stream(path, &bytes);
    }
    let text = std::str::from_utf8(&bytes)
        .with_context(|| format!("{}: neither a .salam stream nor JSON", path.display()))?;
    let t = fap::Tracks::from_json(text).with_context(|| format!("{}", path.display()))?;
    Ok(Animation {
        fps: t.fps,
        frames: t.frames,
        size: t.size,
        keyframe: None,
        neutral: None,
        patches: vec![],
        neutral_model: None,
    })
}

fn load_stream(path: &Path, bytes: &[u8]) -> Result<Animation> {
    let packets = fap::container::read(bytes).with_context(|| format!("{}", path.display()))?;
    let (header, decoded) =
        fap::codec::decode_packets(&packets).with_context(|| format!("{}", path.display()))?;
    if decoded.is_empty() {
        bail!("{}: the stream has no frames", path.display());
    }
    let keyframe = match fap::packet::keyframe(&packets) {
        Some(blob) => Some(
            receiver::player::keyframe_canvas(&blob, u32::from(header.width), u32::from(header.height))
                .with_context(|| format!("{}: the stream's keyframe", path.display()))?,
        ),
        None => None,
    };
    let size =
        (header.width > 0 && header.height > 0).then(|| (u32::from(header.width), u32::from(header.height)));
    let fps = if header.fps.is_finite() && header.fps > 0.0 { f64::from(header.fps) } else { 25.0 };
    let neutral_model = fap::codec::Decoder::new(&header).ok().map(|d| d.codec_header().model.clone());
    let neutral = neutral_model.as_ref().map(|m| m.fcps);
    Ok(Animation {
        fps,
        frames: decoded.into_iter().map(|f| f.fcps).collect(),
        size,
        keyframe,
        neutral,
        patches: stream_patches(&packets),
        neutral_model,
    })
}

/// The last stream's patches in `packets`, each with the first frame it is
/// drawn at: the later of its own frame and the frames decoded before it.
fn stream_patches(packets: &[fap::packet::Packet]) -> Vec<(usize, fap::patch::Patch)> {
    use fap::packet::Packet;
    let mut out = vec![];
    let mut dec: Option<fap::codec::Decoder> = None;
    let mut seen = 0usize;
    for p in packets {
        match p {
            Packet::Header(h) => {
                dec = fap::codec::Decoder::new(h).ok();
                out.clear();
                seen = 0;
            }
            Packet::Patch(x) => out.push((seen.max(x.frame as usize), x.clone())),
            _ => {
                if let Some(d) = dec.as_mut() {
                    seen += d.feed(p).map_or(0, |f| f.len());
                }
            }
        }
    }
    out
}

/// The frame file `k` (0-based) of a sequence folder.
pub fn seq_frame(seq: &Path, k: usize) -> Result<PathBuf> {
    for ext in ["jpg", "png", "jpeg"] {
        let p = seq.join("frames").join(format!("{:06}.{ext}", k + 1));
        if p.is_file() {
            return Ok(p);
        }
    }
    bail!("{}: no frames/{:06}.jpg|png", seq.display(), k + 1)
}

/// The frames of a sequence in any form (`salam render --side-by-side`):
/// image files as they are (colour kept), a .y4m through the frame reader.
fn side_frames(seq: &Path) -> Result<Box<dyn Iterator<Item = Result<RgbImage>>>> {
    if seq.is_dir() {
        let paths = sender::input::frame_paths(seq)?;
        return Ok(Box::new(paths.into_iter().map(|p| {
            Ok(image::open(&p).with_context(|| format!("cannot read {}", p.display()))?.to_rgb8())
        })));
    }
    let src = sender::input::FrameSource::open(seq)?;
    Ok(Box::new(src.map(|f| Ok(super::encode::frame_image(&f?)?.to_rgb8()))))
}

/// Runs `salam render`.
pub fn run(a: Args) -> Result<()> {
    let mut anim = load_animation(&a.input)?;
    let given_bank = a.patches.is_some();
    if let Some((nm, p)) = a.patches.clone() {
        anim.neutral_model = Some(nm);
        anim.patches = p;
    }
    let texture_img = match a.texture.as_deref() {
        None => None,
        Some("") => Some(anim.keyframe.clone().with_context(|| {
            format!(
                "{}: no keyframe in the input; pass --texture IMAGE (e.g. SEQ/frames/000001.jpg)",
                a.input.display()
            )
        })?),
        Some(p) => Some(image::open(p).with_context(|| format!("cannot read texture image {p}"))?),
    };
    let mut side = match &a.side_by_side {
        Some(seq) => Some(side_frames(seq)?.peekable()),
        None => None,
    };
    let first_side = match side.as_mut().map(|s| s.peek()) {
        Some(Some(Ok(f))) => Some(f.dimensions()),
        Some(Some(Err(e))) => bail!("{e:#}"),
        Some(None) => bail!("{}: no frames", a.side_by_side.as_deref().unwrap_or(Path::new("")).display()),
        None => None,
    };
    let frame_size = if let Some(s) = anim.size {
        s
    } else if let Some(t) = &texture_img {
        (t.width(), t.height())
    } else if let Some(f) = first_side {
        f
    } else if let Some(s) = &a.frame_size {
        parse_size(s)?
    } else {
        tracing::info!("no frame size in the input; assuming 640x490");
        (640, 490)
    };
    let (w, h) = match &a.size {
        Some(s) => parse_size(s)?,
        None => frame_size,
    };
    let mode = if a.mirrored { Mode::Mirrored } else { Mode::Independent };
    let model = FaceModel::from_neutral(&anim.neutral(), frame_size.0, frame_size.1, mode)
        .with_context(|| format!("{}: frame 1", a.input.display()))?;
    let texture = texture_img.as_ref().map(Texture::from_image);
    // The cartoon takes its tones from the stream's keyframe when it has one.
    let palette = match anim.keyframe.as_ref().or(texture_img.as_ref()) {
        Some(k) => receiver::palette::Palette::from_keyframe(model.neutral_mesh(), &Texture::from_image(k)),
        None => receiver::palette::Palette::default(),
    };
    let opts = RenderOptions { wireframe: a.wireframe, palette, ..RenderOptions::default() };
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;

    let mut y4m: Option<BufWriter<File>> = None;
    let mut gif: Option<image::codecs::gif::GifEncoder<BufWriter<File>>> = None;
    if a.format.contains(&Format::Gif) {
        let p = a.out.join("render.gif");
        let f = File::create(&p).with_context(|| format!("cannot create {}", p.display()))?;
        let mut enc = image::codecs::gif::GifEncoder::new_with_speed(BufWriter::new(f), 20);
        enc.set_repeat(image::codecs::gif::Repeat::Infinite)?;
        gif = Some(enc);
    }

    let bar = indicatif::ProgressBar::new(anim.frames.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("render {bar:40} {pos}/{len} frames {per_sec} eta {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    // Frames whose points would fold the mesh (tracking failures or a bad
    // stream); the model corrects them, this only counts them for the log.
    let mut corrected = 0usize;
    // The stream's patches go into the bank as the stream delivers them
    // (only over the stream's own keyframe: their geometry is its frame 1).
    let own_keyframe = a.texture.as_deref() == Some("") || given_bank;
    let mut bank = receiver::Bank::new(&model);
    let mut patches = anim.patches.iter().filter(|_| own_keyframe).peekable();
    for (k, q) in anim.frames.iter().enumerate() {
        corrected += usize::from(!model.is_sane(q));
        while let (Some((_, p)), Some(nm)) = (patches.next_if(|(at, _)| *at <= k), &anim.neutral_model) {
            if let Err(e) = bank.add(p.clone(), &model, nm) {
                tracing::warn!("patch in slot {}: {e}", p.slot);
            }
        }
        let mesh = model.pose(q);
        let img = match &texture {
            Some(t) => {
                let overlays = bank.overlays(&model, q);
                render::textured_with(&mesh, model.neutral_mesh(), t, w, h, &opts, &overlays)
            }
            None => render::cartoon(&mesh, w, h, &opts),
        };
        let img = match side.as_mut() {
            Some(frames) => {
                let seq = a.side_by_side.as_deref().unwrap_or(Path::new("")).display();
                let mut frame =
                    frames.next().with_context(|| format!("{seq}: no frame {} to put beside", k + 1))??;
                // Both halves at the output size, so --size scales the whole figure.
                if frame.dimensions() != (w, h) {
                    frame = image::imageops::resize(&frame, w, h, image::imageops::FilterType::Triangle);
                }
                let sx = frame.width() as f32 / frame_size.0 as f32;
                let sy = frame.height() as f32 / frame_size.1 as f32;
                let pts = q.map(|p| [(p[0] + 0.5) * sx - 0.5, (p[1] + 0.5) * sy - 0.5]);
                render::side_by_side(&frame, &pts, &img)
            }
            None => img,
        };
        if a.format.contains(&Format::Png) {
            let p = a.out.join(format!("{:06}.png", k + 1));
            img.save(&p).with_context(|| format!("cannot write {}", p.display()))?;
        }
        if a.format.contains(&Format::Y4m) {
            if y4m.is_none() {
                let p = a.out.join("render.y4m");
                let f = File::create(&p).with_context(|| format!("cannot create {}", p.display()))?;
                let mut wr = BufWriter::new(f);
                let (num, den) = fps_ratio(anim.fps);
                writeln!(wr, "YUV4MPEG2 W{} H{} F{num}:{den} Ip A1:1 C444", img.width(), img.height())?;
                y4m = Some(wr);
            }
            if let Some(wr) = y4m.as_mut() {
                write_y4m_frame(wr, &img)?;
            }
        }
        if let Some(enc) = gif.as_mut() {
            let delay = image::Delay::from_numer_denom_ms((1000.0 / anim.fps.max(1.0)).round() as u32, 1);
            let rgba = DynamicImage::ImageRgb8(img).to_rgba8();
            enc.encode_frame(image::Frame::from_parts(rgba, 0, 0, delay))
                .context("cannot write render.gif")?;
        }
        bar.inc(1);
    }
    if let Some(mut wr) = y4m {
        wr.flush().context("cannot write render.y4m")?;
    }
    bar.finish_and_clear();
    if corrected > 0 {
        eprintln!("{corrected} frames had points that would fold the mesh (corrected by the model)");
    }
    eprintln!("rendered {} frames at {w}x{h} into {}", anim.frames.len(), a.out.display());
    Ok(())
}

/// A rational frame rate for the y4m header.
fn fps_ratio(fps: f64) -> (u64, u64) {
    let r = (fps * 1000.0).round() as u64;
    if r.is_multiple_of(1000) { (r / 1000, 1) } else { (r, 1000) }
}

/// One `FRAME` of planar Y, Cb, Cr (full-resolution chroma).
fn write_y4m_frame(w: &mut impl Write, img: &RgbImage) -> Result<()> {
    let n = (img.width() * img.height()) as usize;
    let mut planes = vec![0u8; 3 * n];
    for (i, p) in img.pixels().enumerate() {
        let (r, g, b) = (f32::from(p[0]), f32::from(p[1]), f32::from(p[2]));
        let y = 16.0 + 0.257 * r + 0.504 * g + 0.098 * b;
        let cb = 128.0 - 0.148 * r - 0.291 * g + 0.439 * b;
        let cr = 128.0 + 0.439 * r - 0.368 * g - 0.071 * b;
        planes[i] = y.round().clamp(0.0, 255.0) as u8;
        planes[n + i] = cb.round().clamp(0.0, 255.0) as u8;
        planes[2 * n + i] = cr.round().clamp(0.0, 255.0) as u8;
    }
    w.write_all(b"FRAME\n")?;
    w.write_all(&planes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam");

    fn args(out: &Path) -> Args {
        Args {
            input: PathBuf::from(format!("{SAMPLE}/fcp_gt.json")),
            out: out.to_path_buf(),
            texture: None,
            side_by_side: None,
            size: Some("160x122".into()),
            frame_size: None,
            format: vec![Format::Png, Format::Y4m, Format::Gif],
            mirrored: false,
            wireframe: false,
            patches: None,
        }
    }

    #[test]
    fn sizes_parse_or_fail_clearly() {
        assert_eq!(parse_size("640x490").unwrap(), (640, 490));
        assert!(parse_size("640").is_err());
        assert!(parse_size("0x10").is_err());
        assert!(parse_size("axb").is_err());
    }

    #[test]
    fn renders_every_format_from_a_tracks_file() {
        let dir = std::env::temp_dir().join(format!("salam-render-test-{}", std::process::id()));
        let mut a = args(&dir);
        a.texture = Some(format!("{SAMPLE}/frames/000001.jpg"));
        run(a).unwrap();
        assert!(dir.join("000001.png").is_file() && dir.join("000090.png").is_file());
        let y4m = std::fs::metadata(dir.join("render.y4m")).unwrap().len() as usize;
        let header = "YUV4MPEG2 W160 H122 F25:1 Ip A1:1 C444\n".len();
        assert_eq!(y4m, header + 90 * (6 + 160 * 122 * 3));
        let gif = image::open(dir.join("render.gif")).unwrap();
        assert_eq!((gif.width(), gif.height()), (160, 122));
        let png = image::open(dir.join("000045.png")).unwrap();
        assert_eq!((png.width(), png.height()), (160, 122));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_inputs_name_the_file() {
        let dir = std::env::temp_dir().join(format!("salam-render-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("bad.json");
        std::fs::write(&bad, "{\"schema\":\"fcp29\",\"frames\":[{\"1\":[1,2]}]}").unwrap();
        let mut a = args(&dir.join("out"));
        a.input = bad.clone();
        let e = format!("{:#}", run(a).err().unwrap());
        assert!(e.contains("bad.json") && e.contains("point 2"), "{e}");
        let mut a = args(&dir.join("out"));
        a.texture = Some(String::new());
        let e = format!("{:#}", run(a).err().unwrap());
        assert!(e.contains("--texture IMAGE"), "{e}");
        let salam = dir.join("bad.salam");
        std::fs::write(&salam, b"SALAM\x01garbage").unwrap();
        let mut a = args(&dir.join("out"));
        a.input = salam;
        assert!(run(a).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
