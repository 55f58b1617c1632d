// Postcard primitives (proto/SPEC.md §2): the reader the envelope and the
// codec header share, so both reject malformed bytes the same way.

/** A malformed byte sequence, with the offset of the problem. */
export class DecodeError extends Error {
  constructor(offset, what) {
    super(`byte ${offset}: ${what}`);
    this.offset = offset;
  }
}

/** Sequential postcard reader over a Uint8Array. */
export class Reader {
  constructor(bytes, offset = 0) {
    this.b = bytes;
    this.pos = offset;
  }

  u8() {
    if (this.pos >= this.b.length) throw new DecodeError(this.pos, 'unexpected end');
    return this.b[this.pos++];
  }

  bool() {
    const at = this.pos;
    const v = this.u8();
    if (v > 1) throw new DecodeError(at, `bool byte ${v}`);
    return v === 1;
  }

  // LEB128 varint of at most `maxBytes` whose value fits `bits` bits.
  // Returned as a Number (exact up to 2^53; u64 timestamps in µs fit).
  varint(bits) {
    const at = this.pos;
    const maxBytes = Math.ceil(bits / 7);
    let v = 0;
    let mul = 1;
    for (let i = 0; i < maxBytes; i++) {
      const byte = this.u8();
      v += (byte & 0x7f) * mul;
      mul *= 128;
      if ((byte & 0x80) === 0) {
        if (v >= 2 ** bits) throw new DecodeError(at, `varint does not fit u${bits}`);
        return v;
      }
    }
    throw new DecodeError(at, `varint longer than ${maxBytes} bytes`);
  }

  /** i32: zigzag, then a u32 varint. */
  i32() {
    const z = this.varint(32);
    return z % 2 === 0 ? z / 2 : -(z + 1) / 2;
  }

  u16() { return this.varint(16); }
  u32() { return this.varint(32); }
  u64() { return this.varint(64); }

  f32() {
    if (this.pos + 4 > this.b.length) throw new DecodeError(this.pos, 'unexpected end in f32');
    const v = new DataView(this.b.buffer, this.b.byteOffset + this.pos, 4).getFloat32(0, true);
    this.pos += 4;
    return v;
  }

  bytes() {
    const at = this.pos;
    const n = this.u64();
    if (this.pos + n > this.b.length) throw new DecodeError(at, `byte vector of ${n} past the end`);
    const out = this.b.subarray(this.pos, this.pos + n);
    this.pos += n;
    return out;
  }

  option(read) {
    const at = this.pos;
    const tag = this.u8();
    if (tag === 0) return null;
    if (tag === 1) return read();
    throw new DecodeError(at, `option tag ${tag}`);
  }
}
