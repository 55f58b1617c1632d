//! The FAP codec: [`Encoder`] turns FCP frames into [`Packet`]s, [`Decoder`]
//! turns packets back into FAP values and FCPs.
//!
//! Stages (each its own module, testable alone): [`crate::mapping`] (FCP →
//! float FAPs, with the head closed-loop: expression FAPs are measured
//! against the *decoded* head pose), [`crate::quant`], [`crate::predict`]
//! (I/P closed loop), [`crate::bitstream`] + [`crate::entropy`] (adaptive
//! range coding with per-FAP contexts), [`crate::packet`] (envelope).
//!
//! An I-frame always starts a packet, and every model is reset there, so a
//! decoder may join at any packet with `intra` set; a P packet without a
//! preceding I (or after a gap in `seq`) is an error, not garbage.

use crate::bitstream::{Contexts, Costs, Layout, read_frame, write_frame};
use crate::entropy::{RangeDecoder, RangeEncoder};
use crate::faps::{CHANNELS, FapFrame, channel};
use crate::mapping::{NeutralModel, Similarity};
use crate::packet::{FORMAT_VERSION, FramePacket, Packet, StreamHeader};
use crate::predict::{Limits, Predictor};
use crate::quant::{MAX_STEP, step_for};
use crate::schema::{FcpSet, NUM_FCP};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Version of the payload bitstream inside a format-1 envelope.
pub const BITSTREAM_VERSION: u8 = 2;

/// Packet flag bit 0: the face was lost in at least one frame of the packet.
pub const FLAG_FACE_LOST: u8 = 1;

/// Encoder settings. `qscale`, `keyint`, `frames_per_packet` and
/// `lost_below` apply to both encoders; `hold`, `smoothing` and
/// `rate_budget` steer only the live one (the file encoder, [`encode_clip`]
/// with look-ahead, chooses levels by [`crate::lookahead`] instead).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Global quantiser scale: every expression channel's step is qscale × ES0 / 1024 px
    /// (see [`crate::quant::step_for`]).
    pub qscale: u16,
    /// An I-frame at least every `keyint` frames (late joiners wait at most this long).
    pub keyint: u32,
    /// Frames per packet (1 = lowest latency; more = less header overhead).
    pub frames_per_packet: u8,
    /// A frame is "face lost" when the mean confidence of the tracked points is below this.
    pub lost_below: f32,
    /// A P-frame keeps a channel's previous value while the input is within
    /// `hold` steps of it (0.5 = plain rounding, MPEG-4's quantiser; head
    /// channels [`HEAD_HOLD`] times that; [`Params::rate_budget`] may widen it).
    pub hold: f32,
    /// When a channel must move, it moves to an exponentially smoothed input
    /// (this is the smoothing factor; 1 = no smoothing), kept within half the
    /// hold band of the input: tracker jitter then does not retrigger it at
    /// once. Encoder-only; the decoder never sees it.
    pub smoothing: f32,
    /// Payload rate (bit/s) above which the encoder widens the hold band, by
    /// up to [`MAX_BOOST`] steps, while the running mean error of the tracked
    /// points stays under [`ERROR_TARGET`]; 0 = never (a plain quantiser).
    /// Encoder-only.
    pub rate_budget: f32,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            qscale: 32,
            keyint: 50,
            frames_per_packet: 1,
            lost_below: 0.25,
            hold: 0.5,
            smoothing: 0.3,
            rate_budget: RATE_BUDGET as f32,
        }
    }
}

/// One coded channel as the header lists it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChannelSpec {
    /// FAP number.
    pub fap: u8,
    /// Quantiser step in the FAP's unit.
    pub step: u32,
}

/// What `StreamHeader::codec` holds (postcard): everything a decoder needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CodecHeader {
    /// [`BITSTREAM_VERSION`].
    pub bitstream: u8,
    /// The encoder's qscale (informative; steps below are normative).
    pub qscale: u16,
    /// The encoder's keyint (informative).
    pub keyint: u32,
    /// The encoder's frames per packet (informative).
    pub frames_per_packet: u8,
    /// Neutral FCPs, face frame, FAPU.
    pub model: NeutralModel,
    /// Coded channels in coding order.
    pub channels: Vec<ChannelSpec>,
}

