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
    #[error("camera frame of {got} samples, the stream is {want:?} px")]
    Size {
        /// The frame's sample count.
        got: usize,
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
        Params { threshold: 6.0, persist: 2, mouth_side: 40, step: 8, bytes_per_s: 110.0, burst_bytes: 250.0 }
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

    /// Looks at one frame: `decoded` is what the receivers decode for it,
    /// `camera` the luma the camera saw (row by row, the stream's size).
    /// Returns the patches to send with it (the receiver's bank then holds
    /// them, here too).
    pub fn frame(&mut self, decoded: &DecodedFrame, camera: &[f32]) -> Result<Vec<Patch>, PatchError> {
        let (w, h) = self.player.size();
        if camera.len() != (w * h) as usize {
            return Err(PatchError::Size { got: camera.len(), want: (w, h) });
        }
        self.stats.frames += 1;
        if decoded.face_lost {
            self.run = [0; 3];
            return Ok(vec![]);
        }
        let mesh = self.player.model().pose(&decoded.fcps);
        let shape = bank::normalised(self.player.model(), &decoded.fcps);
        let mut out = vec![];
        for r in PatchRegion::ALL {
            if let Some((p, _)) = self.player.bank().nearest(r, &shape) {
                self.used[usize::from(p.slot)] = Some(decoded.index);
            }
            let b = region_box(&mesh, &self.triangles[r as usize]);
            let err = self.window_error(&decoded.fcps, &mesh, camera, b);
            self.stats.error_sum[r as usize] += f64::from(err);
            self.run[r as usize] = if err > self.params.threshold { self.run[r as usize] + 1 } else { 0 };
            if self.run[r as usize] < self.params.persist || !self.player.bank().away_from_neutral(r, &shape)
            {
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

    /// Mean absolute luma error of the receivers' picture in box `b`.
    fn window_error(&self, fcps: &fap::FcpSet, mesh: &Mesh, camera: &[f32], b: [f32; 4]) -> f32 {
        let (w, h) = self.player.size();
        let x0 = (b[0].floor().max(0.0) as u32).min(w);
        let y0 = (b[1].floor().max(0.0) as u32).min(h);
        let x1 = (b[2].ceil().max(0.0) as u32).min(w);
        let y1 = (b[3].ceil().max(0.0) as u32).min(h);
        if x1 <= x0 || y1 <= y0 {
            return 0.0;
        }
        let Some(shown) = self.player.render_window(fcps, mesh, [x0, y0, x1 - x0, y1 - y0]) else {
            return 0.0;
        };
        let mut sum = 0.0f64;
        for (x, y, p) in shown.enumerate_pixels() {
            let c = camera[((y0 + y) * w + x0 + x) as usize];
            sum += f64::from((luma_of(p) - c).abs());
        }
        (sum / f64::from((x1 - x0) * (y1 - y0))) as f32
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

#[cfg(test)]
mod tests {
    use super::*;
    use fap::codec::{Encoder, Params as CodecParams};

    fn sample() -> (Vec<Packet>, Vec<u8>, std::path::PathBuf) {
        let seq =
            std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
        let t = fap::Tracks::from_json(&std::fs::read_to_string(seq.join("fcp_gt.json")).unwrap()).unwrap();
        let first = image::open(seq.join("frames/000001.jpg")).unwrap();
        let blob = crate::keyframe::keyframe(&first, &t.frames[0], crate::keyframe::KEYFRAME_BUDGET)
            .unwrap()
            .encode();
        let mut enc = Encoder::new(
            CodecParams { frames_per_packet: 4, ..CodecParams::default() },
            &t.frames[0],
            25.0,
            640,
            490,
        );
        let mut packets = vec![enc.header()];
        for (k, f) in t.frames.iter().enumerate() {
            packets.extend(enc.push(f, None, k as u64 * 40_000));
        }
        packets.extend(enc.finish());
        (packets, blob, seq)
    }

    #[test]
    fn patches_go_before_their_frame_within_budget_and_change_no_fap() {
        let (packets, blob, seq) = sample();
        // A low threshold so the synthetic sample's mouth asks for patches.
        let params = Params { threshold: 2.0, ..Params::default() };
        let (with, stats) = for_clip(packets.clone(), &blob, &seq, params.clone()).unwrap();
        let patches: Vec<&Patch> = with
            .iter()
            .filter_map(|p| match p {
                Packet::Patch(x) => Some(x),
                _ => None,
            })
            .collect();
        assert!(!patches.is_empty(), "{stats:?}");
        assert_eq!(patches.len(), stats.patches.iter().sum::<usize>());
        let bytes: usize = patches.iter().map(|p| Packet::Patch((*p).clone()).encode().len()).sum();
        assert_eq!(bytes, stats.bytes);
        let secs = stats.frames as f64 / 25.0;
        assert!(bytes as f64 <= params.burst_bytes + params.bytes_per_s * secs, "{bytes} B in {secs} s");
        assert!(
            patches
                .iter()
                .all(|p| p.pixels().is_ok() && Packet::decode(&Packet::Patch((*p).clone()).encode()).is_ok())
        );
        // The face decodes exactly as without them.
        let a = fap::codec::decode_packets(&packets).unwrap().1;
        let b = fap::codec::decode_packets(&with).unwrap().1;
        assert_eq!(a, b);
    }

    #[test]
    fn a_frame_of_the_wrong_size_is_an_error() {
        let (packets, blob, _) = sample();
        let Packet::Header(h) = &packets[0] else { panic!("header first") };
        let mut c = Chooser::new(h, &blob, Params::default()).unwrap();
        let (_, d) = fap::codec::decode_packets(&packets).unwrap();
        assert!(matches!(c.frame(&d[0], &[0.0; 10]), Err(PatchError::Size { .. })));
    }
}
