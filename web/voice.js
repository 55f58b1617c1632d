// The voice of a stream (proto/SPEC.md §4.6) decoded with WebCodecs'
// AudioDecoder (Opus): each audio packet lands at its frame's place on the
// face's clock, so sample k plays at epochUs + k / rate, beside face
// frame floor(k · fps / rate), where `rate` is the decoder's output rate
// (Chromium decodes Opus at 48 kHz whatever the stream's rate). Gaps (silence that was not sent, or a
// late joiner's start) are silence. This mirrors `voice::Track` in Rust,
// except that a single lost frame is silence here where Rust conceals it.

/** Decoded frames kept (2,000 × 60 ms = 2 minutes). */
const KEEP_FRAMES = 2000;

/** True when this browser can decode the stream's voice. */
export async function voiceSupported(audio) {
  if (typeof AudioDecoder === 'undefined' || !audio) return false;
  const s = await AudioDecoder.isConfigSupported({ codec: 'opus', sampleRate: audio.sampleRate, numberOfChannels: audio.channels });
  return !!s.supported;
}

/** One stream's voice as a growing track of float samples (mono). */
export class VoiceTrack {
  /** `audio` is the stream header's audio format (envelope.js). */
  constructor(audio) {
    this.fmt = audio;
    this.frames = new Map(); // audio frame index -> Float32Array of one frame at `rate`
    this.rate = audio.sampleRate; // the output rate, once the decoder said
    this.pending = []; // indexes in decode order, matched to outputs
    this.next = null;
    this.late = 0;
    this.errors = 0;
    this.last = -1;
    this.onFrame = null; // (index, samples, rate): each frame as it is decoded, for playback
    this.decoder = new AudioDecoder({
      output: (d) => this.onData(d),
      error: () => { this.errors++; },
    });
    this.decoder.configure({ codec: 'opus', sampleRate: audio.sampleRate, numberOfChannels: audio.channels });
  }

  /** Decodes one audio packet ({index, data}); late or repeated packets are dropped. */
  add(p) {
    if (this.next !== null && p.index < this.next) {
      this.late++;
      return;
    }
    this.next = p.index + 1;
    this.pending.push(p.index);
    this.decoder.decode(new EncodedAudioChunk({ type: 'key', timestamp: p.index * this.fmt.frameUs, data: p.data }));
  }

  /** Samples in one frame at the output rate. */
  frameSamples() {
    return Math.round((this.rate * this.fmt.frameUs) / 1e6);
  }

  onData(d) {
    this.rate = d.sampleRate;
    const index = this.pending.shift();
    const n = this.frameSamples();
    const buf = new Float32Array(Math.max(n, d.numberOfFrames));
    d.copyTo(buf.subarray(0, d.numberOfFrames), { planeIndex: 0, format: 'f32-planar' });
    d.close();
    if (index === undefined) return;
    this.frames.set(index, buf.subarray(0, n));
    // Kept for samples() and level(): the last KEEP_FRAMES, not the whole call.
    if (this.frames.size > KEEP_FRAMES) this.frames.delete(this.frames.keys().next().value);
    this.last = Math.max(this.last, index);
    if (this.onFrame) this.onFrame(index, buf.subarray(0, n), this.rate);
  }

  /** Stops decoding (a new header, or the page going away). */
  close() {
    if (this.decoder.state !== 'closed') this.decoder.close();
  }

  /** Waits until every packet added so far is decoded. */
  async flush() {
    await this.decoder.flush();
  }

  /** The whole track: sample 0 at the stream's epoch, silence where nothing came (or what is no longer kept). */
  samples() {
    const n = this.frameSamples();
    const out = new Float32Array((this.last + 1) * n);
    for (const [i, f] of this.frames) out.set(f, i * n);
    return out;
  }

  /** RMS level (dBFS) of audio frame `index`, or -Infinity when silent. */
  level(index) {
    const f = this.frames.get(index);
    if (!f) return -Infinity;
    let e = 0;
    for (const v of f) e += v * v;
    return 10 * Math.log10(e / f.length || 1e-30);
  }
}
