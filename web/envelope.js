// The packet envelope (proto/SPEC.md §4) and the `.salam` container (§3),
// formats 1 (a postcard enum), 2 (a tag byte, 2 B per typical frame
// packet, times from the header's epoch, keep-alives, keyframe pieces) and 3
// (2 plus the voice: audio packets and the header's audio format; a message
// may hold audio packets before its last packet). Formats 2 and 3 share
// every layout but the header's, so their packets say `format: 2` and a
// header says its `version`.
// The only module that knows envelope layouts: the two cannot be confused,
// since format-1 packets start with byte 0–2 and format-2 ones with ≥ 0x10.
// Packets come out as one shape for both (`format` says which), so the
// decoder and the page only branch where the formats' meaning differs.

import { Reader, DecodeError } from './postcard.js';
import { parsePatch } from './bank.js';

/** Envelope format versions this module reads. */
export const FORMAT_VERSIONS = [1, 2, 3];

/** Largest Opus packet (RFC 6716 §3.4). */
const MAX_AUDIO = 1275;

/** The keyframe image of format 2 is at most this big. */
const MAX_KEYFRAME = 1 << 20;

/**
 * Parses one packet envelope.
 * @returns {{type:'header', version, fps, width, height, codec:Uint8Array, keyframeJpeg:Uint8Array|null}
 *          | {type:'frame', seq, timestampUs, intra, flags, count, payload:Uint8Array}
 *          | {type:'end'}}
 */
export function parsePacket(bytes) {
  if (bytes.length && bytes[0] >= 0x10) return parsePacketV2(bytes);
  const r = new Reader(bytes);
  const variant = r.u32();
  switch (variant) {
    case 0: {
      const version = r.u16();
      const fps = r.f32();
      const width = r.u16();
      const height = r.u16();
      const codec = r.bytes();
      const keyframeJpeg = r.option(() => r.bytes());
      return { type: 'header', format: 1, version, fps, width, height, codec, keyframeJpeg, epochUs: null };
    }
    case 1: {
      const seq = r.u32();
      const timestampUs = r.u64();
      const intra = r.bool();
      const flags = r.u8();
      const count = r.u8();
      const payload = r.bytes();
      return { type: 'frame', format: 1, seq, timestampUs, intra, flags, count, payload };
    }
    case 2:
      return { type: 'end', format: 1 };
    default:
      throw new DecodeError(0, `unknown packet variant ${variant}`);
  }
}

function done(r, what) {
  if (r.pos !== r.b.length) throw new DecodeError(r.pos, `${r.b.length - r.pos} trailing bytes after the ${what}`);
}

/**
 * Format 2 (proto/SPEC.md §4): frame packets carry a 5-bit packet number
 * `seq` and either `start.index` (I packets) or `start.skip` (P packets).
 */
