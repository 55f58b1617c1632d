//! Frame input: a folder of PNG/JPEG frames, a `.y4m` file, or y4m on stdin.
//!
//! Every source yields luma frames converted to `f32` once, here, because the
//! tracker samples each pixel many times and must not convert per access.
//! Errors name the file (and frame) so a user can find the bad input.

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

/// One luma frame, values 0..=255 (16-bit input is scaled down), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height` luma values, row by row.
    pub data: Vec<f32>,
}

impl Frame {
    /// A frame from raw values; `None` when the length does not match the size.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Option<Frame> {
        (data.len() == width * height && width > 0 && height > 0).then_some(Frame { width, height, data })
    }

    /// Pixel at integer coordinates, clamped to the border so that windows near
    /// the edge still have defined values.
    #[inline]
    pub fn at_clamped(&self, x: isize, y: isize) -> f32 {
        let xc = x.clamp(0, self.width as isize - 1) as usize;
        let yc = y.clamp(0, self.height as isize - 1) as usize;
        self.data[yc * self.width + xc]
    }

    /// Halves the resolution with a 2×2 box filter into `out` (reused so a
    /// pyramid costs no allocation per frame). Pixel `i` of the result covers
    /// pixels `2i, 2i+1` here, so its centre is at `2i + 0.5`.
    pub fn half_into(&self, out: &mut Frame) {
        self.half_roi_into(out, 0, usize::MAX, 0, usize::MAX);
    }

    /// Makes this a `w`×`h` frame, keeping its values when it already is
    /// one (the region passes below rely on it: what they do not compute
    /// stays from the last frame). The length is checked too: a caller may
    /// hand in a frame with its size set and no data yet.
    fn reshape(&mut self, w: usize, h: usize) {
        if self.width != w || self.height != h || self.data.len() != w * h {
            self.width = w;
            self.height = h;
            self.data.clear();
            self.data.resize(w * h, 0.0);
        }
    }

    /// As [`Frame::half_into`], computed only inside the half-resolution
    /// rectangle `x0..x1` × `y0..y1` (bit-identical there): a large face is
    /// tracked one octave down ([`crate::scale`]) and only the face is
    /// read. `out` keeps stale values elsewhere.
    pub fn half_roi_into(&self, out: &mut Frame, x0: usize, x1: usize, y0: usize, y1: usize) {
        let (w, h) = ((self.width / 2).max(1), (self.height / 2).max(1));
        out.reshape(w, h);
        if self.width < 2 || self.height < 2 {
            out.data.fill(self.data[0]);
            return;
        }
        let (x1, y1) = (x1.min(w), y1.min(h));
        let x0 = x0.min(x1);
        let sw = self.width;
        for y in y0.min(y1)..y1 {
            let r0 = &self.data[2 * y * sw + 2 * x0..2 * y * sw + 2 * x1];
            let r1 = &self.data[(2 * y + 1) * sw + 2 * x0..(2 * y + 1) * sw + 2 * x1];
            crate::simd::half_row(r0, r1, &mut out.data[y * w + x0..y * w + x1]);
        }
    }

    /// Quarter resolution (2×2 box twice, as two [`Frame::half_into`] calls
    /// would give) computed only inside the quarter-resolution rectangle
    /// `x0..x1` × `y0..y1`: the tracker needs the face, not the background,
    /// and this pass is memory-bound. `out` keeps stale values elsewhere.
    pub fn quarter_roi_into(&self, out: &mut Frame, x0: usize, x1: usize, y0: usize, y1: usize) {
        let (w, h) = ((self.width / 4).max(1), (self.height / 4).max(1));
        out.reshape(w, h);
        if self.width < 4 || self.height < 4 {
            out.data.fill(self.data[0]);
            return;
        }
        let (x1, y1) = (x1.min(w), y1.min(h));
        let sw = self.width;
        for y in y0.min(y1)..y1 {
            let rows: [&[f32]; 4] =
                std::array::from_fn(|k| &self.data[(4 * y + k) * sw + 4 * x0..(4 * y + k) * sw + 4 * x1]);
            let orow = &mut out.data[y * w + x0..y * w + x1];
            for (i, o) in orow.iter_mut().enumerate() {
                let mut acc = 0.0;
                for r in &rows {
                    let q = &r[4 * i..4 * i + 4];
                    acc += (q[0] + q[1]) + (q[2] + q[3]);
                }
                *o = acc * (1.0 / 16.0);
            }
        }
    }

    /// Asks the CPU to bring the pixels of the rectangle `centre ± half`
    /// (frame px, clamped to the frame) into cache, one hint per 64-byte
    /// line, without waiting for them: the tracker names the next windows
    /// it will search while it computes on the current one. Only a hint:
    /// it reads nothing and changes nothing.
    pub fn prefetch(&self, centre: [f32; 2], half: [f32; 2]) {
        #[cfg(target_arch = "x86_64")]
        {
            let clamp = |v: f32, n: usize| (v.max(0.0) as usize).min(n);
            let (x0, x1) =
                (clamp(centre[0] - half[0], self.width), clamp(centre[0] + half[0] + 2.0, self.width));
            let (y0, y1) =
                (clamp(centre[1] - half[1], self.height), clamp(centre[1] + half[1] + 2.0, self.height));
            if x0 >= x1 {
                return;
            }
            for y in y0..y1 {
                let row = &self.data[y * self.width + x0..y * self.width + x1];
                // Every 64-byte line the row touches, from the one its first float is in.
                let p = row.as_ptr().cast::<i8>();
                let skew = p as usize % 64;
                for line in 0..(skew + 4 * row.len()).div_ceil(64) {
                    // SAFETY: a prefetch is a hint and never faults; the
                    // address is only computed (wrapping), not dereferenced.
                    unsafe {
                        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
                        _mm_prefetch::<_MM_HINT_T0>(p.wrapping_sub(skew).wrapping_add(64 * line));
                    }
                }
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = (centre, half);
    }

    /// Bilinear sample at sub-pixel coordinates (border clamped): the tracker
    /// keeps positions in floats and cuts templates at sub-pixel offsets.
    #[inline]
    pub fn bilinear(&self, x: f32, y: f32) -> f32 {
        let w = self.width as isize;
        let h = self.height as isize;
        let x0f = ffloor(x) as f32;
        let y0f = ffloor(y) as f32;
        let fx = x - x0f;
        let fy = y - y0f;
        let x0 = x0f as isize;
        let y0 = y0f as isize;
        if x0 >= 0 && y0 >= 0 && x0 + 1 < w && y0 + 1 < h {
            let i = y0 as usize * self.width + x0 as usize;
            let d = &self.data;
            let top = d[i] + fx * (d[i + 1] - d[i]);
            let bot = d[i + self.width] + fx * (d[i + self.width + 1] - d[i + self.width]);
            top + fy * (bot - top)
        } else {
            let a = self.at_clamped(x0, y0);
            let b = self.at_clamped(x0 + 1, y0);
            let c = self.at_clamped(x0, y0 + 1);
            let e = self.at_clamped(x0 + 1, y0 + 1);
            let top = a + fx * (b - a);
            let bot = c + fx * (e - c);
            top + fy * (bot - top)
        }
    }
}

/// `floor` without a libm call (x86-64 without SSE4.1 has no floor
/// instruction, and the tracker floors twice per sampled pixel).
#[inline(always)]
pub fn ffloor(x: f32) -> i32 {
    let i = x as i32;
    i - i32::from(x < i as f32)
}

/// Why frames could not be read; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// The folder holds no PNG/JPEG frames (or the y4m stream has none).
    #[error("{0}: no frames (expected PNG/JPEG files, a frames/ folder, a .y4m file or - for y4m on stdin)")]
    NoFrames(PathBuf),
    /// The file could not be opened or read.
    #[error("{path}: cannot read: {msg}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// The OS or decoder message.
        msg: String,
    },
    /// The file is not a decodable image / frame.
    #[error("{path}: corrupt frame: {msg}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        msg: String,
    },
    /// A frame's size differs from the first frame's.
    #[error(
        "{path}: frame is {got_w}x{got_h}, but the first frame is {w}x{h}; all frames must have one size"
    )]
    SizeMismatch {
        /// The file.
        path: PathBuf,
        /// Width of this frame.
        got_w: usize,
        /// Height of this frame.
        got_h: usize,
        /// Width of the first frame.
        w: usize,
        /// Height of the first frame.
        h: usize,
    },
    /// A y4m stream ends inside a frame (a camera pipe stopped, a file cut
    /// short): the frames before it are whole.
    #[error("{path}: the input ends inside frame {frame} (truncated: {got} of {want} bytes)")]
    Truncated {
        /// The file (`-` for stdin).
        path: PathBuf,
        /// 1-based number of the cut frame.
        frame: usize,
        /// Bytes of it that came.
        got: usize,
        /// Bytes a frame has.
        want: usize,
    },
    /// A y4m stream we cannot read (bad header, or a colour space we do not support).
    #[error("{path}: {msg}")]
    Y4m {
        /// The file (`-` for stdin).
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
}

