// Range decoder, adaptive bit model and signed symbol model
// (proto/SPEC.md §6.1–6.3). All state is u32; `>>> 0` keeps it unsigned.

const TOP = 1 << 24;
const MAX_PAD = 4;
const MAX_CLASS = 20;

/** Adaptive binary model: p0 = P(bit 0) in 1/4096. */
export class BitModel {
  constructor(p0 = 2048, count = 0) {
    this.p0 = p0;
    this.count = count;
  }

  update(bit) {
    const c = this.count;
    const shift = c === 0 ? 1 : c <= 2 ? 2 : c <= 6 ? 3 : c <= 14 ? 4 : 5;
    if (bit) this.p0 -= this.p0 >> shift;
    else this.p0 += (4096 - this.p0) >> shift;
    this.count = Math.min(c + 1, 15);
  }
}

/** LZMA-style range decoder over one payload. */
export class RangeDecoder {
  constructor(data) {
    this.data = data;
    this.pos = 0;
    this.overrun = 0;
    this.range = 0xffffffff;
    this.code = 0;
    for (let i = 0; i < 4; i++) this.code = ((this.code << 8) | this.next()) >>> 0;
  }

  next() {
    if (this.pos < this.data.length) return this.data[this.pos++];
    this.overrun++;
    return 0;
  }

  decode(p0) {
    const bound = (this.range >>> 12) * p0;
    let bit;
    if (this.code < bound) {
      this.range = bound;
      bit = false;
    } else {
      this.code -= bound;
      this.range -= bound;
      bit = true;
    }
    while (this.range < TOP) {
      this.range = (this.range << 8) >>> 0;
      this.code = ((this.code << 8) | this.next()) >>> 0;
    }
    return bit;
  }

  bit(model) {
    const b = this.decode(model.p0);
    model.update(b);
    return b;
  }

  direct() {
    return this.decode(2048);
  }

  /** The payload was cut or corrupt (read further past its end than padding allows). */
  overran() {
    return this.overrun > MAX_PAD;
  }
}

/** Thrown when a magnitude does not fit i32: not a stream any encoder writes. */
export class TooLarge extends Error {}

/** Signed symbol model: zero flag, sign, unary class, direct mantissa. */
export class SymbolModel {
  constructor() {
    this.zero = [new BitModel(3072, 2), new BitModel(2048, 2)];
    this.sign = [new BitModel(2048, 2), new BitModel(1638, 2), new BitModel(2458, 2)];
    this.cls = [new BitModel(2458, 2)];
    for (let i = 1; i < 14; i++) this.cls.push(new BitModel(2867, 2));
    this.prevNz = false;
    this.lastSign = 0;
  }

  skip() {
    this.prevNz = false;
  }

  decode(dec) {
    if (!dec.bit(this.zero[this.prevNz ? 1 : 0])) {
      this.prevNz = false;
      return 0;
    }
    const neg = dec.bit(this.sign[this.lastSign]);
    let k = 0;
    while (k < MAX_CLASS && dec.bit(this.cls[Math.min(k, 13)])) k++;
    let m = 1;
    for (let i = 0; i < k; i++) m = m * 2 + (dec.direct() ? 1 : 0);
    if (m > 0x7fffffff) throw new TooLarge('symbol too large');
    this.prevNz = true;
    this.lastSign = neg ? 2 : 1;
    return neg ? -m : m;
  }
}