function parsePacketV2(bytes) {
  const r = new Reader(bytes);
  const tag = r.u8();
  if (tag >= 0x80) {
    const intra = (tag & 0x40) !== 0;
    const seq = tag & 0x1f;
    const b = r.u8();
    const count = (b >> 4) + 1;
    const k = b & 0x0f;
    let start;
    if (intra) {
      if (k !== 0) throw new DecodeError(1, `I packet with skip field ${k}`);
      start = { index: r.u32() };
    } else {
      const skip = k < 15 ? k : 15 + r.u32();
      if (skip > 0xffffffff) throw new DecodeError(2, 'skip does not fit u32');
      start = { skip };
    }
    const payload = bytes.subarray(r.pos);
    return { type: 'frame', format: 2, seq, intra, flags: tag & 0x20 ? 1 : 0, count, start, payload };
  }
  switch (tag) {
    case 0x10: {
      const version = r.u8();
      if (version !== 2 && version !== 3) {
        throw new DecodeError(1, `stream header of envelope format ${version}, this reader needs format 2 or 3`);
      }
      const fps = r.f32();
      const width = r.u16();
      const height = r.u16();
      const epochUs = r.u64();
      const codec = r.bytes();
      const audio = version === 3 ? r.option(() => parseAudioFormat(r)) : null;
      done(r, 'stream header');
      return { type: 'header', format: 2, version, fps, width, height, epochUs, codec, audio, keyframeJpeg: null };
    }
    case 0x11: {
      const total = r.u32();
      const offset = r.u32();
      if (total > MAX_KEYFRAME) throw new DecodeError(1, `keyframe of ${total} bytes over 1 MiB`);
      const data = bytes.subarray(r.pos);
      if (offset + data.length > total) throw new DecodeError(r.pos, 'keyframe piece past the end of its image');
      return { type: 'keyframe', format: 2, total, offset, data };
    }
    case 0x12:
      return parsePatch(bytes);
    default:
  }
  if ((tag & 0xe0) === 0x20) {
    const p = parseAudio(r, tag);
    done(r, 'audio packet');
    return p;
  }
  if ((tag & 0xe0) === 0x40 || (tag & 0xe0) === 0x60) {
    const n = r.u32();
    done(r, tag < 0x60 ? 'keep-alive' : 'end');
    return tag < 0x60
      ? { type: 'keepalive', format: 2, seq: tag & 0x1f, next: n }
      : { type: 'end', format: 2, seq: tag & 0x1f, frames: n };
  }
  throw new DecodeError(0, `unknown packet type 0x${tag.toString(16).padStart(2, '0')}`);
}

/** The header's audio format (§4.1), checked as the Rust reader checks it. */
function parseAudioFormat(r) {
  const at = r.pos;
  const codec = r.u8();
  const sampleRate = r.u32();
  const channels = r.u8();
  const frameUs = r.u32();
  const ok = codec === 1 && [8000, 12000, 16000, 24000, 48000].includes(sampleRate) && (channels === 1 || channels === 2)
    && frameUs >= 2500 && frameUs <= 120000 && (sampleRate * frameUs) % 1e6 === 0;
  if (!ok) throw new DecodeError(at, `unsupported audio format ${JSON.stringify({ codec, sampleRate, channels, frameUs })}`);
  return { codec, sampleRate, channels, frameUs, frameSamples: (sampleRate * frameUs) / 1e6 };
}

/** An audio packet (§4.6) after its tag byte; `r` is left after its Opus bytes. */
function parseAudio(r, tag) {
  const at = r.pos;
  const high = r.u32();
  if (high >= 2 ** 27) throw new DecodeError(at, 'audio frame number exceeds 32 bits');
  const index = high * 32 + (tag & 0x1f);
  const lenAt = r.pos;
  const len = r.u32();
  if (len === 0 || len > MAX_AUDIO) throw new DecodeError(lenAt, `audio packet of ${len} bytes (1..=${MAX_AUDIO})`);
  if (r.pos + len > r.b.length) throw new DecodeError(r.pos, 'packet ends inside the audio data');
  const data = r.b.subarray(r.pos, r.pos + len);
  r.pos += len;
  return { type: 'audio', format: 2, index, data };
}

/**
 * One websocket message (§4.7): one or more packets, every one but the last
 * an audio packet (which says its own length).
 */
export function parseMessage(bytes) {
  if (!bytes.length) throw new DecodeError(0, 'empty message');
  const out = [];
  let pos = 0;
  while (pos < bytes.length) {
    if ((bytes[pos] & 0xe0) === 0x20) {
      const r = new Reader(bytes, pos + 1);
      try {
        out.push(parseAudio(r, bytes[pos]));
      } catch (e) {
        throw new DecodeError(e.offset ?? pos, e.message);
      }
      pos = r.pos;
    } else {
      const rest = bytes.subarray(pos);
      try {
        out.push(parsePacket(rest));
      } catch (e) {
        throw new DecodeError(pos + (e.offset ?? 0), e.message);
      }
      break;
    }
  }
  return out;
}

