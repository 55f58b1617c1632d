// The packet envelope (proto/SPEC.md §4) and the `.salam` container (§3),
// formats 1 (a postcard enum) and 2 (a tag byte, 2 B per typical frame
// packet, times from the header's epoch, keep-alives, keyframe pieces).
// The only module that knows envelope layouts: the two cannot be confused,
// since format-1 packets start with byte 0–2 and format-2 ones with ≥ 0x10.
// Packets come out as one shape for both (`format` says which), so the
// decoder and the page only branch where the formats' meaning differs.

import { Reader, DecodeError } from './postcard.js';

/** Envelope format versions this module reads. */
export const FORMAT_VERSIONS = [1, 2];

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
      if (version !== 2) throw new DecodeError(1, `stream header of envelope format ${version}, this reader needs format 2`);
      const fps = r.f32();
      const width = r.u16();
      const height = r.u16();
      const epochUs = r.u64();
      const codec = r.bytes();
      done(r, 'stream header');
      return { type: 'header', format: 2, version, fps, width, height, epochUs, codec, keyframeJpeg: null };
    }
    case 0x11: {
      const total = r.u32();
      const offset = r.u32();
      if (total > MAX_KEYFRAME) throw new DecodeError(1, `keyframe of ${total} bytes over 1 MiB`);
      const data = bytes.subarray(r.pos);
      if (offset + data.length > total) throw new DecodeError(r.pos, 'keyframe piece past the end of its image');
      return { type: 'keyframe', format: 2, total, offset, data };
    }
    default:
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
  if (format !== 1 && format !== 2) throw new DecodeError(5, `container version ${format}, expected 1 or 2`);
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
      if (p.format !== format) throw new DecodeError(0, `envelope format ${p.format} packet in a format ${format} file`);
      out.push(p);
    } catch (e) {
      throw new DecodeError(r.pos + (e.offset ?? 0), `bad packet envelope: ${e.message}`);
    }
    r.pos += len;
  }
  return out;
}

/** Splits a relay → client binary message: 4-byte big-endian stream id, then one packet. */
export function parseRelayMessage(bytes) {
  if (bytes.length < 4) throw new DecodeError(0, 'relay message shorter than its stream id');
  const id = ((bytes[0] << 24) | (bytes[1] << 16) | (bytes[2] << 8) | bytes[3]) >>> 0;
  return { id, packet: parsePacket(bytes.subarray(4)) };
}