fn is_image(p: &Path) -> bool {
    matches!(
        p.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref(),
        Some("png" | "jpg" | "jpeg")
    )
}

/// BT.601 luma weights (Y′ = 0.299 R′ + 0.587 G′ + 0.114 B′): the Y′ a
/// JPEG stores, what a y4m camera pipe carries and what the references were
/// found on (OpenCV's IMREAD_GRAYSCALE). Rec. 709 weights (the `image`
/// crate's `to_luma`) weigh red 30 % less, so a lip or a flushed cheek has
/// another contrast than the tracker was tuned on.
pub const BT601: [f32; 3] = [0.299, 0.587, 0.114];

/// BT.601 luma of one 8-bit RGB pixel, 0..=255 as `f32`.
#[inline]
pub fn luma601(r: u8, g: u8, b: u8) -> f32 {
    BT601[0] * f32::from(r) + BT601[1] * f32::from(g) + BT601[2] * f32::from(b)
}

/// Decodes one image file to BT.601 luma `f32` (gray or colour, 8 or 16 bit).
///
/// A JPEG's luma is its own Y′ plane, decoded without the colour
/// conversion (the chroma planes are skipped, which is also faster): the
/// grey and the colour copy of a frame then give the tracker the same
/// values. Other colour images are weighed with [`BT601`]. A JPEG cut short
/// (no end-of-image marker) still decodes — the decoder fills the rest —
/// but is logged as a warning naming the file, since its lower part is
/// made up.
pub fn decode_image(path: &Path) -> Result<Frame, InputError> {
    let bytes =
        std::fs::read(path).map_err(|e| InputError::Unreadable { path: path.into(), msg: e.to_string() })?;
    let corrupt = |msg: String| InputError::Corrupt { path: path.into(), msg };
    if bytes.starts_with(&[0xFF, 0xD8]) {
        if !jpeg_has_end(&bytes) {
            tracing::warn!(
                "{}: JPEG is truncated ({} bytes, no end-of-image marker); its missing part is filled in",
                path.display(),
                bytes.len()
            );
        }
        if let Some(f) = jpeg_luma(&bytes) {
            return Ok(f);
        }
    }
    let img = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| corrupt(e.to_string()))?
        .decode()
        .map_err(|e| corrupt(e.to_string()))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data: Vec<f32> = match &img {
        image::DynamicImage::ImageLuma8(g) => g.as_raw().iter().map(|&v| f32::from(v)).collect(),
        image::DynamicImage::ImageLuma16(g) => g.as_raw().iter().map(|&v| f32::from(v) / 257.0).collect(),
        image::DynamicImage::ImageRgb8(c) => c.pixels().map(|p| luma601(p[0], p[1], p[2])).collect(),
        image::DynamicImage::ImageRgba8(c) => c.pixels().map(|p| luma601(p[0], p[1], p[2])).collect(),
        other => other
            .to_rgb32f()
            .pixels()
            .map(|p| 255.0 * (BT601[0] * p[0] + BT601[1] * p[1] + BT601[2] * p[2]))
            .collect(),
    };
    Frame::new(w, h, data).ok_or_else(|| corrupt("empty image".into()))
}