impl CodecHeader {
    /// Reads and checks the codec header inside a stream header.
    pub fn from_stream(h: &StreamHeader) -> Result<CodecHeader, CodecError> {
        if h.version != FORMAT_VERSION {
            return Err(CodecError::Version { got: h.version });
        }
        let header: CodecHeader =
            postcard::from_bytes(&h.codec).map_err(|e| CodecError::Header(e.to_string()))?;
        validate(&header)?;
        Ok(header)
    }
}

/// Why a stream cannot be decoded.
#[derive(Debug, Error, PartialEq)]
pub enum CodecError {
    /// The envelope's format version is not ours.
    #[error("stream format version {got}, expected {FORMAT_VERSION}")]
    Version {
        /// Version found.
        got: u16,
    },
    /// The header's codec bytes are malformed.
    #[error("bad codec header: {0}")]
    Header(String),
    /// A P packet arrived before any I packet (or after an error).
    #[error(
        "packet {seq}: predicted packet without a preceding intra packet (wait for the next intra packet)"
    )]
    NoIntra {
        /// The packet's seq.
        seq: u32,
    },
    /// A packet is missing between the last one and this one.
    #[error(
        "packet {got}: expected frame {expected} next (a packet was lost; wait for the next intra packet)"
    )]
    Gap {
        /// Frame number expected.
        expected: u32,
        /// Frame number of this packet.
        got: u32,
    },
    /// A packet with no frames.
    #[error("packet {seq}: frame count 0")]
    Empty {
        /// The packet's seq.
        seq: u32,
    },
    /// The payload decoded to values no encoder writes.
    #[error("packet {seq}, frame {frame}: corrupt payload ({what})")]
    Corrupt {
        /// The packet's seq.
        seq: u32,
        /// Frame within the packet.
        frame: u32,
        /// What was wrong.
        what: String,
    },
    /// No stream header before the first frame packet.
    #[error("frame packet before any stream header")]
    NoHeader,
}

/// One decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedFrame {
    /// Frame number (0-based, from the packet's `seq`).
    pub index: u32,
    /// All 29 FCPs (image pixels) synthesised from the FAPs.
    pub fcps: FcpSet,
    /// Decoded FAP values (derived FAPs filled in).
    pub faps: FapFrame,
    /// The tracker had lost the face.
    pub face_lost: bool,
}

struct Setup {
    layout: Layout,
    limits: Vec<Limits>,
    head_idx: [Option<usize>; 4],
}

fn setup(channels: &[ChannelSpec]) -> Setup {
    let faps: Vec<u8> = channels.iter().map(|c| c.fap).collect();
    let limits = channels
        .iter()
        .map(|c| {
            let ch = channel(c.fap);
            Limits {
                step: c.step,
                irange: ch.map_or(0, |x| i32::from(x.irange)),
                prange: ch.map_or(0, |x| i32::from(x.prange)),
            }
        })
        .collect();
    let pos = |f: u8| faps.iter().position(|&x| x == f);
    Setup { head_idx: [pos(50), pos(71), pos(69), pos(70)], layout: Layout::new(&faps), limits }
}

struct OpenPacket {
    seq: u32,
    timestamp_us: u64,
    intra: bool,
    flags: u8,
    count: u8,
    enc: RangeEncoder,
}

/// Running totals of an [`Encoder`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EncoderStats {
    /// Frames pushed.
    pub frames: u64,
    /// Of which I-frames.
    pub intra_frames: u64,
    /// Packets emitted.
    pub packets: u64,
    /// Payload bytes emitted.
    pub payload_bytes: u64,
    /// Envelope bytes emitted (postcard-encoded packets, payload included).
    pub packet_bytes: u64,
    /// Estimated payload bits per coded channel (coding order) and on flags.
    pub costs: Costs,
}

