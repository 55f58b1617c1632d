// The codec layer (proto/SPEC.md §5, §6.4–6.6): codec header, frame syntax,
// closed-loop reconstruction and derived FAPs; FCPs from ./mapping.js.

import { Reader } from './postcard.js';
import { CHANNELS } from './channels.js';
import { BitModel, RangeDecoder, SymbolModel, TooLarge } from './range.js';
import { FORMAT_VERSIONS } from './envelope.js';
import { fapsToFcps } from './mapping.js';

/**
 * Codec header versions this decoder reads: 2 (neutral FCPs as f32 pairs)
 * and 3 (the wire branch's: in 1/8 px as zigzag varints); the payload
 * bitstream is the same.
 */
const BITSTREAM_VERSIONS = [2, 3];
const MAX_STEP = 65535;
/** FAP slots: index = FAP number (1..78). */
const FAP_SLOTS = 79;

/** Why a stream cannot be decoded (header, corrupt payload, lost sync). */
export class CodecError extends Error {
  constructor(kind, message) {
    super(message);
    this.kind = kind;
  }
}

/** Parses and validates the codec header bytes of a stream header. */
export function parseCodecHeader(bytes) {
  const r = new Reader(bytes);
  let h;
  try {
    const bitstream = r.u8();
    const qscale = r.u16();
    const keyint = r.u32();
    const framesPerPacket = r.u8();
    const fcps = [];
    const coord = bitstream === 3 ? () => r.i32() / 8 : () => r.f32();
    for (let i = 0; i < 29; i++) fcps.push([coord(), coord()]);
    const frame = { origin: [r.f32(), r.f32()], axis: [r.f32(), r.f32()] };
    const fapu = { es0: r.f32(), ens0: r.f32(), mns0: r.f32(), mw0: r.f32(), irisd0: r.f32() };
    const noseDepth = r.f32();
    const n = r.u64();
    const channels = [];
    for (let i = 0; i < n; i++) channels.push({ fap: r.u8(), step: r.u32() });
    h = { bitstream, qscale, keyint, framesPerPacket, model: { fcps, frame, fapu, noseDepth }, channels };
  } catch (e) {
    throw new CodecError('header', `bad codec header: ${e.message}`);
  }
  validate(h);
  return h;
}

function validate(h) {
  const bad = (s) => {
    throw new CodecError('header', `bad codec header: ${s}`);
  };
  if (!BITSTREAM_VERSIONS.includes(h.bitstream)) bad(`bitstream version ${h.bitstream}, expected ${BITSTREAM_VERSIONS.join(' or ')}`);
  const m = h.model;
  const fapuOk = Object.values(m.fapu).every((v) => Number.isFinite(v) && v > 0);
  if (!fapuOk || !Number.isFinite(m.noseDepth) || m.noseDepth <= 0) bad('FAPU not finite and positive');
  const finite = (p) => p.every(Number.isFinite);
  if (!m.fcps.every(finite) || !finite(m.frame.origin) || !finite(m.frame.axis)) bad('neutral geometry not finite');
  // Rust computes the length in f32; the tolerance is far wider than the difference.
  if (Math.abs(Math.hypot(m.frame.axis[0], m.frame.axis[1]) - 1) > 1e-3) bad('face axis is not a unit vector');
  const seen = new Set();
  for (const c of h.channels) {
    if (!CHANNELS.has(c.fap)) bad(`unknown channel ${c.fap}`);
    if (seen.has(c.fap)) bad(`channel ${c.fap} listed twice`);
    seen.add(c.fap);
    if (c.step === 0 || c.step > MAX_STEP) bad(`channel ${c.fap} step ${c.step} outside 1..=${MAX_STEP}`);
  }
}

// Adaptive models of a stream (§6.4); a fresh set at every I-frame.
function contexts(n) {
  return {
    lost: new BitModel(),
    group: [0, 1, 2, 3].map(() => new BitModel()),
    intra: new SymbolModel(),
    chan: Array.from({ length: n }, () => new SymbolModel()),
  };
}

