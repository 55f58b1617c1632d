//! Choosing appearance patches (issue 29 item 4, `proto/SPEC.md` §4.8): the
//! sender runs the receiver's own renderer ([`receiver::Player`], the same
//! crate and the same bank) on exactly what it sends, compares each region
//! (the mouth, each eye) with the camera frame, and when a region stays wrong
//! — its mean luma error above a threshold for a few frames running, with
//! whatever the bank already holds — it sends that region once as a patch,
//! taken under the mesh the receiver poses, tagged with the frame's FAPs.
//! A byte budget keeps the patches' share of the stream bounded.
//!
//! Model-aided coding (Eisert, Wiegand and Girod 2000) with image samples
//! chosen by the mouth's parameters (Cosatto and Graf 2000).

use fap::codec::DecodedFrame;
use fap::packet::{Packet, StreamHeader};
use fap::patch::{BANK_SLOTS, MAX_SIDE, Patch, PatchRegion};
use receiver::bank::{self, grid_coords, key_fcps, region_triangles};
use receiver::render::{self, Overlay, RenderOptions};
use receiver::{Mesh, Mode, Player, PlayerError, Texture};
use thiserror::Error;

/// Why patches cannot be chosen for a stream.
#[derive(Debug, Error)]
pub enum PatchError {
    /// The stream header or keyframe does not make a textured player.
    #[error("{0}")]
    Player(#[from] PlayerError),
    /// The camera frames cannot be read.
    #[error("{0}")]
    Input(#[from] crate::input::InputError),
    /// The stream does not decode (a bug: it is the encoder's own).
    #[error("{0}")]
    Codec(#[from] fap::codec::CodecError),
    /// The stream has no header.
    #[error("the stream has no header")]
    NoHeader,
    /// A camera frame's size differs from the stream's.
    #[error("camera frame of {got:?} px, the stream is {want:?}")]
    Size {
        /// The frame's size.
        got: (usize, usize),
        /// The stream's.
        want: (u32, u32),
    },
}

/// The chooser's constants (chosen on a tuning subset of the real clips:
/// docs/patches.md says which).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// A region is wrong while its mean absolute luma error (0–255) over its
    /// box exceeds this.
    pub threshold: f32,
    /// …for this many frames running (a one-frame glitch costs no patch).
    pub persist: usize,
    /// Most samples across the mouth patch (the eye patches get half).
    pub mouth_side: u16,
    /// Luma quantisation step of the samples.
    pub step: u8,
    /// Patch bytes allowed per second of stream, on average.
    pub bytes_per_s: f64,
    /// Patch bytes allowed at once beyond the average (the first patch).
    pub burst_bytes: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params { threshold: 9.0, persist: 2, mouth_side: 40, step: 8, bytes_per_s: 120.0, burst_bytes: 400.0 }
    }
}

/// What the chooser did over a stream.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stats {
    /// Patches sent per region (wire order).
    pub patches: [usize; 3],
    /// Bytes of patch packets sent.
    pub bytes: usize,
    /// Sum over frames of each region's error with the bank as it was.
    pub error_sum: [f64; 3],
    /// Frames looked at.
    pub frames: usize,
}

/// The sender's render-and-compare loop for one stream.
pub struct Chooser {
    player: Player,
    triangles: [Vec<bool>; 3],
    params: Params,
    fps: f64,
    run: [usize; 3],
    /// Frame each slot was last the nearest for a frame (replacement order).
    used: Vec<Option<u32>>,
    stats: Stats,
}

fn luma_of(p: &image::Rgb<u8>) -> f32 {
    0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2])
}

/// The bounding box of a region's triangles in `mesh`, px (x0, y0, x1, y1).
fn region_box(mesh: &Mesh, tris: &[bool]) -> [f32; 4] {
    let mut b = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
    for (t, _) in mesh.topology.triangles.iter().zip(tris).filter(|(_, on)| **on) {
        for &i in t {
            let v = mesh.vertices[usize::from(i)];
            b = [b[0].min(v[0]), b[1].min(v[1]), b[2].max(v[0]), b[3].max(v[1])];
        }
    }
    b
}

