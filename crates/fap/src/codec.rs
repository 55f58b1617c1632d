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
//! decoder may join at any I packet; a P packet without a preceding I (or
//! after a jump in the packet number) is an error, not garbage.
//!
//! A P-frame that changes nothing (every level 0, face-lost as before) is
//! not coded at all unless a packet is already open: the next packet's skip
//! says how many such frames passed, and a keep-alive goes out when nothing
//! did for [`KEEPALIVE_S`].

use crate::bitstream::{Contexts, Costs, Layout, read_frame, write_frame};
use crate::entropy::{RangeDecoder, RangeEncoder};
use crate::faps::{CHANNELS, FapFrame, channel};
use crate::mapping::{NeutralModel, Similarity};
use crate::packet::{AudioFormat, FramePacket, MAX_FRAMES, Packet, SEQ_MODULO, Start, StreamHeader};
use crate::predict::{Limits, Predictor};
use crate::quant::{MAX_STEP, step_for};
use crate::schema::{FcpSet, NUM_FCP};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Version of the payload bitstream inside the envelope.
pub const BITSTREAM_VERSION: u8 = 3;

/// With nothing to send, the encoder still emits a keep-alive this often
/// (seconds of stream time), so a receiver can tell a still face from a dead link.
pub const KEEPALIVE_S: f64 = 1.0;

/// Encoder settings. `qscale`, `keyint`, `frames_per_packet` and
/// `lost_below` apply to both encoders; `hold`, `smoothing` and
/// `rate_budget` steer only the live one (the file encoder, [`crate::clip::encode_clip`]
/// with look-ahead, chooses levels by [`crate::lookahead`] instead).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Global quantiser scale: every expression channel's step is qscale × ES0 / 1024 px
    /// (see [`crate::quant::step_for`]).
    pub qscale: u16,
    /// An I-frame at least every `keyint` frames (late joiners wait at most this long).
    pub keyint: u32,
    /// Frames per packet, at most [`MAX_FRAMES`] (1 = lowest latency; more =
    /// fewer messages: `salam send --max-delay` sets it).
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
    /// Reads and checks the codec header inside a stream header (the
    /// envelope version was checked when the header packet was decoded).
    pub fn from_stream(h: &StreamHeader) -> Result<CodecHeader, CodecError> {
        let header: CodecHeader =
            postcard::from_bytes(&h.codec).map_err(|e| CodecError::Header(e.to_string()))?;
        validate(&header)?;
        Ok(header)
    }
}