/** Derived FAPs (§6.6), filled in place. */
export function fillDerived(f) {
  const lower = f[52];
  f[3] = Math.max(0, -lower);
  f[4] = f[51];
  f[5] = lower;
  f[6] = f[53];
  f[7] = f[54];
  f[12] = f[59];
  f[13] = f[60];
  f[33] = Math.floor((f[31] + f[35]) / 2);
  f[34] = Math.floor((f[32] + f[36]) / 2);
}

/** Decodes the frame packets of one stream (one decoder per stream header). */
export class Decoder {
  /** @param header a parsed envelope header (envelope.js) */
  constructor(header) {
    if (!FORMAT_VERSIONS.includes(header.version)) {
      throw new CodecError('version', `stream format version ${header.version}, expected ${FORMAT_VERSIONS.join(' or ')}`);
    }
    this.format = header.format ?? header.version;
    this.header = parseCodecHeader(header.codec);
    const ch = this.header.channels;
    this.n = ch.length;
    this.groups = [[], [], [], []];
    ch.forEach((c, k) => this.groups[CHANNELS.get(c.fap).group].push(k));
    this.limits = ch.map((c) => ({ step: c.step, ...CHANNELS.get(c.fap) }));
    this.ctx = contexts(this.n);
    this.acc = new Int32Array(this.n);
    this.levels = new Int32Array(this.n);
    this.synced = false;
    this.nextSeq = 0;
    // Format 2: frame number after the last frame decoded or held, the last frame (held through skips), resyncs.
    this.nextFrame = 0;
    this.last = null;
    this.resyncs = 0;
  }

  /**
   * Decodes one frame packet (envelope.js 'frame') into
   * [{index, faps:Int32Array(79), fcps:[[x,y]×29], faceLost}].
   * Throws CodecError; after an error only an intra packet resyncs.
   */
  decode(p) {
    try {
      const out = this.decodeInner(p);
      this.synced = true;
      return out;
    } catch (e) {
      this.synced = false;
      throw e;
    }
  }

  /**
   * Format 2: the frames a keep-alive or end says were held, up to (not
   * including) frame `next`; `seq` is the number of the next frame packet.
   */
  holdUntil(seq, next) {
    if (!this.synced) return [];
    if (seq !== this.nextSeq) {
      this.synced = false;
      throw new CodecError('gap', `packet number ${seq}, expected ${this.nextSeq} (a packet was lost)`);
    }
    return this.held(next);
  }

  // Copies of the last frame, renumbered, up to frame `next` (bounded like Rust's).
  held(next) {
    if (!this.last) return [];
    const n = Math.min(Math.max(next - this.nextFrame, 0), 1 << 14);
    const out = [];
    for (let i = 0; i < n; i++) out.push({ ...this.last, index: (this.nextFrame + i) >>> 0 });
    this.nextFrame = Math.max(this.nextFrame, next);
    return out;
  }