impl Chooser {
    /// A chooser for the stream `header` starts with, whose receivers have
    /// the keyframe `blob`.
    pub fn new(header: &StreamHeader, blob: &[u8], params: Params) -> Result<Chooser, PatchError> {
        let mut player = Player::from_header(header, Mode::Independent)?;
        player.set_keyframe(blob)?;
        let triangles = region_triangles(player.model());
        let fps = if header.fps.is_finite() && header.fps > 0.0 { f64::from(header.fps) } else { 25.0 };
        Ok(Chooser {
            player,
            triangles,
            params,
            fps,
            run: [0; 3],
            used: vec![None; usize::from(BANK_SLOTS)],
            stats: Stats::default(),
        })
    }

    /// What was sent and measured so far.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// The receiver's player, bank included, as it stands.
    pub fn player(&self) -> &Player {
        &self.player
    }

    /// Looks at one frame: `decoded` is what the receivers decode for it,
    /// `camera` the luma the camera saw (row by row, the stream's size).
    /// Returns the patches to send with it (the receiver's bank then holds
    /// them, here too).
    pub fn frame(&mut self, decoded: &DecodedFrame, camera: &[f32]) -> Result<Vec<Patch>, PatchError> {
        let (w, h) = self.player.size();
        if camera.len() != (w * h) as usize {
            return Err(PatchError::Size { got: (camera.len(), 1), want: (w, h) });
        }
        self.stats.frames += 1;
        if decoded.face_lost {
            self.run = [0; 3];
            return Ok(vec![]);
        }
        let shown = self.player.render(&decoded.fcps, None);
        let mesh = self.player.model().pose(&decoded.fcps);
        let shape = bank::normalised(self.player.model(), &decoded.fcps);
        let mut out = vec![];
        for r in PatchRegion::ALL {
            if let Some((p, _)) = self.player.bank().nearest(r, &shape) {
                self.used[usize::from(p.slot)] = Some(decoded.index);
            }
            let b = region_box(&mesh, &self.triangles[r as usize]);
            let err = box_error(&shown, camera, w, b);
            self.stats.error_sum[r as usize] += f64::from(err);
            self.run[r as usize] = if err > self.params.threshold { self.run[r as usize] + 1 } else { 0 };
            if self.run[r as usize] < self.params.persist {
                continue;
            }
            let Some(p) = self.take(r, decoded, camera, &mesh) else { continue };
            let bytes = Packet::Patch(p.clone()).encode().len();
            let allowed =
                self.params.burst_bytes + self.params.bytes_per_s * (self.stats.frames as f64 / self.fps);
            if (self.stats.bytes + bytes) as f64 > allowed {
                continue;
            }
            self.stats.bytes += bytes;
            self.stats.patches[r as usize] += 1;
            self.run[r as usize] = 0;
            self.used[usize::from(p.slot)] = Some(decoded.index);
            self.player.add_patch(p.clone())?;
            out.push(p);
        }
        Ok(out)
    }

    /// The slot a new patch goes to: a free one, else the one unused longest.
    fn slot(&self) -> u8 {
        let i = (0..self.used.len()).min_by_key(|&i| self.used[i].map_or(-1, i64::from)).unwrap_or(0);
        i as u8
    }