/// Whether a JPEG ends with its end-of-image marker (trailing padding
/// after it, which some cameras write, is allowed).
fn jpeg_has_end(bytes: &[u8]) -> bool {
    let tail = &bytes[bytes.len().saturating_sub(4096)..];
    tail.windows(2).any(|w| w == [0xFF, 0xD9])
}

/// A JPEG's Y′ plane (grey JPEGs: their one plane), or `None` when the
/// decoder cannot give luma directly (CMYK, YCCK), so the caller converts.
fn jpeg_luma(bytes: &[u8]) -> Option<Frame> {
    use zune_core::bytestream::ZCursor;
    use zune_core::colorspace::ColorSpace;
    use zune_core::options::DecoderOptions;
    let opts = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::Luma);
    let mut dec = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(bytes), opts);
    dec.decode_headers().ok()?;
    if !matches!(dec.input_colorspace()?, ColorSpace::YCbCr | ColorSpace::Luma) {
        return None;
    }
    let luma = dec.decode().ok()?;
    let (w, h) = dec.dimensions()?;
    Frame::new(w, h, luma.into_iter().map(f32::from).collect())
}

/// Largest y4m frame accepted, in pixels (8K UHD is 33.2 M): a header is
/// untrusted input and W×H sizes the frame buffer.
pub const Y4M_MAX_PIXELS: usize = 36 << 20;

