//! The voice of a call: mono 16 kHz speech coded with Opus (libopus, through
//! the `opus` crate) into the stream's audio packets (`proto/SPEC.md` §4.6),
//! and decoded back into a track that lines up with the face's frames.
//!
//! * **Frames of 60 ms.** On a thin link every message pays ~60 B of
//!   websocket/TCP/IP/Ethernet headers and every audio packet 3 B of
//!   envelope. 60 ms is SILK's longest native frame: against 20 ms it sends
//!   a third of the packets (3 B × 16.7/s = 0.4 kbit/s of envelope instead of
//!   1.2), and its 60 ms of framing delay still leaves room in a 250 ms
//!   mouth-to-ear budget beside `--max-delay 100`.
//! * **A few kbit/s, VBR, silence not sent.** [`DEFAULT_BITRATE`] is 6
//!   kbit/s: with the face at `--max-delay 100` that is 10.0 (st_aoc) and
//!   11.0 (st_katie) kbit/s on the wire, under a call's 12; 8 kbit/s gives
//!   11.7 and 13.0 (`salam bench wire … --opus-kbps 6,8`). Frames quieter than [`SILENCE_DBFS`] that follow a quiet frame
//!   are not sent (the receiver hears the gap as silence). libopus's DTX is
//!   on and its 1–2 byte packets would not be sent either, but with 60 ms
//!   SILK frames libopus 1.3.1 never enters DTX (measured: digital silence
//!   still costs 14-byte packets, 1.9 kbit/s), hence the gate of our own.
//! * **Time.** Audio frame `n` starts at `epoch_us + n·60 ms`, the clock of
//!   the FAP frames, so sample `k` of a decoded [`Track`] plays at
//!   `epoch_us + k/16 kHz`, beside FAP frame `k·fps/16000`.

use fap::packet::{AUDIO_CODEC_OPUS, AudioFormat, AudioPacket, Packet, Start};
use std::path::Path;
use thiserror::Error;

/// Sample rate of the voice (speech needs no more; the clips' audio.wav are 16 kHz).
pub const SAMPLE_RATE: u32 = 16_000;
/// One audio frame (one packet), µs: see the module doc for why 60 ms.
pub const FRAME_US: u32 = 60_000;
/// Samples in one frame.
pub const FRAME_SAMPLES: usize = (SAMPLE_RATE as usize) * (FRAME_US as usize) / 1_000_000;
/// Default Opus rate, bit/s: intelligible speech that, with the face, keeps a
/// call within 12 kbit/s on the wire at `--max-delay 100` (module doc).
pub const DEFAULT_BITRATE: i32 = 6_000;
/// Frames whose RMS is below this (dBFS) are silence: st_aoc's pauses measure
/// −70…−75 dBFS, its speech −40…−19 (60 ms frames of its audio.wav).
pub const SILENCE_DBFS: f64 = -50.0;
/// Packets this small are libopus's DTX frames (RFC 6716 / `opus_encode`:
/// "2 bytes or less … does not need to be transmitted").
const DTX_MAX_BYTES: usize = 2;