    /// Cuts region `r` of the camera frame out as a patch: sampled under the
    /// mesh the receiver poses for this frame, laid out in the normalised
    /// frame of the patch's own state.
    fn take(&self, r: PatchRegion, d: &DecodedFrame, camera: &[f32], mesh: &Mesh) -> Option<Patch> {
        let key: Vec<(u8, i32)> =
            r.faps().iter().map(|&f| (f, d.faps.get(f))).filter(|(_, v)| *v != 0).collect();
        let model = self.player.model();
        let at = model.pose(&key_fcps(self.player.neutral(), &key));
        let tris = &self.triangles[r as usize];
        let b = region_box(&at, tris);
        if b[0] > b[2] {
            return None;
        }
        let side = if r == PatchRegion::Mouth { self.params.mouth_side } else { self.params.mouth_side / 2 };
        let side = f32::from(side.clamp(4, MAX_SIDE));
        let origin = [(b[0] - 1.0).floor() as i32, (b[1] - 1.0).floor() as i32];
        let span = [b[2] + 1.0 - origin[0] as f32, b[3] + 1.0 - origin[1] as f32];
        let pitch = (4.0 * span[0].max(span[1]) / side).ceil().clamp(4.0, 255.0) as u8;
        let per = f32::from(pitch) / 4.0;
        let size = [
            (span[0] / per).ceil().clamp(1.0, 128.0) as u16,
            (span[1] / per).ceil().clamp(1.0, 128.0) as u16,
        ];
        let (w, h) = self.player.size();
        let px: Vec<u8> = camera.iter().map(|v| v.round().clamp(0.0, 255.0) as u8).collect();
        let cam =
            Texture::from_image(&image::DynamicImage::ImageLuma8(image::GrayImage::from_raw(w, h, px)?));
        let grid = Mesh {
            vertices: grid_coords(&at, origin, pitch),
            width: u32::from(size[0]),
            height: u32::from(size[1]),
            ..at.clone()
        };
        let all = vec![true; tris.len()];
        let o = Overlay { texture: &cam, coords: &mesh.vertices, triangles: &all };
        let img = render::textured_with(
            &grid,
            model.neutral_mesh(),
            &cam,
            u32::from(size[0]),
            u32::from(size[1]),
            &RenderOptions::default(),
            &[o],
        );
        let luma: Vec<u8> = img.pixels().map(|p| luma_of(p).round() as u8).collect();
        Patch::code(self.slot(), r, d.index, key, origin, size, pitch, self.params.step, &luma)
    }
}

/// Adds patches to a coded clip (`salam encode --patches`): decodes
/// `packets` as a receiver does, runs the chooser on every frame with the
/// camera frames of `seq`, and puts each patch just before the packet that
/// holds its frame, so a receiver has it from that frame on.
pub fn for_clip(
    packets: Vec<Packet>,
    blob: &[u8],
    seq: &std::path::Path,
    params: Params,
) -> Result<(Vec<Packet>, Stats), PatchError> {
    let Some(Packet::Header(header)) = packets.first() else { return Err(PatchError::NoHeader) };
    let mut chooser = Chooser::new(header, blob, params)?;
    let (_, decoded) = fap::codec::decode_packets(&packets)?;
    let mut camera = crate::input::FrameSource::open(seq)?;
    let mut chosen: Vec<Patch> = vec![];
    for d in &decoded {
        let Some(f) = camera.next() else { break };
        chosen.extend(chooser.frame(d, &f?.data)?);
    }
    let mut dec: Option<fap::codec::Decoder> = None;
    let mut pending = chosen.into_iter().peekable();
    let mut out = Vec::with_capacity(packets.len() + pending.len());
    for p in packets {
        if let Packet::Header(h) = &p {
            dec = Some(fap::codec::Decoder::new(h)?);
        }
        let last = match dec.as_mut() {
            Some(d) => d.feed(&p)?.last().map(|f| f.index),
            None => None,
        };
        if let Some(last) = last {
            while let Some(patch) = pending.next_if(|q| q.frame <= last) {
                out.push(Packet::Patch(patch));
            }
        }
        out.push(p);
    }
    out.extend(pending.map(Packet::Patch));
    Ok((out, chooser.stats.clone()))
}

/// Mean absolute luma difference between `shown` and `camera` over box `b`.
fn box_error(shown: &image::RgbImage, camera: &[f32], w: u32, b: [f32; 4]) -> f32 {
    let (iw, ih) = (shown.width() as i64, shown.height() as i64);
    let x0 = (b[0].floor() as i64).clamp(0, iw);
    let x1 = (b[2].ceil() as i64).clamp(0, iw);
    let y0 = (b[1].floor() as i64).clamp(0, ih);
    let y1 = (b[3].ceil() as i64).clamp(0, ih);
    let (mut sum, mut n) = (0.0f64, 0usize);
    for y in y0..y1 {
        for x in x0..x1 {
            let s = luma_of(shown.get_pixel(x as u32, y as u32));
            let c = camera[(y * i64::from(w) + x) as usize];
            sum += f64::from((s - c).abs());
            n += 1;
        }
    }
    if n == 0 { 0.0 } else { (sum / n as f64) as f32 }
}