/// Why a stream cannot be decoded.
#[derive(Debug, Error, PartialEq)]
pub enum CodecError {
    /// The header's codec bytes are malformed.
    #[error("bad codec header: {0}")]
    Header(String),
    /// A P packet arrived before any I packet (or after an error).
    #[error(
        "packet #{seq}: predicted packet without a preceding intra packet (wait for the next intra packet)"
    )]
    NoIntra {
        /// The packet's number (mod 32).
        seq: u8,
    },
    /// A packet is missing between the last one and this one, or came out of order.
    #[error(
        "packet #{got}: expected packet #{expected} (a packet was lost or reordered; wait for the next intra packet)"
    )]
    Gap {
        /// Packet number expected (mod 32).
        expected: u8,
        /// Packet number of this packet.
        got: u8,
    },
    /// The payload decoded to values no encoder writes.
    #[error("frame {frame}: corrupt payload ({what})")]
    Corrupt {
        /// Frame number.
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
    /// Frame number (0-based; dates the frame with the header's epoch and fps).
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
    start: Start,
    face_lost: bool,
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
    /// Frames not coded (unchanged, or skipped by a jump in capture time).
    pub skipped_frames: u64,
    /// Frame packets emitted.
    pub packets: u64,
    /// Keep-alive packets emitted.
    pub keepalives: u64,
    /// Payload bytes emitted.
    pub payload_bytes: u64,
    /// Encoded bytes of the frame and keep-alive packets (payload included).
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
    epoch_us: u64,
    /// The voice's format, announced in the header (None: a silent stream).
    audio: Option<AudioFormat>,
    /// Frame number of the next frame.
    frame: u32,
    /// Frame number after the last coded frame (None before the first).
    coded_end: Option<u32>,
    /// Frame number after the last frame any packet told the receiver about.
    told_end: u32,
    last_intra: u32,
    seq: u8,
    last_lost: bool,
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
        params.frames_per_packet = params.frames_per_packet.clamp(1, MAX_FRAMES);
        let model = NeutralModel::for_stream(neutral);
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
            epoch_us: 0,
            audio: None,
            frame: 0,
            coded_end: None,
            told_end: 0,
            last_intra: 0,
            seq: 0,
            last_lost: false,
            force_intra: false,
            open: None,
            last: FapFrame::default(),
            stats,
        }
    }

    /// Sets the capture time of frame 0 (µs since the Unix epoch): the
    /// timestamps given to [`Encoder::push`] number the frames from it.
    /// Files keep the default 0.
    pub fn with_epoch(mut self, epoch_us: u64) -> Self {
        self.epoch_us = epoch_us;
        self
    }

    /// Announces audio packets of this format in the stream header (they
    /// are coded apart, by the caller, on the same clock).
    pub fn with_audio(mut self, audio: Option<AudioFormat>) -> Self {
        self.audio = audio;
        self
    }

    /// The settings in use (after clamping).
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The codec header (what the stream header's `codec` bytes hold).
    pub fn codec_header(&self) -> &CodecHeader {
        &self.header
    }

    /// The stream header packet.
    pub fn header(&self) -> Packet {
        Packet::Header(StreamHeader {
            fps: self.fps,
            width: self.width,
            height: self.height,
            epoch_us: self.epoch_us,
            codec: postcard::to_allocvec(&self.header).unwrap_or_default(),
            audio: self.audio,
        })
    }

    /// Frame number the next pushed frame gets at the earliest.
    pub fn next_frame(&self) -> u32 {
        self.frame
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

    /// Codes one frame captured at `timestamp_us` (its frame number is the
    /// time since the epoch in frames, at least the next number: a jump
    /// means frames were dropped and the receiver holds through them);
    /// returns a packet when one is complete, or a keep-alive when due.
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
        let index = self.index_at(timestamp_us);
        let mut out = None;
        if index != self.frame && self.open.is_some() {
            // Frames in a packet are consecutive: a jump closes it.
            out = self.close();
        }
        self.frame = index;
        let first = self.coded_end.is_none();
        let intra = first || self.force_intra || index.wrapping_sub(self.last_intra) >= self.params.keyint;
        if intra && self.open.is_some() {
            out = self.close();
        }
        let lost = confidence.is_some_and(|c| {
            let t = crate::schema::Schema::get().tracked_indices();
            let m = t.iter().map(|&i| c[i]).sum::<f32>() / t.len().max(1) as f32;
            m.is_nan() || m < self.params.lost_below
        });
        if intra {
            self.ctx.reset();
            self.last_intra = index;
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
        self.frame = index.wrapping_add(1);
        self.stats.frames += 1;
        let unchanged = !intra && lost == self.last_lost && levels.iter().all(|&l| l == 0);
        if unchanged && self.open.is_none() {
            // Costs nothing: the next packet's skip (or a keep-alive) covers it.
            self.stats.skipped_frames += 1;
            if let Input::Points(fcps) = input {
                let err = tracked_error(&self.header.model, fcps, &self.last);
                self.rc.update(0.0, err);
            }
            if out.is_none()
                && f64::from(self.frame.wrapping_sub(self.told_end)) >= KEEPALIVE_S * f64::from(self.fps)
            {
                out = Some(self.keepalive());
            }
            return out;
        }
        let start = if intra {
            Start::Intra(index)
        } else {
            // Counted from the last frame the receiver heard of (a packet's or a keep-alive's).
            Start::After(index.wrapping_sub(self.told_end))
        };
        let open = self.open.get_or_insert_with(|| OpenPacket {
            start,
            face_lost: false,
            count: 0,
            enc: RangeEncoder::new(),
        });
        let before = self.stats.costs.total();
        write_frame(
            &mut open.enc,
            &mut self.ctx,
            &self.s.layout,
            &levels,
            intra,
            lost,
            Some(&mut self.stats.costs),
        );
        open.face_lost |= lost;
        open.count += 1;
        let full = open.count >= self.params.frames_per_packet;
        self.last_lost = lost;
        self.coded_end = Some(self.frame);
        let bits = self.stats.costs.total() - before;
        if let Input::Points(fcps) = input {
            // Only the live encoder's hold band listens to the rate control.
            let err = tracked_error(&self.header.model, fcps, &self.last);
            self.rc.update(bits, err);
        }
        if full {
            debug_assert!(out.is_none(), "a packet closed twice in one push");
            out = out.or_else(|| self.close());
        }
        out
    }

    /// The frame number of a frame captured at `timestamp_us`: never less
    /// than the next number, more when frames were dropped.
    fn index_at(&self, timestamp_us: u64) -> u32 {
        let fps = if self.fps.is_finite() && self.fps > 0.0 { f64::from(self.fps) } else { 25.0 };
        let by_time = (timestamp_us.saturating_sub(self.epoch_us) as f64 * fps / 1e6).round();
        let by_time = if by_time < f64::from(u32::MAX) { by_time as u32 } else { u32::MAX };
        by_time.max(self.frame)
    }

    fn keepalive(&mut self) -> Packet {
        self.told_end = self.frame;
        let p = Packet::KeepAlive { seq: self.seq, next: self.frame };
        self.stats.keepalives += 1;
        self.stats.packet_bytes += p.encode().len() as u64;
        p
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
            seq: self.seq,
            start: o.start,
            face_lost: o.face_lost,
            count: o.count,
            payload,
        });
        self.seq = (self.seq + 1) % SEQ_MODULO;
        self.told_end = self.coded_end.unwrap_or(self.told_end);
        self.stats.packet_bytes += p.encode().len() as u64;
        Some(p)
    }

    /// Emits the partly filled packet, if any (a `--max-delay` timer, or
    /// the end of a stream).
    pub fn flush(&mut self) -> Option<Packet> {
        self.close()
    }

    /// Ends the stream: the partly filled packet, if any, then `End` with
    /// the frame count.
    pub fn finish(&mut self) -> Vec<Packet> {
        let mut out: Vec<Packet> = self.close().into_iter().collect();
        out.push(Packet::End { seq: self.seq, frames: self.frame });
        out
    }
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
    next_seq: u8,
    /// Frame number after the last frame decoded or held.
    next_frame: u32,
    levels: Vec<i32>,
    last: Option<DecodedFrame>,
    resyncs: u64,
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
            next_frame: 0,
            levels: vec![0; n],
            last: None,
            resyncs: 0,
        })
    }

    /// The codec header in use.
    pub fn codec_header(&self) -> &CodecHeader {
        &self.header
    }

    /// Whether the decoder follows the stream (an I packet decoded and no
    /// packet missing since): P packets decode only then.
    pub fn is_synced(&self) -> bool {
        self.synced
    }

    /// How often an I packet found packets missing before it (it decodes
    /// anyway: that is where a receiver resyncs).
    pub fn resyncs(&self) -> u64 {
        self.resyncs
    }

    /// Decodes one frame packet: the frames its skip says were held (copies
    /// of the last frame, renumbered), then its own.
    pub fn decode(&mut self, p: &FramePacket) -> Result<Vec<DecodedFrame>, CodecError> {
        let r = self.decode_inner(p);
        self.synced = r.is_ok();
        r
    }

    /// The held frames up to (not including) frame `next`, as a keep-alive
    /// or the end of the stream tells them (`seq`: the number of the next
    /// frame packet). None when not synced; an error, and out of sync, when
    /// a packet went missing before it.
    pub fn hold_until(&mut self, seq: u8, next: u32) -> Result<Vec<DecodedFrame>, CodecError> {
        if !self.synced {
            return Ok(Vec::new());
        }
        if seq != self.next_seq {
            self.synced = false;
            return Err(CodecError::Gap { expected: self.next_seq, got: seq });
        }
        Ok(self.held(next))
    }

    /// Whatever a stream packet holds for the picture: a frame packet's
    /// frames, the held frames of a keep-alive or the end; nothing for a
    /// header or keyframe piece (a header needs a new decoder).
    pub fn feed(&mut self, p: &Packet) -> Result<Vec<DecodedFrame>, CodecError> {
        match p {
            Packet::Frame(f) => self.decode(f),
            Packet::KeepAlive { seq, next } | Packet::End { seq, frames: next } => {
                self.hold_until(*seq, *next)
            }
            Packet::Header(_) | Packet::Keyframe(_) | Packet::Audio(_) | Packet::Patch(_) => Ok(Vec::new()),
        }
    }

    fn held(&mut self, next: u32) -> Vec<DecodedFrame> {
        let Some(last) = &self.last else { return Vec::new() };
        // A malformed skip must not allocate without bound: a few minutes at most.
        const MAX_HELD: u32 = 1 << 14;
        let n = next.saturating_sub(self.next_frame).min(MAX_HELD);
        let out =
            (0..n).map(|i| DecodedFrame { index: self.next_frame.wrapping_add(i), ..last.clone() }).collect();
        self.next_frame = self.next_frame.max(next);
        out
    }

    fn decode_inner(&mut self, p: &FramePacket) -> Result<Vec<DecodedFrame>, CodecError> {
        let in_order = self.synced && p.seq == self.next_seq;
        let (first, mut out) = match p.start {
            Start::Intra(index) => {
                // Hold through the gap only when no packet went missing.
                let held = if in_order && index >= self.next_frame { self.held(index) } else { Vec::new() };
                if self.synced && !in_order {
                    self.resyncs += 1;
                }
                (index, held)
            }
            Start::After(skip) => {
                if !self.synced {
                    return Err(CodecError::NoIntra { seq: p.seq });
                }
                if !in_order {
                    return Err(CodecError::Gap { expected: self.next_seq, got: p.seq });
                }
                let first = self.next_frame.wrapping_add(skip);
                (first, self.held(first))
            }
        };
        let mut dec = RangeDecoder::new(&p.payload);
        for i in 0..p.count {
            let intra = p.is_intra() && i == 0;
            if intra {
                self.ctx.reset();
            }
            let index = first.wrapping_add(u32::from(i));
            let corrupt = |what: String| CodecError::Corrupt { frame: index, what };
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
                index,
                fcps: self.header.model.faps_to_fcps(&f),
                faps: f,
                face_lost: lost,
            });
        }
        if dec.overran() {
            return Err(CodecError::Corrupt {
                frame: first.wrapping_add(u32::from(p.count) - 1),
                what: format!("payload of {} bytes ends too early", p.payload.len()),
            });
        }
        self.next_seq = (p.seq + 1) % SEQ_MODULO;
        self.next_frame = first.wrapping_add(u32::from(p.count));
        self.last = out.last().cloned();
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
/// stream, later headers restart it, `End` stops it. Frames no packet coded
/// (unchanged) come out as held copies, so there is one decoded frame per
/// frame number.
pub fn decode_packets(packets: &[Packet]) -> Result<(StreamHeader, Vec<DecodedFrame>), CodecError> {
    let mut dec: Option<(StreamHeader, Decoder)> = None;
    let mut frames = Vec::new();
    for p in packets {
        if let Packet::Header(h) = p {
            dec = Some((h.clone(), Decoder::new(h)?));
            continue;
        }
        let d = &mut dec.as_mut().ok_or(CodecError::NoHeader)?.1;
        let (expected, before) = (d.next_seq, d.resyncs);
        frames.extend(d.feed(p)?);
        if let Packet::Frame(f) = p
            && d.resyncs > before
        {
            // Fine for a live receiver; in a file, frames are missing.
            return Err(CodecError::Gap { expected, got: f.seq });
        }
        if matches!(p, Packet::End { .. }) {
            break;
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
        let mut out = vec![enc.header()];
        let mut faps = vec![];
        for (i, f) in frames.iter().enumerate() {
            out.extend(enc.push(f, None, i as u64 * 40_000));
            faps.push(*enc.last_decoded());
        }
        out.extend(enc.finish());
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
        assert_eq!(full.len(), frames.len());
        let Packet::Header(h) = &pk[0] else { panic!() };
        let mut starts = 0;
        for (j, p) in pk.iter().enumerate() {
            let Packet::Frame(FramePacket { start: Start::Intra(index), .. }) = p else { continue };
            starts += 1;
            let mut d = Decoder::new(h).unwrap();
            let got = decode_packets_with(&mut d, &pk[j..]);
            assert_eq!(&got[..], &full[*index as usize..]);
        }
        assert!(starts >= 4);
    }

    fn decode_packets_with(d: &mut Decoder, pk: &[Packet]) -> Vec<DecodedFrame> {
        pk.iter().flat_map(|q| d.feed(q).unwrap()).collect()
    }

    fn frame_packets(pk: &[Packet]) -> Vec<&FramePacket> {
        pk.iter()
            .filter_map(|p| match p {
                Packet::Frame(f) => Some(f),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn p_without_i_and_gaps_are_errors() {
        let frames = sample();
        let (pk, _) = encode(&frames, Params::default());
        let Packet::Header(h) = &pk[0] else { panic!() };
        let fp = frame_packets(&pk);
        let (i, p1, p2) = (fp[0], fp[1], fp[2]);
        let mut d = Decoder::new(h).unwrap();
        assert_eq!(d.decode(p2), Err(CodecError::NoIntra { seq: p2.seq }));
        d.decode(i).unwrap();
        assert_eq!(d.decode(p2), Err(CodecError::Gap { expected: 1, got: 2 }));
        // After an error the decoder waits for the next intra packet.
        assert!(matches!(d.decode(p1), Err(CodecError::NoIntra { .. })));
        // Reordering is a gap too.
        let mut d = Decoder::new(h).unwrap();
        d.decode(i).unwrap();
        d.decode(p1).unwrap();
        d.decode(p2).unwrap();
        assert_eq!(d.decode(p1), Err(CodecError::Gap { expected: 3, got: 1 }));
    }

    #[test]
    fn unchanged_frames_cost_no_packet_and_decode_held() {
        let frames = sample();
        // Five still frames after frame 10 (the face holds), then the clip goes on.
        let mut clip: Vec<FcpSet> = frames[..11].to_vec();
        clip.extend(std::iter::repeat_n(frames[10], 5));
        clip.extend_from_slice(&frames[11..40]);
        let (pk, faps) = encode(&clip, Params::default());
        let fp = frame_packets(&pk);
        assert!(fp.len() < clip.len(), "{} packets for {} frames", fp.len(), clip.len());
        assert!(fp.iter().any(|f| matches!(f.start, Start::After(s) if s >= 5)));
        let (_, dec) = decode_packets(&pk).unwrap();
        assert_eq!(dec.len(), clip.len());
        for (i, (d, want)) in dec.iter().zip(&faps).enumerate() {
            assert_eq!(d.index as usize, i);
            assert_eq!(&d.faps, want, "frame {i}");
        }
    }

    #[test]
    fn keepalive_at_least_once_a_second_when_nothing_changes() {
        let frames = sample();
        let mut enc = Encoder::new(Params { keyint: 1000, ..Params::default() }, &frames[0], 25.0, 1, 1);
        let mut pk = vec![enc.header()];
        for t in 0..200u64 {
            pk.extend(enc.push(&frames[0], None, t * 40_000));
        }
        pk.extend(enc.finish());
        // One I packet, a keep-alive every 25 frames, the end.
        let kinds: Vec<u32> = pk
            .iter()
            .filter_map(|p| match p {
                Packet::KeepAlive { next, .. } => Some(*next),
                _ => None,
            })
            .collect();
        assert_eq!(kinds, (1..8).map(|k| 1 + 25 * k).collect::<Vec<_>>());
        assert_eq!(frame_packets(&pk).len(), 1);
        assert_eq!(decode_packets(&pk).unwrap().1.len(), 200);
    }

    #[test]
    fn a_jump_in_capture_time_skips_frames() {
        let frames = sample();
        let mut enc = Encoder::new(Params::default(), &frames[0], 25.0, 1, 1).with_epoch(1_000_000);
        let mut pk = vec![enc.header()];
        for (k, t) in [0u64, 1, 2, 30, 31].into_iter().enumerate() {
            pk.extend(enc.push(&frames[k * 7], None, 1_000_000 + t * 40_000));
        }
        pk.extend(enc.finish());
        let (_, dec) = decode_packets(&pk).unwrap();
        assert_eq!(dec.len(), 32);
        assert_eq!(dec[29].faps, dec[2].faps, "held through the dropped frames");
    }

    #[test]
    fn request_intra_starts_a_new_packet() {
        let frames = sample();
        let mut enc =
            Encoder::new(Params { frames_per_packet: 4, ..Params::default() }, &frames[0], 25.0, 1, 1);
        let mut pk = vec![];
        for (i, f) in frames.iter().skip(20).take(10).enumerate() {
            if i == 6 {
                enc.request_intra();
            }
            pk.extend(enc.push(f, None, i as u64 * 40_000));
        }
        pk.extend(enc.flush());
        let shape: Vec<(u8, Start, u8)> =
            frame_packets(&pk).iter().map(|f| (f.seq, f.start, f.count)).collect();
        assert_eq!(shape[0], (0, Start::Intra(0), 4));
        assert_eq!(shape.last(), Some(&(shape.len() as u8 - 1, Start::Intra(6), 4)));
    }

    #[test]
    fn face_lost_is_carried() {
        let frames = sample();
        let mut enc = Encoder::new(Params::default(), &frames[0], 25.0, 1, 1);
        let h = enc.header();
        let lost = [0.0f32; NUM_FCP];
        let ok = [1.0f32; NUM_FCP];
        let mut pk = vec![h];
        pk.extend(enc.push(&frames[0], Some(&ok), 0));
        // Losing the face is a change even where no FAP moves.
        pk.extend(enc.push(&frames[0], Some(&lost), 40_000));
        let (_, d) = decode_packets(&pk).unwrap();
        assert_eq!(d.iter().map(|f| f.face_lost).collect::<Vec<_>>(), vec![false, true]);
        let fp = frame_packets(&pk);
        assert!(!fp[0].face_lost && fp[1].face_lost);
    }

    #[test]
    fn header_checks() {
        let frames = sample();
        let enc = Encoder::new(Params::default(), &frames[0], 25.0, 1, 1);
        let Packet::Header(mut h) = enc.header() else { panic!() };
        h.codec.truncate(10);
        assert!(matches!(Decoder::new(&h), Err(CodecError::Header(_))));
        let mut ch = enc.codec_header().clone();
        ch.channels[0].step = 0;
        h.codec = postcard::to_allocvec(&ch).unwrap();
        assert!(matches!(Decoder::new(&h), Err(CodecError::Header(_))));
    }
}