/// What went wrong with the voice.
#[derive(Debug, Error)]
pub enum VoiceError {
    /// libopus refused (bad packet from a peer, or a bad setting).
    #[error("opus: {0}")]
    Opus(#[from] opus::Error),
    /// A WAV file could not be read or written.
    #[error("wav: {0}")]
    Wav(#[from] hound::Error),
    /// A WAV or stream format this crate does not handle.
    #[error("{0}")]
    Format(String),
}

/// The stream header's audio format for what [`VoiceEncoder`] sends.
pub fn format() -> AudioFormat {
    AudioFormat { codec: AUDIO_CODEC_OPUS, sample_rate: SAMPLE_RATE, channels: 1, frame_us: FRAME_US }
}

/// Cuts PCM into 60 ms frames and codes each with Opus; frames that DTX
/// marks as silence are not returned.
pub struct VoiceEncoder {
    enc: opus::Encoder,
    buf: Vec<i16>,
    next: u32,
    /// Frames coded so far, sent or not.
    pub frames: u32,
    /// Frames not sent (silence).
    pub silent: u32,
    quiet: bool,
}

impl VoiceEncoder {
    /// A VBR, DTX-on speech encoder at `bitrate` bit/s (libopus allows 500–512000).
    pub fn new(bitrate: i32) -> Result<Self, VoiceError> {
        let mut enc = opus::Encoder::new(SAMPLE_RATE, opus::Channels::Mono, opus::Application::Voip)?;
        enc.set_bitrate(opus::Bitrate::Bits(bitrate))?;
        enc.set_vbr(true)?;
        enc.set_dtx(true)?;
        Ok(Self { enc, buf: Vec::with_capacity(FRAME_SAMPLES), next: 0, frames: 0, silent: 0, quiet: false })
    }

    /// Number of the next frame to be completed (live senders start it at
    /// the frame the first sample falls in).
    pub fn next_index(&self) -> u32 {
        self.next
    }

    /// Starts numbering at `index` (the stream's audio frame the next sample opens).
    pub fn start_at(&mut self, index: u32) {
        self.next = index;
    }

    fn code(&mut self) -> Result<Option<AudioPacket>, VoiceError> {
        let mut out = [0u8; fap::packet::MAX_AUDIO as usize];
        let energy: f64 = self.buf.iter().map(|&v| f64::from(v).powi(2)).sum();
        let dbfs = 10.0 * (energy / FRAME_SAMPLES as f64 / 32768f64.powi(2)).max(1e-12).log10();
        let quiet = dbfs < SILENCE_DBFS;
        // One quiet frame after speech is still sent: the tail of a word.
        let silent = quiet && std::mem::replace(&mut self.quiet, quiet);
        self.quiet = quiet;
        // Coded even when not sent, so the encoder's state follows the signal.
        let n = self.enc.encode(&self.buf, &mut out)?;
        self.buf.clear();
        let index = self.next;
        self.next = self.next.wrapping_add(1);
        self.frames += 1;
        if silent || n <= DTX_MAX_BYTES {
            self.silent += 1;
            return Ok(None);
        }
        Ok(Some(AudioPacket { index, data: out[..n].to_vec() }))
    }

    /// Feeds samples; returns a packet for every frame they complete (DTX frames left out).
    pub fn push(&mut self, mut pcm: &[i16]) -> Result<Vec<AudioPacket>, VoiceError> {
        let mut out = Vec::new();
        while !pcm.is_empty() {
            let take = (FRAME_SAMPLES - self.buf.len()).min(pcm.len());
            self.buf.extend_from_slice(&pcm[..take]);
            pcm = &pcm[take..];
            if self.buf.len() == FRAME_SAMPLES {
                out.extend(self.code()?);
            }
        }
        Ok(out)
    }

    /// Codes the last partial frame, padded with silence.
    pub fn finish(&mut self) -> Result<Vec<AudioPacket>, VoiceError> {
        if self.buf.is_empty() {
            return Ok(Vec::new());
        }
        self.buf.resize(FRAME_SAMPLES, 0);
        Ok(self.code()?.into_iter().collect())
    }
}

/// A whole recording as audio packets (frame 0 at its first sample).
pub fn encode_pcm(pcm: &[i16], bitrate: i32) -> Result<Vec<AudioPacket>, VoiceError> {
    let mut enc = VoiceEncoder::new(bitrate)?;
    let mut out = enc.push(pcm)?;
    out.extend(enc.finish()?);
    Ok(out)
}

/// The decoded voice of a stream as one track: sample 0 is at the stream's
/// epoch (frame 0 of the face), packets land at their frame's place. A gap
/// of one frame is a loss and Opus conceals it; a longer one is silence
/// (DTX, or a late joiner's start). Late or repeated packets are ignored.
pub struct Track {
    dec: opus::Decoder,
    frame: usize,
    pcm: Vec<i16>,
    next: Option<u32>,
    /// Frames concealed by Opus's packet-loss concealment.
    pub concealed: u32,
    /// Packets ignored because they came after a later one.
    pub late: u32,
}

/// Most samples of silence a track fills in before a packet (one hour):
/// a peer's frame number cannot make it allocate without bound.
const MAX_GAP_SAMPLES: usize = 3600 * 48_000;

impl Track {
    /// A track for a stream of this audio format (only mono Opus is decoded).
    pub fn new(f: &AudioFormat) -> Result<Self, VoiceError> {
        Self::at_rate(f, f.sample_rate)
    }

    /// The same track decoded at another Opus rate (8, 12, 16, 24 or 48 kHz):
    /// browsers' WebCodecs decode Opus at 48 kHz, and comparing with them
    /// needs libopus at their rate, not a resampler.
    pub fn at_rate(f: &AudioFormat, rate: u32) -> Result<Self, VoiceError> {
        f.validate().map_err(|e| VoiceError::Format(e.to_string()))?;
        if f.channels != 1 {
            return Err(VoiceError::Format(format!("{}-channel audio (only mono is decoded)", f.channels)));
        }
        let at = AudioFormat { sample_rate: rate, ..*f };
        at.validate().map_err(|_| VoiceError::Format(format!("Opus does not decode at {rate} Hz")))?;
        let dec = opus::Decoder::new(rate, opus::Channels::Mono)?;
        Ok(Self { dec, frame: at.frame_samples(), pcm: Vec::new(), next: None, concealed: 0, late: 0 })
    }

    /// Decodes one packet into its place. An undecodable packet is an error
    /// and leaves its frame silent.
    pub fn add(&mut self, p: &AudioPacket) -> Result<(), VoiceError> {
        if self.next.is_some_and(|n| p.index < n) {
            self.late += 1;
            return Ok(());
        }
        let at = p.index as usize * self.frame;
        if at > self.pcm.len() + MAX_GAP_SAMPLES {
            return Err(VoiceError::Format(format!("audio frame {} is over an hour past the last", p.index)));
        }
        let mut buf = vec![0i16; self.frame.max(5760)];
        if self.next.is_some() && at == self.pcm.len() + self.frame {
            // One frame lost: let Opus conceal it.
            let n = self.dec.decode(&[], &mut buf[..self.frame], false)?;
            self.pcm.extend_from_slice(&buf[..n.min(self.frame)]);
            self.concealed += 1;
        }
        self.pcm.resize(at, 0);
        self.next = Some(p.index.saturating_add(1));
        let r = self.dec.decode(&p.data, &mut buf, false);
        // Whatever the packet's own duration, the frame keeps its place on the clock.
        let n = *r.as_ref().unwrap_or(&0);
        self.pcm.extend_from_slice(&buf[..n.min(self.frame)]);
        self.pcm.resize(at + self.frame, 0);
        r.map(|_| ()).map_err(VoiceError::from)
    }

    /// The decoded samples so far.
    pub fn samples(&self) -> &[i16] {
        &self.pcm
    }

    /// Takes the samples.
    pub fn into_samples(self) -> Vec<i16> {
        self.pcm
    }
}

/// Decodes packets (in stream order) into one track.
pub fn decode_packets<'a>(
    f: &AudioFormat,
    packets: impl IntoIterator<Item = &'a AudioPacket>,
) -> Result<Vec<i16>, VoiceError> {
    decode_packets_at(f, f.sample_rate, packets)
}

/// Decodes packets into one track at `rate` Hz (see [`Track::at_rate`]).
pub fn decode_packets_at<'a>(
    f: &AudioFormat,
    rate: u32,
    packets: impl IntoIterator<Item = &'a AudioPacket>,
) -> Result<Vec<i16>, VoiceError> {
    let mut t = Track::at_rate(f, rate)?;
    for p in packets {
        t.add(p)?;
    }
    Ok(t.into_samples())
}