/// Longest y4m header or FRAME line read; a stream without newlines must not
/// grow a line buffer without end.
const Y4M_MAX_LINE: u64 = 4096;

/// y4m stream geometry parsed from the header.
struct Y4mStream {
    reader: Box<dyn BufRead>,
    name: PathBuf,
    width: usize,
    height: usize,
    /// Bytes per sample (1, or 2 for 16-bit mono).
    bps: usize,
    /// Bytes after the luma plane in each frame (chroma, alpha).
    extra: usize,
    index: usize,
    buf: Vec<u8>,
    /// How the chroma planes after the luma are laid out.
    chroma: Chroma,
    /// Whether Y′CbCr spans 0..=255 (`XCOLORRANGE=FULL`) rather than the
    /// video range 16..=235 that cameras and ffmpeg write by default.
    full_range: bool,
    /// Frame 1 in colour, kept for the keyframe: a live call's photo is
    /// the camera's first picture, and a pipe cannot be read twice.
    first_colour: Option<image::RgbImage>,
}

/// The chroma layout of a y4m stream.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Chroma {
    /// No chroma (mono, mono16).
    None,
    /// Cb and Cr subsampled by `sx` across and `sy` down.
    Planes { sx: usize, sy: usize },
}

impl Y4mStream {
    fn open(reader: Box<dyn BufRead>, name: PathBuf) -> Result<(Y4mStream, Option<f64>), InputError> {
        let mut s = Y4mStream {
            reader,
            name,
            width: 0,
            height: 0,
            bps: 1,
            extra: 0,
            index: 0,
            buf: Vec::new(),
            chroma: Chroma::None,
            full_range: false,
            first_colour: None,
        };
        let header = s.read_line()?.ok_or_else(|| InputError::NoFrames(s.name.clone()))?;
        let bad = |msg: String| InputError::Y4m { path: s.name.clone(), msg };
        let mut tokens = header.split_ascii_whitespace();
        if tokens.next() != Some("YUV4MPEG2") {
            return Err(bad("not a y4m stream (header must start with YUV4MPEG2)".into()));
        }
        let mut fps = None;
        let mut colour = "420jpeg".to_string();
        for t in tokens {
            // Split after the first character, not byte: a token may start with any UTF-8.
            let mut chars = t.chars();
            let k = chars.next();
            let v = chars.as_str();
            match k {
                Some('W') => {
                    s.width = v.parse().map_err(|_| bad(format!("bad width {v:?} in y4m header")))?
                }
                Some('H') => {
                    s.height = v.parse().map_err(|_| bad(format!("bad height {v:?} in y4m header")))?
                }
                Some('F') => {
                    let (n, d) = v.split_once(':').unwrap_or((v, "1"));
                    let (n, d) = (n.parse::<f64>().ok(), d.parse::<f64>().ok());
                    if let (Some(n), Some(d)) = (n, d)
                        && n > 0.0
                        && d > 0.0
                    {
                        fps = Some(n / d);
                    }
                }
                Some('C') => colour = v.to_string(),
                Some('X') if v.eq_ignore_ascii_case("COLORRANGE=FULL") => s.full_range = true,
                _ => {}
            }
        }
        if s.width == 0 || s.height == 0 {
            return Err(bad("y4m header lacks W/H".into()));
        }
        if s.width.checked_mul(s.height).is_none_or(|px| px > Y4M_MAX_PIXELS) {
            return Err(bad(format!(
                "y4m frame {}x{} is larger than {} Mpixels",
                s.width,
                s.height,
                Y4M_MAX_PIXELS >> 20
            )));
        }
        let (w, h) = (s.width, s.height);
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        s.chroma = match colour.as_str() {
            "420jpeg" | "420paldv" | "420mpeg2" | "420" => Chroma::Planes { sx: 2, sy: 2 },
            "422" => Chroma::Planes { sx: 2, sy: 1 },
            "444" | "444alpha" => Chroma::Planes { sx: 1, sy: 1 },
            _ => Chroma::None,
        };
        s.extra = match colour.as_str() {
            "420jpeg" | "420paldv" | "420mpeg2" | "420" => 2 * cw * ch,
            "422" => 2 * cw * h,
            "444" => 2 * w * h,
            "444alpha" => 3 * w * h,
            "mono" => 0,
            "mono16" => {
                s.bps = 2;
                0
            }
            other => {
                return Err(bad(format!(
                    "unsupported y4m colour space C{other} (use 8-bit 420, 422, 444, mono or mono16, \
                     e.g. ffmpeg -pix_fmt yuv420p)"
                )));
            }
        };
        Ok((s, fps))
    }

