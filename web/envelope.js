// The packet envelope (proto/SPEC.md §4) and the `.salam` container (§3).
// The only module that knows the envelope layout: when the envelope format
// changes, this file (and its conformance tests) change, nothing else.

import { Reader, DecodeError } from './postcard.js';

/** Envelope format version this module reads. */
export const FORMAT_VERSION = 1;

/**
 * Parses one packet envelope.
 * @returns {{type:'header', version, fps, width, height, codec:Uint8Array, keyframeJpeg:Uint8Array|null}
 *          | {type:'frame', seq, timestampUs, intra, flags, count, payload:Uint8Array}
 *          | {type:'end'}}
 */
export function parsePacket(bytes) {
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
      return { type: 'header', version, fps, width, height, codec, keyframeJpeg };
    }
    case 1: {
      const seq = r.u32();
      const timestampUs = r.u64();
      const intra = r.bool();
      const flags = r.u8();
      const count = r.u8();
      const payload = r.bytes();
      return { type: 'frame', seq, timestampUs, intra, flags, count, payload };
    }
    case 2:
      return { type: 'end' };
    default:
      throw new DecodeError(0, `unknown packet variant ${variant}`);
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
  if (bytes[5] !== 1) throw new DecodeError(5, `container version ${bytes[5]}, expected 1`);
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
      out.push(parsePacket(body));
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