/// Merges a face stream (header first, as `fap::clip` writes it) with its
/// voice: announces the audio in the header and puts each audio packet
/// where a live sender would send it — before the first face packet, keep-alive
/// or end that was ready later than the audio frame's last sample (a face
/// packet is ready at its last frame's time). The face packets keep their order.
pub fn interleave(face: Vec<Packet>, audio: Vec<AudioPacket>, f: AudioFormat) -> Vec<Packet> {
    let mut out = Vec::with_capacity(face.len() + audio.len());
    let mut audio = audio.into_iter().peekable();
    let mut fps = 25.0;
    let mut next = 0u32;
    for mut p in face {
        // When this packet is ready, in µs from the epoch (None: no time of its own).
        let ready = match &mut p {
            Packet::Header(h) => {
                h.audio = Some(f);
                fps = if h.fps.is_finite() && h.fps > 0.0 { f64::from(h.fps) } else { 25.0 };
                None
            }
            Packet::Frame(fr) => {
                let first = match fr.start {
                    Start::Intra(i) => i,
                    Start::After(skip) => next.saturating_add(skip),
                };
                next = first.saturating_add(u32::from(fr.count));
                Some(next - 1)
            }
            Packet::KeepAlive { next: n, .. } => {
                next = *n;
                Some(n.saturating_sub(1))
            }
            Packet::End { .. } => Some(u32::MAX),
            Packet::Keyframe(_) | Packet::Audio(_) | Packet::Patch(_) => None,
        };
        if let Some(frame) = ready {
            let t = if frame == u32::MAX { f64::INFINITY } else { f64::from(frame) * 1e6 / fps };
            while let Some(a) =
                audio.next_if(|a| (f64::from(a.index) + 1.0) * f64::from(f.frame_us) <= t + 0.5)
            {
                out.push(Packet::Audio(a));
            }
        }
        out.push(p);
    }
    let end = out.iter().rposition(|p| matches!(p, Packet::End { .. })).unwrap_or(out.len());
    let rest: Vec<Packet> = audio.map(Packet::Audio).collect();
    out.splice(end..end, rest);
    out
}