    fn read_line(&mut self) -> Result<Option<String>, InputError> {
        let mut line = Vec::new();
        let n = (&mut self.reader)
            .take(Y4M_MAX_LINE)
            .read_until(b'\n', &mut line)
            .map_err(|e| InputError::Unreadable { path: self.name.clone(), msg: e.to_string() })?;
        if n == 0 {
            return Ok(None);
        }
        if n as u64 == Y4M_MAX_LINE && line.last() != Some(&b'\n') {
            return Err(InputError::Y4m {
                path: self.name.clone(),
                msg: format!("a y4m header or FRAME line longer than {Y4M_MAX_LINE} bytes"),
            });
        }
        Ok(Some(String::from_utf8_lossy(&line).trim_end().to_string()))
    }

    fn next_frame(&mut self) -> Result<Option<Frame>, InputError> {
        let Some(line) = self.read_line()? else { return Ok(None) };
        self.index += 1;
        if !line.starts_with("FRAME") {
            return Err(InputError::Y4m {
                path: self.name.clone(),
                msg: format!("frame {}: expected FRAME marker, found {:?}", self.index, truncate(&line)),
            });
        }
        let luma = self.width * self.height * self.bps;
        self.buf.resize(luma + self.extra * self.bps, 0);
        let mut got = 0;
        while got < self.buf.len() {
            match self.reader.read(&mut self.buf[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    return Err(InputError::Unreadable {
                        path: self.name.clone(),
                        msg: format!("frame {}: {e}", self.index),
                    });
                }
            }
        }
        if got < self.buf.len() {
            return Err(InputError::Truncated {
                path: self.name.clone(),
                frame: self.index,
                got,
                want: self.buf.len(),
            });
        }
        if self.index == 1 && self.bps == 1 {
            self.first_colour = self.colour();
        }
        let data = if self.bps == 1 {
            self.buf[..luma].iter().map(|&v| f32::from(v)).collect()
        } else {
            self.buf[..luma]
                .chunks_exact(2)
                .map(|c| f32::from(u16::from_le_bytes([c[0], c[1]])) / 257.0)
                .collect()
        };
        Ok(Frame::new(self.width, self.height, data))
    }
}

impl Y4mStream {
    /// The frame in `buf` as RGB (BT.601 matrix, video or full range,
    /// chroma taken at the nearest sample); `None` for mono streams.
    fn colour(&self) -> Option<image::RgbImage> {
        let Chroma::Planes { sx, sy } = self.chroma else { return None };
        let (w, h) = (self.width, self.height);
        let (cw, ch) = (w.div_ceil(sx), h.div_ceil(sy));
        let (y, rest) = self.buf.split_at(w * h);
        let (cb, cr) = (&rest[..cw * ch], &rest[cw * ch..2 * cw * ch]);
        let full = self.full_range;
        Some(image::RgbImage::from_fn(w as u32, h as u32, |x, yy| {
            let (x, yy) = (x as usize, yy as usize);
            let c = (yy / sy) * cw + x / sx;
            ycbcr_to_rgb(y[yy * w + x], cb[c], cr[c], full)
        }))
    }
}