/// What [`Encoder`] codes for one frame.
#[derive(Clone, Copy)]
enum Input<'a> {
    /// Tracked points: the live encoder decides the levels.
    Points(&'a FcpSet),
    /// Accumulated levels decided beforehand.
    Levels(&'a [i32]),
}

/// Turns FCP frames into packets.
pub struct Encoder {
    params: Params,
    header: CodecHeader,
    fps: f32,
    width: u16,
    height: u16,
    s: Setup,
    ctx: Contexts,
    pred: Predictor,
    smooth: Vec<f64>,
    rc: RateControl,
    frame: u32,
    since_intra: u32,
    force_intra: bool,
    open: Option<OpenPacket>,
    last: FapFrame,
    stats: EncoderStats,
}

impl Encoder {
    /// An encoder whose neutral face is `neutral` (normally frame 1).
    pub fn new(params: Params, neutral: &FcpSet, fps: f32, width: u16, height: u16) -> Encoder {
        let mut params = params;
        params.qscale = params.qscale.max(1);
        params.keyint = params.keyint.max(1);
        params.frames_per_packet = params.frames_per_packet.max(1);
        let model = NeutralModel::new(neutral);
        let channels: Vec<ChannelSpec> = CHANNELS
            .iter()
            .map(|c| ChannelSpec { fap: c.fap, step: step_for(c, params.qscale, &model) })
            .collect();
        let header = CodecHeader {
            bitstream: BITSTREAM_VERSION,
            qscale: params.qscale,
            keyint: params.keyint,
            frames_per_packet: params.frames_per_packet,
            model,
            channels,
        };
        let s = setup(&header.channels);
        let n = header.channels.len();
        let rc = RateControl::new(fps, params.rate_budget);
        let stats = EncoderStats { costs: Costs { channel: vec![0.0; n], flags: 0.0 }, ..Default::default() };
        Encoder {
            params,
            header,
            fps,
            width,
            height,
            s,
            ctx: Contexts::new(n),
            pred: Predictor::new(n),
            smooth: vec![0.0; n],
            rc,
            frame: 0,
            since_intra: 0,
            force_intra: false,
            open: None,
            last: FapFrame::default(),
            stats,
        }
    }

    /// The codec header (what the stream header's `codec` bytes hold).
    pub fn codec_header(&self) -> &CodecHeader {
        &self.header
    }

    /// The stream header packet; `keyframe_jpeg` is an optional texture image.
    pub fn header(&self, keyframe_jpeg: Option<Vec<u8>>) -> Packet {
        Packet::Header(StreamHeader {
            version: FORMAT_VERSION,
            fps: self.fps,
            width: self.width,
            height: self.height,
            codec: postcard::to_allocvec(&self.header).unwrap_or_default(),
            keyframe_jpeg,
        })
    }

    /// Makes the next frame an I-frame (a viewer joined or fell behind).
    pub fn request_intra(&mut self) {
        self.force_intra = true;
    }

    /// The decoded FAPs of the last pushed frame, exactly as a decoder will see them.
    pub fn last_decoded(&self) -> &FapFrame {
        &self.last
    }

    /// Totals so far.
    pub fn stats(&self) -> &EncoderStats {
        &self.stats
    }

    /// Codes one frame; returns a packet when one is complete.
    pub fn push(
        &mut self,
        fcps: &FcpSet,
        confidence: Option<&[f32; NUM_FCP]>,
        timestamp_us: u64,
    ) -> Option<Packet> {
        self.push_inner(Input::Points(fcps), confidence, timestamp_us)
    }

    /// Codes one frame at levels chosen beforehand ([`crate::lookahead::plan`]:
    /// the accumulated level of every channel, coding order).
    pub fn push_planned(
        &mut self,
        planned: &[i32],
        confidence: Option<&[f32; NUM_FCP]>,
        timestamp_us: u64,
    ) -> Option<Packet> {
        self.push_inner(Input::Levels(planned), confidence, timestamp_us)
    }

    fn push_inner(
        &mut self,
        input: Input<'_>,
        confidence: Option<&[f32; NUM_FCP]>,
        timestamp_us: u64,
    ) -> Option<Packet> {
        let intra = self.frame == 0 || self.force_intra || self.since_intra >= self.params.keyint;
        let mut out = None;
        if intra && self.open.is_some() {
            out = self.close();
        }
        let lost = confidence.is_some_and(|c| {
            let t = crate::schema::Schema::get().tracked_indices();
            let m = t.iter().map(|&i| c[i]).sum::<f32>() / t.len().max(1) as f32;
            m.is_nan() || m < self.params.lost_below
        });
        self.open.get_or_insert_with(|| OpenPacket {
            seq: self.frame,
            timestamp_us,
            intra,
            flags: 0,
            count: 0,
            enc: RangeEncoder::new(),
        });
        if intra {
            self.ctx.reset();
            self.since_intra = 0;
            self.force_intra = false;
            self.stats.intra_frames += 1;
        }
        // Head first: the expression FAPs are measured against the pose the
        // decoder will reconstruct, so head quantisation error is absorbed.
        let levels = match input {
            Input::Levels(acc) => self.levels_for(acc, intra),
            Input::Points(fcps) => self.plan(fcps, intra),
        };
        let mut dec = FapFrame::default();
        for (k, &level) in levels.iter().enumerate() {
            let lim = &self.s.limits[k];
            let v = self.pred.apply(k, level, lim, intra).unwrap_or_else(|_| self.pred.value(k, lim));
            dec.set(self.header.channels[k].fap, v);
        }
        dec.fill_derived();
        self.last = dec;
        let before = self.stats.costs.total();
        let Some(open) = self.open.as_mut() else { return out };
        write_frame(
            &mut open.enc,
            &mut self.ctx,
            &self.s.layout,
            &levels,
            intra,
            lost,
            Some(&mut self.stats.costs),
        );
        if lost {
            open.flags |= FLAG_FACE_LOST;
        }
        let bits = self.stats.costs.total() - before;
        if let Input::Points(fcps) = input {
            // Only the live encoder's hold band listens to the rate control.
            let err = tracked_error(&self.header.model, fcps, &self.last);
            self.rc.update(bits, err);
        }
        open.count += 1;
        self.frame = self.frame.wrapping_add(1);
        self.since_intra = self.since_intra.saturating_add(1);
        self.stats.frames += 1;
        if open.count >= self.params.frames_per_packet || open.count == u8::MAX {
            debug_assert!(out.is_none(), "a packet closed twice in one push");
            out = out.or_else(|| self.close());
        }
        out
    }

    /// The levels for one frame (the predictor is not touched; the
    /// smoothing state is).
    fn plan(&mut self, fcps: &FcpSet, intra: bool) -> Vec<i32> {
        let n = self.header.channels.len();
        let mut levels = vec![0i32; n];
        let mut head = [0i32; 4];
        let model = &self.header.model;
        let hf = model.head(fcps).to_faps(&model.fapu);
        let head_idx = self.s.head_idx;
        for (j, idx) in head_idx.iter().enumerate() {
            if let Some(k) = *idx {
                levels[k] = self.level(k, hf[j], intra);
                head[j] = self.pred.peek(k, levels[k], &self.s.limits[k], intra);
            }
        }
        let model = &self.header.model;
        let pose = Similarity::from_faps(head[0], head[1], head[2], head[3], &model.fapu);
        let v = model.analyse(fcps, &pose);
        let faps: Vec<u8> = self.header.channels.iter().map(|c| c.fap).collect();
        for (k, fap) in faps.into_iter().enumerate() {
            if !head_idx.contains(&Some(k)) {
                levels[k] = self.level(k, v[usize::from(fap)], intra);
            }
        }
        levels
    }

    /// The levels that take the reconstruction to the accumulated levels `acc`.
    fn levels_for(&self, acc: &[i32], intra: bool) -> Vec<i32> {
        (0..self.header.channels.len())
            .map(|k| {
                let lim = &self.s.limits[k];
                let a = acc.get(k).copied().unwrap_or(0).clamp(-lim.irange, lim.irange);
                if intra { a } else { (a - self.pred.acc(k)).clamp(-lim.prange, lim.prange) }
            })
            .collect()
    }

    /// One channel's level. Holds the previous value while it is within
    /// `hold` steps of the input; when it must move, it moves to a causally
    /// smoothed input (kept within half the hold band of the input), so
    /// tracker jitter does not retrigger it at once.
    fn level(&mut self, k: usize, x: f64, intra: bool) -> i32 {
        let alpha = f64::from(self.params.smoothing).clamp(0.0, 1.0);
        let dz = f64::from(self.params.hold).max(0.0) + self.rc.boost;
        let lim = self.s.limits[k];
        let x = if x.is_finite() { x } else { 0.0 };
        let sm = &mut self.smooth[k];
        *sm = if intra { x } else { *sm + alpha * (x - *sm) };
        let head = self.s.layout.groups[0].contains(&k);
        let t = dz * f64::from(lim.step) * if head { HEAD_HOLD } else { 1.0 };
        let target = sm.clamp(x - t / 2.0, x + t / 2.0);
        if intra {
            return self.pred.choose(k, target, &lim, true);
        }
        let prev = f64::from(self.pred.value(k, &lim));
        if (x - prev).abs() <= t {
            return 0;
        }
        self.pred.choose(k, target, &lim, false)
    }

    fn close(&mut self) -> Option<Packet> {
        let o = self.open.take()?;
        let payload = o.enc.finish();
        self.stats.packets += 1;
        self.stats.payload_bytes += payload.len() as u64;
        let p = Packet::Frame(FramePacket {
            seq: o.seq,
            timestamp_us: o.timestamp_us,
            intra: o.intra,
            flags: o.flags,
            count: o.count,
            payload,
        });
        self.stats.packet_bytes += p.encode().len() as u64;
        Some(p)
    }

    /// Emits the partly filled packet, if any (call at the end of a stream).
    pub fn flush(&mut self) -> Option<Packet> {
        self.close()
    }
}

/// Codes a whole clip (header, frame packets, `End`) with timestamps at
/// `fps`. `lookahead` picks the file encoder ([`crate::lookahead`]: every
/// level chosen over the whole clip, mean error [`crate::lookahead::target_error`])
/// over the live, frame-by-frame one that `salam send` runs; the bitstream
/// is the same.
pub fn encode_clip(
    params: &Params,
    frames: &[FcpSet],
    confidence: Option<&[[f32; NUM_FCP]]>,
    fps: f64,
    size: (u16, u16),
    keyframe: Option<Vec<u8>>,
    lookahead: bool,
) -> (Vec<Packet>, EncoderStats) {
    let Some(first) = frames.first() else {
        return (vec![Packet::End], EncoderStats::default());
    };
    let mut enc = Encoder::new(params.clone(), first, fps as f32, size.0, size.1);
    let planned = lookahead.then(|| {
        let target = crate::lookahead::target_error(enc.params.qscale);
        let lp = crate::lookahead::LookaheadParams::default();
        crate::lookahead::plan_for_error(enc.codec_header(), frames, enc.params.keyint, target, &lp).0
    });
    let mut packets = vec![enc.header(keyframe)];
    for (i, f) in frames.iter().enumerate() {
        let ts = (i as f64 * 1e6 / fps.max(1e-3)).round() as u64;
        let c = confidence.and_then(|c| c.get(i));
        packets.extend(match planned.as_ref().and_then(|p| p.get(i)) {
            Some(levels) => enc.push_planned(levels, c, ts),
            None => enc.push(f, c, ts),
        });
    }
    packets.extend(enc.flush());
    packets.push(Packet::End);
    (packets, enc.stats().clone())
}

/// The default [`Params::rate_budget`], bit/s of payload: above it, and
/// while the coding error has room, the hold band widens.
pub const RATE_BUDGET: f64 = 1000.0;
/// The mean coding error (tracked points, % of the neutral IOD) the hold
/// band may widen up to.
pub const ERROR_TARGET: f64 = 0.9;
/// The most the hold band widens (steps): keeps the worst error near the
/// band (≈ 3 % IOD at the default qscale).
pub const MAX_BOOST: f64 = 0.35;

/// Head channels hold over this many times their (already [`crate::quant::HEAD_DIV`]×
/// finer) hold band: a head step moves every point, but the expression
/// channels are measured against the decoded pose and absorb what the head
/// holds back, so chasing the tracker's pose jitter at full precision buys
/// little (measured on the busy real clips: a few % of payload, same error).
pub const HEAD_HOLD: f64 = 1.5;

/// Encoder-side rate control (no effect on the bitstream format): running
/// averages of the payload bits per frame and of the coding error, and the
/// extra hold they call for. Busy faces (fast talk, tracker jitter) cost
/// bits wherever the error budget is unused; this spends the budget there
/// and leaves calm faces at the configured hold.
#[derive(Debug, Clone)]
struct RateControl {
    budget: f64,
    bits: f64,
    err: f64,
    boost: f64,
}

impl RateControl {
    fn new(fps: f32, budget: f32) -> Self {
        let fps = if fps.is_finite() && fps > 0.0 { f64::from(fps) } else { 25.0 };
        let budget = if budget.is_finite() { f64::from(budget.max(0.0)) / fps } else { 0.0 };
        RateControl { budget, bits: 0.0, err: 0.0, boost: 0.0 }
    }

    fn update(&mut self, bits: f64, err: f64) {
        if self.budget <= 0.0 {
            return;
        }
        const RATE: f64 = 1.0 / 30.0;
        self.bits += RATE * (bits - self.bits);
        self.err += RATE * (err - self.err);
        let d = if self.err > ERROR_TARGET {
            -0.02
        } else if self.bits > self.budget {
            0.01
        } else if self.bits < 0.9 * self.budget {
            -0.005
        } else {
            0.0
        };
        self.boost = (self.boost + d).clamp(0.0, MAX_BOOST);
    }
}

/// Mean distance of the tracked points between `fcps` and what `faps`
/// decode to, in % of the neutral IOD.
fn tracked_error(model: &NeutralModel, fcps: &FcpSet, faps: &FapFrame) -> f64 {
    let dec = model.faps_to_fcps(faps);
    let t = crate::schema::Schema::get().tracked_indices();
    let iod = f64::from(crate::schema::iod(&model.fcps)).max(1e-3);
    let sum: f64 = t
        .iter()
        .map(|&i| f64::from((fcps[i][0] - dec[i][0]).hypot(fcps[i][1] - dec[i][1])))
        .filter(|e| e.is_finite())
        .sum();
    100.0 * sum / iod / t.len().max(1) as f64
}

/// Turns packets back into frames.
pub struct Decoder {
    header: CodecHeader,
    s: Setup,
    ctx: Contexts,
    pred: Predictor,
    synced: bool,
    next_seq: u32,
    levels: Vec<i32>,
}

impl Decoder {
    /// A decoder for the stream a header starts; checks every header field.
    pub fn new(h: &StreamHeader) -> Result<Decoder, CodecError> {
        let header = CodecHeader::from_stream(h)?;
        let s = setup(&header.channels);
        let n = header.channels.len();
        Ok(Decoder {
            header,
            s,
            ctx: Contexts::new(n),
            pred: Predictor::new(n),
            synced: false,
            next_seq: 0,
            levels: vec![0; n],
        })
    }

    /// The codec header in use.
    pub fn codec_header(&self) -> &CodecHeader {
        &self.header
    }

    /// Decodes one frame packet.
    pub fn decode(&mut self, p: &FramePacket) -> Result<Vec<DecodedFrame>, CodecError> {
        let r = self.decode_inner(p);
        self.synced = r.is_ok();
        r
    }

    fn decode_inner(&mut self, p: &FramePacket) -> Result<Vec<DecodedFrame>, CodecError> {
        if p.count == 0 {
            return Err(CodecError::Empty { seq: p.seq });
        }
        if !p.intra {
            if !self.synced {
                return Err(CodecError::NoIntra { seq: p.seq });
            }
            if p.seq != self.next_seq {
                return Err(CodecError::Gap { expected: self.next_seq, got: p.seq });
            }
        }
        let mut dec = RangeDecoder::new(&p.payload);
        let mut out = Vec::with_capacity(usize::from(p.count));
        for i in 0..p.count {
            let intra = p.intra && i == 0;
            if intra {
                self.ctx.reset();
            }
            let corrupt = |what: String| CodecError::Corrupt { seq: p.seq, frame: u32::from(i), what };
            let lost = read_frame(&mut dec, &mut self.ctx, &self.s.layout, &mut self.levels, intra)
                .map_err(|_| corrupt("symbol too large".into()))?;
            let mut f = FapFrame::default();
            for (k, c) in self.header.channels.iter().enumerate() {
                let v = self.pred.apply(k, self.levels[k], &self.s.limits[k], intra).map_err(|e| {
                    corrupt(format!(
                        "FAP {} level {} out of range",
                        self.header.channels[e.channel].fap, e.level
                    ))
                })?;
                f.set(c.fap, v);
            }
            f.fill_derived();
            out.push(DecodedFrame {
                index: p.seq.wrapping_add(u32::from(i)),
                fcps: self.header.model.faps_to_fcps(&f),
                faps: f,
                face_lost: lost,
            });
        }
        if dec.overran() {
            return Err(CodecError::Corrupt {
                seq: p.seq,
                frame: u32::from(p.count) - 1,
                what: format!("payload of {} bytes ends too early", p.payload.len()),
            });
        }
        self.next_seq = p.seq.wrapping_add(u32::from(p.count));
        Ok(out)
    }
}

fn validate(h: &CodecHeader) -> Result<(), CodecError> {
    let bad = |s: String| Err(CodecError::Header(s));
    if h.bitstream != BITSTREAM_VERSION {
        return bad(format!("bitstream version {}, expected {BITSTREAM_VERSION}", h.bitstream));
    }
    if !(h.model.fapu.is_valid() && h.model.nose_depth.is_finite() && h.model.nose_depth > 0.0) {
        return bad("FAPU not finite and positive".into());
    }
    let m = &h.model;
    let finite = |p: &[f32; 2]| p.iter().all(|v| v.is_finite());
    if !m.fcps.iter().all(finite) || !finite(&m.frame.origin) || !finite(&m.frame.axis) {
        return bad("neutral geometry not finite".into());
    }
    let len = (m.frame.axis[0].powi(2) + m.frame.axis[1].powi(2)).sqrt();
    if (len - 1.0).abs() > 1e-3 {
        return bad("face axis is not a unit vector".into());
    }
    let mut seen = [false; crate::faps::FAP_SLOTS];
    for c in &h.channels {
        if channel(c.fap).is_none() {
            return bad(format!("unknown channel {}", c.fap));
        }
        if std::mem::replace(&mut seen[usize::from(c.fap)], true) {
            return bad(format!("channel {} listed twice", c.fap));
        }
        if c.step == 0 || c.step > MAX_STEP {
            return bad(format!("channel {} step {} outside 1..={MAX_STEP}", c.fap, c.step));
        }
    }
    Ok(())
}

/// Decodes a whole packet list (a `.salam` file): the first header starts the
/// stream, later headers restart it, `End` stops it.
pub fn decode_packets(packets: &[Packet]) -> Result<(StreamHeader, Vec<DecodedFrame>), CodecError> {
    let mut dec: Option<(StreamHeader, Decoder)> = None;
    let mut frames = Vec::new();
    for p in packets {
        match p {
            Packet::Header(h) => dec = Some((h.clone(), Decoder::new(h)?)),
            Packet::Frame(f) => frames.extend(dec.as_mut().ok_or(CodecError::NoHeader)?.1.decode(f)?),
            Packet::End => break,
        }
    }
    dec.map(|(h, _)| (h, frames)).ok_or(CodecError::NoHeader)
}

/// Coding error of decoded vs encoder-input FCPs in % of each input frame's
/// IOD: [tracked mean, tracked max, all-29 mean, all-29 max]. One definition
/// for `salam encode`, `salam eval`, the demo and the rate–distortion tools.
pub fn coding_error(input: &[FcpSet], decoded: &[FcpSet]) -> [f64; 4] {
    let tracked = crate::schema::Schema::get().tracked_indices();
    let (mut ts, mut tn, mut tm, mut als, mut an, mut am) = (0.0, 0usize, 0.0f64, 0.0, 0usize, 0.0f64);
    for (a, b) in input.iter().zip(decoded) {
        let d = f64::from(crate::schema::iod(a)).max(1e-6);
        for i in 0..NUM_FCP {
            let e = 100.0 * f64::from(((a[i][0] - b[i][0]).powi(2) + (a[i][1] - b[i][1]).powi(2)).sqrt()) / d;
            als += e;
            an += 1;
            am = am.max(e);
            if tracked.contains(&i) {
                ts += e;
                tn += 1;
                tm = tm.max(e);
            }
        }
    }
    [ts / tn.max(1) as f64, tm, als / an.max(1) as f64, am]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample;
    use crate::schema::Schema;

    fn encode(frames: &[FcpSet], params: Params) -> (Vec<Packet>, Vec<FapFrame>) {
        let mut enc = Encoder::new(params, &frames[0], 25.0, 640, 490);
        let mut out = vec![enc.header(None)];
        let mut faps = vec![];
        for (i, f) in frames.iter().enumerate() {
            out.extend(enc.push(f, None, i as u64 * 40_000));
            faps.push(*enc.last_decoded());
        }
        out.extend(enc.flush());
        out.push(Packet::End);
        (out, faps)
    }

    #[test]
    fn sample_decodes_to_what_the_encoder_saw_within_bounds() {
        let frames = sample();
        for k in [1u8, 5] {
            let (pk, faps) = encode(&frames, Params { frames_per_packet: k, ..Params::default() });
            let (_, dec) = decode_packets(&pk).unwrap();
            assert_eq!(dec.len(), frames.len());
            let iod = f64::from(crate::schema::iod(&frames[0]));
            let (mut sum, mut n, mut max) = (0.0, 0, 0.0f64);
            for ((d, f), want) in dec.iter().zip(&frames).zip(&faps) {
                assert_eq!(&d.faps, want);
                for i in Schema::get().tracked_indices() {
                    let e = f64::from(
                        ((d.fcps[i][0] - f[i][0]).powi(2) + (d.fcps[i][1] - f[i][1]).powi(2)).sqrt(),
                    );
                    sum += e / iod;
                    n += 1;
                    max = max.max(e / iod);
                }
            }
            let mean = sum / f64::from(n);
            assert!(mean < 0.01 && max < 0.03, "mean {mean} max {max}");
        }
    }

    #[test]
    fn late_join_at_any_intra_equals_full_decode() {
        let frames = sample();
        let (pk, _) = encode(&frames, Params { keyint: 20, frames_per_packet: 3, ..Params::default() });
        let (_, full) = decode_packets(&pk).unwrap();
        let Packet::Header(h) = &pk[0] else { panic!() };
        let mut starts = 0;
        for (j, p) in pk.iter().enumerate() {
            let Packet::Frame(f) = p else { continue };
            if !f.intra {
                continue;
            }
            starts += 1;
            let mut d = Decoder::new(h).unwrap();
            let mut got = vec![];
            for q in &pk[j..] {
                if let Packet::Frame(f) = q {
                    got.extend(d.decode(f).unwrap());
                }
            }
            assert_eq!(&got[..], &full[f.seq as usize..]);
        }
        assert!(starts >= 4);
    }

    #[test]
    fn p_without_i_and_gaps_are_errors() {
        let frames = sample();
        let (pk, _) = encode(&frames, Params::default());
        let Packet::Header(h) = &pk[0] else { panic!() };
        let Packet::Frame(p) = &pk[3] else { panic!() };
        let mut d = Decoder::new(h).unwrap();
        assert_eq!(d.decode(p), Err(CodecError::NoIntra { seq: p.seq }));
        let Packet::Frame(i) = &pk[1] else { panic!() };
        d.decode(i).unwrap();
        assert_eq!(d.decode(p), Err(CodecError::Gap { expected: 1, got: p.seq }));
        // After an error the decoder waits for the next intra packet.
        let Packet::Frame(p1) = &pk[2] else { panic!() };
        assert!(matches!(d.decode(p1), Err(CodecError::NoIntra { .. })));
    }

    #[test]
    fn request_intra_starts_a_new_packet() {
        let frames = sample();
        let mut enc =
            Encoder::new(Params { frames_per_packet: 4, ..Params::default() }, &frames[0], 25.0, 1, 1);
        let mut pk = vec![];
        for (i, f) in frames.iter().take(10).enumerate() {
            if i == 6 {
                enc.request_intra();
            }
            pk.extend(enc.push(f, None, 0));
        }
        pk.extend(enc.flush());
        let shape: Vec<(u32, bool, u8)> = pk
            .iter()
            .filter_map(|p| match p {
                Packet::Frame(f) => Some((f.seq, f.intra, f.count)),
                _ => None,
            })
            .collect();
        assert_eq!(shape, vec![(0, true, 4), (4, false, 2), (6, true, 4)]);
    }

    #[test]
    fn face_lost_is_carried() {
        let frames = sample();
        let mut enc = Encoder::new(Params::default(), &frames[0], 25.0, 1, 1);
        let h = enc.header(None);
        let lost = [0.0f32; NUM_FCP];
        let ok = [1.0f32; NUM_FCP];
        let mut pk = vec![h];
        pk.extend(enc.push(&frames[0], Some(&ok), 0));
        pk.extend(enc.push(&frames[1], Some(&lost), 0));
        let (_, d) = decode_packets(&pk).unwrap();
        assert_eq!(d.iter().map(|f| f.face_lost).collect::<Vec<_>>(), vec![false, true]);
        let Packet::Frame(f) = &pk[2] else { panic!() };
        assert_eq!(f.flags & FLAG_FACE_LOST, FLAG_FACE_LOST);
    }

    #[test]
    fn header_checks() {
        let frames = sample();
        let enc = Encoder::new(Params::default(), &frames[0], 25.0, 1, 1);
        let Packet::Header(mut h) = enc.header(None) else { panic!() };
        h.version = 9;
        assert_eq!(Decoder::new(&h).err(), Some(CodecError::Version { got: 9 }));
        h.version = FORMAT_VERSION;
        h.codec.truncate(10);
        assert!(matches!(Decoder::new(&h), Err(CodecError::Header(_))));
        let mut ch = enc.codec_header().clone();
        ch.channels[0].step = 0;
        h.codec = postcard::to_allocvec(&ch).unwrap();
        assert!(matches!(Decoder::new(&h), Err(CodecError::Header(_))));
    }
}