/// The voice of the last stream in `packets` (a `.salam` file's): its
/// format and audio packets, if its header announced any.
pub fn audio_of(packets: &[Packet]) -> Option<(AudioFormat, Vec<&AudioPacket>)> {
    let mut cur: Option<(AudioFormat, Vec<&AudioPacket>)> = None;
    for p in packets {
        match p {
            Packet::Header(h) => cur = h.audio.map(|f| (f, Vec::new())),
            Packet::Audio(a) => {
                if let Some((_, v)) = cur.as_mut() {
                    v.push(a);
                }
            }
            _ => {}
        }
    }
    cur
}

/// Reads a mono 16-bit WAV at [`SAMPLE_RATE`] (what the clips' `audio.wav` are).
pub fn read_wav(path: &Path) -> Result<Vec<i16>, VoiceError> {
    let r = hound::WavReader::open(path)?;
    let s = r.spec();
    if s.channels != 1 || s.sample_rate != SAMPLE_RATE || s.bits_per_sample != 16 {
        return Err(VoiceError::Format(format!(
            "{}: {} channel(s), {} Hz, {} bit: need mono 16 kHz 16-bit PCM (ffmpeg -i IN -ac 1 -ar 16000 -sample_fmt s16 OUT.wav)",
            path.display(),
            s.channels,
            s.sample_rate,
            s.bits_per_sample
        )));
    }
    r.into_samples::<i16>().collect::<Result<_, _>>().map_err(VoiceError::from)
}

/// Writes mono 16-bit PCM at `rate` Hz.
pub fn write_wav(path: &Path, pcm: &[i16], rate: u32) -> Result<(), VoiceError> {
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: rate,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut w = hound::WavWriter::create(path, spec)?;
    for &s in pcm {
        w.write_sample(s)?;
    }
    w.finalize()?;
    Ok(())
}