/// One BT.601 Y′CbCr sample as RGB: `full` for 0..=255 luma and chroma
/// (JPEG's convention), else the video range (Y′ 16..=235, C 16..=240).
pub fn ycbcr_to_rgb(y: u8, cb: u8, cr: u8, full: bool) -> image::Rgb<u8> {
    let (y, cb, cr) = if full {
        (f32::from(y), f32::from(cb) - 128.0, f32::from(cr) - 128.0)
    } else {
        (
            (f32::from(y) - 16.0) * 255.0 / 219.0,
            (f32::from(cb) - 128.0) * 255.0 / 224.0,
            (f32::from(cr) - 128.0) * 255.0 / 224.0,
        )
    };
    let c = |v: f32| v.round().clamp(0.0, 255.0) as u8;
    image::Rgb([c(y + 1.402 * cr), c(y - 0.344_136 * cb - 0.714_136 * cr), c(y + 1.772 * cb)])
}

fn truncate(s: &str) -> String {
    s.chars().take(40).collect()
}

/// Decoded frames from the read-ahead thread, in order.
type Ahead = std::sync::mpsc::Receiver<Result<Frame, InputError>>;

enum Kind {
    Dir { paths: Vec<PathBuf>, next: usize, first: Option<Frame>, ahead: Option<Ahead> },
    Y4m(Box<Y4mStream>),
}

/// An iterator of luma frames from a folder, a `.y4m` file, or `-` (y4m on
/// stdin, for live pipelines such as
/// `ffmpeg -f v4l2 -i /dev/video0 -f yuv4mpegpipe -pix_fmt yuv420p - | salam track - …`:
/// colour, so the keyframe is too).
pub struct FrameSource {
    kind: Kind,
    width: usize,
    height: usize,
    fps: Option<f64>,
    name: PathBuf,
}

impl FrameSource {
    /// Opens `seq`: a sequence folder (with `frames/`), a folder of frames, a
    /// `.y4m` file, or `-` for stdin. The first frame's size fixes the size.
    pub fn open(seq: &Path) -> Result<FrameSource, InputError> {
        if seq.as_os_str() == "-" {
            let reader: Box<dyn BufRead> = Box::new(BufReader::with_capacity(1 << 20, std::io::stdin()));
            return Self::from_y4m(reader, PathBuf::from("-"));
        }
        if seq.is_file() {
            let f = File::open(seq)
                .map_err(|e| InputError::Unreadable { path: seq.into(), msg: e.to_string() })?;
            return Self::from_y4m(Box::new(BufReader::with_capacity(1 << 20, f)), seq.into());
        }
        let dir = if seq.join("frames").is_dir() { seq.join("frames") } else { seq.to_path_buf() };
        let paths = frame_paths(seq)?;
        let Some(p0) = paths.first() else { return Err(InputError::NoFrames(dir)) };
        let first = decode_image(p0)?;
        let fps = read_meta_fps(seq).or_else(|| dir.parent().and_then(read_meta_fps));
        Ok(FrameSource {
            width: first.width,
            height: first.height,
            kind: Kind::Dir { paths, next: 0, first: Some(first), ahead: None },
            fps,
            name: dir,
        })
    }

    /// Reads y4m from any reader (a file, stdin, or a test buffer).
    pub fn from_y4m(reader: Box<dyn BufRead>, name: PathBuf) -> Result<FrameSource, InputError> {
        let (s, fps) = Y4mStream::open(reader, name.clone())?;
        Ok(FrameSource { width: s.width, height: s.height, kind: Kind::Y4m(Box::new(s)), fps, name })
    }

    /// Frame width.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Frame height.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Frame rate from the y4m header or `meta.json`, if either gives one.
    pub fn fps(&self) -> Option<f64> {
        self.fps
    }

    /// Number of frames when known in advance (folders), for progress bars.
    pub fn len_hint(&self) -> Option<usize> {
        match &self.kind {
            Kind::Dir { paths, .. } => Some(paths.len()),
            Kind::Y4m(_) => None,
        }
    }

    /// The folder or file frames come from, for messages.
    pub fn name(&self) -> &Path {
        &self.name
    }