/** Time of audio frame `index` of a stream (µs since the Unix epoch), or null without audio. */
export function audioTimeUs(header, index) {
  return header.audio ? header.epochUs + index * header.audio.frameUs : null;
}

/**
 * A whole format-2 keyframe blob: varints x, y, w, h of the source-frame
 * rectangle the image covers, then the JPEG.
 */
export function parseKeyframeImage(blob) {
  const r = new Reader(blob);
  const rect = [r.u32(), r.u32(), r.u32(), r.u32()];
  if (rect[2] === 0 || rect[3] === 0) throw new DecodeError(0, `keyframe rectangle ${rect} is empty`);
  return { rect, jpeg: blob.subarray(r.pos) };
}

/** Puts the pieces of a format-2 keyframe image together (one per stream header). */
export class KeyframeAssembler {
  constructor() {
    this.reset();
  }

  reset() {
    this.buf = null;
    this.have = 0;
    this.got = null;
  }

  /** Adds a piece; returns the whole image once every byte has arrived. */
  add(piece) {
    if (!this.buf || this.buf.length !== piece.total) {
      this.buf = new Uint8Array(piece.total);
      this.got = new Uint8Array(piece.total);
      this.have = 0;
    }
    for (let i = 0; i < piece.data.length; i++) {
      const at = piece.offset + i;
      if (!this.got[at]) {
        this.got[at] = 1;
        this.have++;
      }
      this.buf[at] = piece.data[i];
    }
    return this.have === piece.total ? this.buf : null;
  }
}

const MAGIC = [0x53, 0x41, 0x4c, 0x41, 0x4d];
const MAX_PACKET = 16 << 20;

/** Splits a `.salam` file into parsed packets; errors name the byte offset. */
export function readContainer(bytes) {
  for (let i = 0; i < 5; i++) {
    if (i >= bytes.length) throw new DecodeError(i, 'file ends inside the magic: expected "SALAM"');
    if (bytes[i] !== MAGIC[i]) throw new DecodeError(i, 'not a .salam file: expected magic "SALAM"');
  }
  if (bytes.length < 6) throw new DecodeError(5, 'file ends before the version byte');
  const format = bytes[5];
  if (format < 1 || format > 3) throw new DecodeError(5, `container version ${format}, expected 1, 2 or 3`);
  const out = [];
  const r = new Reader(bytes, 6);
  while (r.pos < bytes.length) {
    const at = r.pos;
    let len;
    try {
      len = r.u32();
    } catch {
      throw new DecodeError(at, 'packet length cut off or over 32 bits');
    }
    if (len > MAX_PACKET) throw new DecodeError(at, `packet length ${len} over 16 MiB`);
    if (r.pos + len > bytes.length) throw new DecodeError(at, 'truncated packet');
    const body = bytes.subarray(r.pos, r.pos + len);
    try {
      const p = parsePacket(body);
      if ((p.format === 1) !== (format === 1)) {
        throw new DecodeError(0, `envelope format ${p.format} packet in a format ${format} file`);
      }
      out.push(p);
    } catch (e) {
      throw new DecodeError(r.pos + (e.offset ?? 0), `bad packet envelope: ${e.message}`);
    }
    r.pos += len;
  }
  return out;
}

/**
 * Splits a relay → client binary message: 4-byte big-endian stream id, then
 * the publisher's packets (§4.7: audio packets, then one more). `packet` is
 * the last of `packets`.
 */
export function parseRelayMessage(bytes) {
  if (bytes.length < 4) throw new DecodeError(0, 'relay message shorter than its stream id');
  const id = ((bytes[0] << 24) | (bytes[1] << 16) | (bytes[2] << 8) | bytes[3]) >>> 0;
  const body = bytes.subarray(4);
  const packets = body.length && body[0] < 0x10 ? [parsePacket(body)] : parseMessage(body);
  return { id, packet: packets.at(-1), packets };
}