  decodeInner(p) {
    if (p.count === 0) throw new CodecError('empty', `packet ${p.seq}: frame count 0`);
    let first = p.seq;
    let out = [];
    if (this.format === 2) {
      const inOrder = this.synced && p.seq === this.nextSeq;
      if (p.intra) {
        first = p.start.index;
        if (inOrder && first >= this.nextFrame) out = this.held(first);
        if (this.synced && !inOrder) this.resyncs++;
      } else {
        if (!this.synced) throw new CodecError('nointra', `packet ${p.seq}: predicted packet without a preceding intra packet`);
        if (!inOrder) throw new CodecError('gap', `packet number ${p.seq}, expected ${this.nextSeq} (a packet was lost)`);
        first = (this.nextFrame + p.start.skip) >>> 0;
        out = this.held(first);
      }
    } else if (!p.intra) {
      if (!this.synced) {
        throw new CodecError('nointra', `packet ${p.seq}: predicted packet without a preceding intra packet`);
      }
      if (p.seq !== this.nextSeq) {
        throw new CodecError('gap', `packet ${p.seq}: expected frame ${this.nextSeq} next (a packet was lost)`);
      }
    }
    const dec = new RangeDecoder(p.payload);
    for (let i = 0; i < p.count; i++) {
      const intra = p.intra && i === 0;
      if (intra) this.ctx = contexts(this.n);
      const corrupt = (what) => new CodecError('corrupt', `packet ${p.seq}, frame ${i}: corrupt payload (${what})`);
      let lost;
      try {
        lost = this.readFrame(dec, intra);
      } catch (e) {
        if (e instanceof TooLarge) throw corrupt('symbol too large');
        throw e;
      }
      const f = new Int32Array(FAP_SLOTS);
      const acc = intra ? new Int32Array(this.n) : Int32Array.from(this.acc);
      this.header.channels.forEach((c, k) => {
        const lim = this.limits[k];
        const level = this.levels[k];
        if (!intra && Math.abs(level) > lim.prange) throw corrupt(`FAP ${c.fap} level ${level} out of range`);
        const a = intra ? level : acc[k] + level;
        if (Math.abs(a) > lim.irange) throw corrupt(`FAP ${c.fap} level ${level} out of range`);
        acc[k] = a;
        f[c.fap] = a * lim.step;
      });
      this.acc = acc;
      fillDerived(f);
      out.push({ index: (first + i) >>> 0, faps: f, fcps: fapsToFcps(this.header.model, f), faceLost: lost });
    }
    if (dec.overran()) {
      throw new CodecError('corrupt', `packet ${p.seq}, frame ${p.count - 1}: corrupt payload (payload of ${p.payload.length} bytes ends too early)`);
    }
    if (this.format === 2) {
      this.nextSeq = (p.seq + 1) % 32;
      this.nextFrame = (first + p.count) >>> 0;
      this.last = out[out.length - 1];
    } else this.nextSeq = (p.seq + p.count) >>> 0;
    return out;
  }

  readFrame(dec, intra) {
    const { ctx, levels } = this;
    const lost = dec.bit(ctx.lost);
    if (intra) {
      for (let k = 0; k < this.n; k++) levels[k] = ctx.intra.decode(dec);
      return lost;
    }
    levels.fill(0);
    this.groups.forEach((members, g) => {
      if (members.length === 0) return;
      if (dec.bit(ctx.group[g])) for (const k of members) levels[k] = ctx.chan[k].decode(dec);
      else for (const k of members) ctx.chan[k].skip();
    });
    return lost;
  }
}

/**
 * Decodes a whole packet list like `salam decode`: headers restart, End
 * stops; in format 2 one frame per frame number (held frames included),
 * and a packet missing in a file is an error.
 */
export function decodePackets(packets) {
  let dec = null;
  let header = null;
  const frames = [];
  const need = () => {
    if (!dec) throw new CodecError('noheader', 'frame packet before any stream header');
    return dec;
  };
  for (const p of packets) {
    if (p.type === 'header') {
      header = p;
      dec = new Decoder(p);
    } else if (p.type === 'frame') {
      const d = need();
      const [expected, before] = [d.nextSeq, d.resyncs];
      frames.push(...d.decode(p));
      if (d.resyncs > before) throw new CodecError('gap', `packet number ${p.seq}, expected ${expected} (a packet is missing)`);
    } else if (p.type === 'keepalive') {
      frames.push(...need().holdUntil(p.seq, p.next));
    } else if (p.type === 'keyframe' || p.type === 'audio' || p.type === 'patch') {
      // the texture, the voice, the patch bank: no frames in them
    } else {
      if (p.format === 2) frames.push(...need().holdUntil(p.seq, p.frames));
      break;
    }
  }
  if (!header) throw new CodecError('noheader', 'frame packet before any stream header');
  return { header, frames };
}