    /// Frame 1 in colour, for the keyframe (the photo texture mode
    /// warps): the first file decoded again as RGB, or a y4m stream's
    /// first frame once it has been read. `None` before that, for mono
    /// streams, or when the file cannot be read again; a grey image gives
    /// grey RGB.
    pub fn first_colour(&self) -> Option<image::RgbImage> {
        match &self.kind {
            Kind::Dir { paths, .. } => image::open(paths.first()?).ok().map(|i| i.to_rgb8()),
            Kind::Y4m(s) => s.first_colour.clone(),
        }
    }
}

/// Frames per second assumed when the input does not say (no y4m `F`, no
/// `meta.json`) and no `--fps` was given.
pub const DEFAULT_FPS: f64 = 25.0;

/// `fps`, or [`DEFAULT_FPS`] with a warning naming `name`: a folder of bare
/// frames has no rate, and a silent guess plays a 30 fps clip slow.
pub fn fps_or_default(fps: Option<f64>, name: &Path) -> f64 {
    match fps.filter(|f| f.is_finite() && *f > 0.0) {
        Some(f) => f,
        None => {
            tracing::warn!(
                "{}: no frame rate in the input (no y4m F, no meta.json); assuming {DEFAULT_FPS} fps, \
                 pass --fps to set it",
                name.display()
            );
            DEFAULT_FPS
        }
    }
}

/// The image files of a frame folder (`seq/frames/` when it exists, else
/// `seq`), in name order: the frames [`FrameSource::open`] reads.
pub fn frame_paths(seq: &Path) -> Result<Vec<PathBuf>, InputError> {
    let dir = if seq.join("frames").is_dir() { seq.join("frames") } else { seq.to_path_buf() };
    let rd = std::fs::read_dir(&dir)
        .map_err(|e| InputError::Unreadable { path: dir.clone(), msg: e.to_string() })?;
    let mut paths: Vec<PathBuf> =
        rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| is_image(p)).collect();
    paths.sort();
    if paths.is_empty() {
        return Err(InputError::NoFrames(dir));
    }
    Ok(paths)
}