/// Signal-to-noise ratio of `test` against `reference` in dB over the
/// shorter length (infinite when equal), for checking one decoder against another.
pub fn snr_db(reference: &[i16], test: &[i16]) -> f64 {
    let (mut sig, mut err) = (0f64, 0f64);
    for (&a, &b) in reference.iter().zip(test) {
        sig += f64::from(a).powi(2);
        err += (f64::from(a) - f64::from(b)).powi(2);
    }
    if err == 0.0 { f64::INFINITY } else { 10.0 * (sig / err).log10() }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A vowel-like test signal: 180 Hz with harmonics, in 400 ms bursts
    /// separated by 600 ms of silence.
    pub(crate) fn speechy(seconds: f64) -> Vec<i16> {
        let n = (seconds * f64::from(SAMPLE_RATE)) as usize;
        (0..n)
            .map(|i| {
                let t = i as f64 / f64::from(SAMPLE_RATE);
                if t % 1.0 > 0.4 {
                    return 0;
                }
                let f = 180.0 + 20.0 * (t * 3.0).sin();
                let v: f64 =
                    (1..6).map(|h| (std::f64::consts::TAU * f * h as f64 * t).sin() / h as f64).sum();
                (v * 6000.0) as i16
            })
            .collect()
    }

    #[test]
    fn codes_at_a_few_kbits_and_leaves_silence_out() {
        let pcm = speechy(5.0);
        let pk = encode_pcm(&pcm, DEFAULT_BITRATE).unwrap();
        let bytes: usize = pk.iter().map(|p| p.data.len()).sum();
        let kbps = bytes as f64 * 8.0 / 5.0 / 1000.0;
        assert!(kbps > 2.0 && kbps < 10.0, "{kbps} kbit/s");
        // 84 frames of 60 ms; silence is 60 % of the signal, DTX needs a few frames to start.
        assert!(pk.len() < 70, "{} packets sent of 84", pk.len());
        let out = decode_packets(&format(), &pk).unwrap();
        // The track ends with the last frame sent (the rest is silence).
        assert_eq!(out.len(), (pk[pk.len() - 1].index as usize + 1) * FRAME_SAMPLES);
        // The bursts come back (Opus at 8 kbit/s is not waveform-exact: check energy).
        let energy = |s: &[i16]| s.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>();
        let (a, b) = (energy(&pcm[..6400]), energy(&out[..6400 + 320]));
        assert!(b > 0.3 * a && b < 3.0 * a, "{a} vs {b}");
        assert!(energy(&out[12_000..14_000]) < 1e-3 * a, "silence stays silent");
    }

    #[test]
    fn a_track_keeps_every_packet_at_its_time() {
        let pk = encode_pcm(&speechy(2.0), DEFAULT_BITRATE).unwrap();
        let f = format();
        let whole = decode_packets(&f, &pk).unwrap();
        // A late joiner (from packet 5) gets silence before, then the same frames
        // once the decoder has settled (Opus state differs only at the start).
        let late = decode_packets(&f, &pk[5..]).unwrap();
        assert_eq!(late.len(), whole.len());
        let at = pk[5].index as usize * FRAME_SAMPLES;
        assert!(late[..at].iter().all(|&v| v == 0));
        // A single loss is concealed, not silent, and the rest is in place.
        let mut lossy = pk.clone();
        let gone = lossy.remove(3);
        let mut t = Track::new(&f).unwrap();
        for p in &lossy {
            t.add(p).unwrap();
        }
        assert_eq!(t.concealed, 1);
        assert_eq!(t.samples().len(), whole.len());
        let s = gone.index as usize * FRAME_SAMPLES;
        assert!(t.samples()[s..s + FRAME_SAMPLES].iter().any(|&v| v != 0), "concealed, not zeros");
        // Repeats and garbage do not move anything.
        t.add(&pk[0]).unwrap();
        assert_eq!(t.late, 1);
        assert!(t.add(&AudioPacket { index: u32::MAX, data: vec![0xFC] }).is_err());
        assert_eq!(t.samples().len(), whole.len());
        assert!(snr_db(&whole, &whole).is_infinite());
        // At 48 kHz: three times the samples, the same places.
        let hi = decode_packets_at(&f, 48_000, &pk).unwrap();
        assert_eq!(hi.len(), 3 * whole.len());
        assert!(Track::at_rate(&f, 44_100).is_err());
    }

    #[test]
    fn interleaving_sends_each_audio_frame_once_it_is_captured() {
        use fap::packet::{FramePacket, StreamHeader};
        let fr = |seq, start, count| {
            Packet::Frame(FramePacket { seq, start, face_lost: false, count, payload: vec![1] })
        };
        let h = Packet::Header(StreamHeader {
            fps: 25.0,
            width: 0,
            height: 0,
            epoch_us: 0,
            codec: vec![],
            audio: None,
        });
        // Face packets ready at frames 2 (80 ms), 5 (200 ms), 9 (360 ms); then the end.
        let face = vec![
            h,
            fr(0, Start::Intra(0), 3),
            fr(1, Start::After(0), 3),
            fr(2, Start::After(1), 3),
            Packet::End { seq: 3, frames: 20 },
        ];
        let audio: Vec<AudioPacket> =
            [0, 1, 2, 5, 9].map(|index| AudioPacket { index, data: vec![9] }).into();
        let out = interleave(face, audio, format());
        let kinds: Vec<String> = out
            .iter()
            .map(|p| match p {
                Packet::Header(h) => format!("H{}", h.audio.is_some()),
                Packet::Frame(f) => format!("F{}", f.seq),
                Packet::Audio(a) => format!("A{}", a.index),
                Packet::End { .. } => "E".into(),
                _ => "?".into(),
            })
            .collect();
        // Audio 0 ends at 60 ms (before 80), 1 at 120 and 2 at 180 (before 200),
        // 5 at 360 (with frame 9), 9 after the last face packet.
        assert_eq!(kinds, ["Htrue", "A0", "F0", "A1", "A2", "F1", "A5", "F2", "A9", "E"]);
        let (f, a) = audio_of(&out).unwrap();
        assert_eq!((f, a.len()), (format(), 5));
    }

    #[test]
    fn wav_round_trips_and_says_what_it_needs() {
        let dir = std::env::temp_dir().join(format!("voice-wav-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.wav");
        let pcm = speechy(0.5);
        write_wav(&p, &pcm, SAMPLE_RATE).unwrap();
        assert_eq!(read_wav(&p).unwrap(), pcm);
        write_wav(&p, &pcm, 8000).unwrap();
        assert!(read_wav(&p).unwrap_err().to_string().contains("need mono 16 kHz"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