fn read_meta_fps(dir: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(dir.join("meta.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v.get("fps")?.as_f64().filter(|f| f.is_finite() && *f > 0.0)
}

impl Iterator for FrameSource {
    type Item = Result<Frame, InputError>;

    fn next(&mut self) -> Option<Self::Item> {
        let (w, h) = (self.width, self.height);
        match &mut self.kind {
            Kind::Dir { paths, next, first, ahead } => {
                let i = *next;
                let path = paths.get(i)?;
                *next += 1;
                let f = match first.take() {
                    Some(f) => Ok(f),
                    None => {
                        // Decoding costs more than tracking: a thread decodes
                        // the next frames while this one is tracked.
                        let rx = ahead.get_or_insert_with(|| {
                            let rest = paths[i..].to_vec();
                            let (tx, rx) = std::sync::mpsc::sync_channel(3);
                            std::thread::spawn(move || {
                                for p in rest {
                                    if tx.send(decode_image(&p)).is_err() {
                                        break;
                                    }
                                }
                            });
                            rx
                        });
                        rx.recv().unwrap_or_else(|_| decode_image(path))
                    }
                };
                Some(f.and_then(|f| {
                    if f.width != w || f.height != h {
                        Err(InputError::SizeMismatch {
                            path: path.clone(),
                            got_w: f.width,
                            got_h: f.height,
                            w,
                            h,
                        })
                    } else {
                        Ok(f)
                    }
                }))
            }
            Kind::Y4m(s) => s.next_frame().transpose(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn y4m(header: &str, frames: usize, bytes: usize) -> Vec<u8> {
        let mut v = format!("{header}\n").into_bytes();
        for k in 0..frames {
            v.extend_from_slice(b"FRAME\n");
            v.extend((0..bytes).map(|i| ((i + k) % 251) as u8));
        }
        v
    }

    #[test]
    fn prefetch_takes_any_rectangle_without_reading_out_of_bounds() {
        let f = Frame::new(40, 30, vec![1.0; 1200]).unwrap();
        for (c, half) in [
            ([20.0, 15.0], [5.0, 5.0]),
            ([-10.0, -10.0], [4.0, 4.0]),
            ([39.5, 29.5], [30.0, 30.0]),
            ([100.0, 5.0], [3.0, 3.0]),
            ([f32::NAN, 5.0], [3.0, f32::INFINITY]),
        ] {
            f.prefetch(c, half);
        }
    }

    #[test]
    fn reads_y4m_420_and_fps() {
        let data = y4m("YUV4MPEG2 W4 H3 F30000:1001 Ip A1:1 C420jpeg", 2, 12 + 2 * 2 * 2);
        let src = FrameSource::from_y4m(Box::new(std::io::Cursor::new(data)), "t.y4m".into()).unwrap();
        assert!((src.fps().unwrap() - 29.97).abs() < 0.01);
        let frames: Vec<Frame> = src.map(|f| f.unwrap()).collect();
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[1].data[0], 1.0);
        assert_eq!((frames[0].width, frames[0].height), (4, 3));
    }

    #[test]
    fn rejects_unsupported_colour_and_truncation() {
        let data = y4m("YUV4MPEG2 W4 H4 F25:1 C420p10", 1, 10);
        let e = FrameSource::from_y4m(Box::new(std::io::Cursor::new(data)), "cam.y4m".into()).err().unwrap();
        assert!(e.to_string().starts_with("cam.y4m: unsupported y4m colour space C420p10"), "{e}");
        let mut data = y4m("YUV4MPEG2 W4 H4 F25:1 Cmono", 1, 16);
        data.truncate(data.len() - 3);
        let mut src = FrameSource::from_y4m(Box::new(std::io::Cursor::new(data)), "cam.y4m".into()).unwrap();
        let e = src.next().unwrap().unwrap_err().to_string();
        assert_eq!(e, "cam.y4m: the input ends inside frame 1 (truncated: 13 of 16 bytes)");
    }

    #[test]
    fn a_y4m_camera_keeps_frame_one_in_colour() {
        // 2x2 frame, 4:2:0: one chroma sample, a red (video range: Y 81, Cb 90, Cr 240).
        let mut data = b"YUV4MPEG2 W2 H2 F25:1 C420jpeg\nFRAME\n".to_vec();
        data.extend_from_slice(&[81, 81, 81, 81, 90, 240]);
        data.extend_from_slice(b"FRAME\n");
        data.extend_from_slice(&[16, 16, 16, 16, 128, 128]);
        let mut src = FrameSource::from_y4m(Box::new(std::io::Cursor::new(data)), "cam.y4m".into()).unwrap();
        assert!(src.first_colour().is_none(), "nothing read yet");
        let _ = src.next().unwrap().unwrap();
        let _ = src.next().unwrap().unwrap();
        let rgb = src.first_colour().unwrap();
        let p = rgb.get_pixel(1, 1);
        assert!(p[0] > 240 && p[1] < 15 && p[2] < 15, "frame 1 is red, not frame 2's black: {p:?}");
        let mono = y4m("YUV4MPEG2 W4 H3 F25:1 Cmono", 1, 12);
        let mut src = FrameSource::from_y4m(Box::new(std::io::Cursor::new(mono)), "m.y4m".into()).unwrap();
        let _ = src.next();
        assert!(src.first_colour().is_none());
    }

    #[test]
    fn a_jpeg_without_its_end_marker_is_seen_as_cut() {
        assert!(jpeg_has_end(&[0xFF, 0xD8, 1, 2, 0xFF, 0xD9]));
        assert!(jpeg_has_end(&[0xFF, 0xD8, 1, 2, 0xFF, 0xD9, 0, 0]), "padding after the end is fine");
        assert!(!jpeg_has_end(&[0xFF, 0xD8, 1, 2, 3, 4]));
    }

    #[test]
    fn colour_is_weighed_as_bt601() {
        assert!((luma601(255, 0, 0) - 76.245).abs() < 1e-3);
        assert!((luma601(0, 255, 0) - 149.685).abs() < 1e-3);
        assert!((luma601(10, 10, 10) - 10.0).abs() < 1e-4);
    }

    #[test]
    fn bilinear_interpolates_between_pixels() {
        let f = Frame::new(2, 2, vec![0.0, 10.0, 20.0, 30.0]).unwrap();
        assert_eq!(f.bilinear(0.5, 0.5), 15.0);
        assert_eq!(f.bilinear(1.0, 0.0), 10.0);
        assert_eq!(f.bilinear(5.0, -3.0), 10.0);
    }
}
