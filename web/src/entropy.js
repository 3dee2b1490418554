// The adaptive range decoder of docs/format/entropy.md (coddyac_batch/entropy/_kernels.py):
// integer streams, residual matrices and symbol streams. Every loop is bounded by the item
// count, itself bounded by the stream's length before anything is allocated. The per-symbol
// step (scan, renormalise, adapt) is written out in each decoder, as in the Python kernels: a
// helper called per symbol would cost the hot loop its speed.
import { CorruptArchiveError } from './errors.js';

const TOP = 1 << 24;
const INIT_RANGE = 0xffffffff;
const FLUSH_ADD = 0xffff;
const SLACK = 2;
const INC = 24;
const LIMIT = 1 << 13;
const LITERALS = 16;
const ESCAPE = 16;
const MAIN = 17;
const EXP = 63;
const RES_CLASSES = 16;
const RES_CONTEXTS = 64;
/** Values per byte an integer stream can hold at most (coder.py INTS_PER_BYTE). */
export const INTS_PER_BYTE = 4096;
/** Symbols per byte a symbol stream (alphabet >= 2) holds at most. */
export const SYMBOLS_PER_BYTE = 65536;
// The JS decoder keeps integers in doubles: exact below 2^53.
const MAX_EXPONENT = 52;

const ST_TRUNCATED = 'stream truncated (decoder read past the end of the data)';
const ST_BAD_SYMBOL = 'impossible symbol';
const ST_BAD_RAW = 'raw-bits chunk out of range';
const ST_BAD_END = 'does not end with the canonical flush';

function fail(what, msg, index, n) {
  throw new CorruptArchiveError(`${what}: ${msg} (at value ${index} of ${n})`);
}

function checkCount(n, nbytes, perByte, what) {
  if (n > perByte * nbytes) {
    throw new CorruptArchiveError(
      `${what}: ${nbytes} bytes cannot hold ${n} values (stream truncated or count wrong)`);
  }
}

function intModels(nContexts) {
  const freq = new Int32Array(nContexts * (MAIN + EXP)).fill(1);
  const tot = new Int32Array(2 * nContexts);
  for (let c = 0; c < nContexts; c++) {
    tot[c] = MAIN;
    tot[nContexts + c] = EXP;
  }
  return [freq, tot];
}

function halve(freq, base, n) {
  let t = 0;
  for (let j = base; j < base + n; j++) {
    const x = (freq[j] + 1) >> 1;
    freq[j] = x;
    t += x;
  }
  return t;
}

/**
 * Decode n integers. contexts: an Int32Array of n contexts (nCols 0), or null with nCols > 0:
 * the residual-matrix rule (row-major (n / nCols, nCols) matrix, 64 contexts).
 * Returns a Float64Array of n values.
 */
function decodeIntsCore(data, n, contexts, nContexts, nCols, what) {
  const out = new Float64Array(n);
  const [freq, tot] = intModels(nContexts);
  const expBase0 = nContexts * MAIN;
  const nd = data.length;
  const limit = nd + SLACK;
  let code = 0;
  for (let i = 0; i < 4; i++) code = code * 256 + (i < nd ? data[i] : 0);
  let rng = INIT_RANGE;
  let pos = 4;
  let k = 0;
  let prev = 0;
  for (let i = 0; i < n; i++) {
    let c;
    if (nCols === 0) {
      c = contexts[i];
    } else {
      if (k === 0) {
        c = 0;
      } else {
        const kc = k < RES_CLASSES ? k : RES_CLASSES - 1;
        const a = prev >= 0 ? prev : -prev;
        c = kc * 4 + (a < 2 ? a : a < 4 ? 2 : 3);
      }
      k++;
      if (k === nCols) k = 0;
    }
    let base = c * MAIN;
    let t = tot[c];
    let r = ((rng / t) >>> 0);
    let q = ((code / r) >>> 0);
    if (q >= t) fail(what, ST_BAD_SYMBOL, i, n);
    let j = base;
    let cum = 0;
    let f = freq[j];
    while (cum + f <= q) {
      cum += f;
      f = freq[++j];
    }
    code -= r * cum;
    rng = r * f;
    while (rng < TOP) {
      code = ((code << 8) | (pos < nd ? data[pos] : 0)) >>> 0;
      pos++;
      rng *= 256;
    }
    freq[j] = f + INC;
    t += INC;
    if (t > LIMIT) t = halve(freq, base, MAIN);
    tot[c] = t;
    const s = j - base;
    let v;
    if (s < ESCAPE) {
      v = (s & 1) ? -((s + 1) >> 1) : s >> 1;
    } else {
      base = expBase0 + c * EXP;
      const ti = nContexts + c;
      t = tot[ti];
      r = ((rng / t) >>> 0);
      q = ((code / r) >>> 0);
      if (q >= t) fail(what, ST_BAD_SYMBOL, i, n);
      j = base;
      cum = 0;
      f = freq[j];
      while (cum + f <= q) {
        cum += f;
        f = freq[++j];
      }
      code -= r * cum;
      rng = r * f;
      while (rng < TOP) {
        code = ((code << 8) | (pos < nd ? data[pos] : 0)) >>> 0;
        pos++;
        rng *= 256;
      }
      freq[j] = f + INC;
      t += INC;
      if (t > LIMIT) t = halve(freq, base, EXP);
      tot[ti] = t;
      const e = j - base;
      if (e > MAX_EXPONENT) {
        throw new CorruptArchiveError(`${what}: a value of ${e + 1} bits (at value ${i} of ${n}): ` +
          'beyond what this decoder holds exactly (2^53)');
      }
      let w = 1;
      let rem = e;
      while (rem > 0) {
        const kb = rem < 16 ? rem : 16;
        rem -= kb;
        rng = Math.floor(rng / (1 << kb));
        const qq = Math.floor(code / rng);
        if (qq >= (1 << kb)) fail(what, ST_BAD_RAW, i, n);
        code -= qq * rng;
        w = w * (1 << kb) + qq;
        while (rng < TOP) {
          code = ((code << 8) | (pos < nd ? data[pos] : 0)) >>> 0;
          pos++;
          rng *= 256;
        }
      }
      const u = w + (LITERALS - 1);
      v = (u % 2 === 1) ? -(u + 1) / 2 : u / 2;
    }
    if (pos > limit) fail(what, ST_TRUNCATED, i, n);
    out[i] = v;
    prev = v;
  }
  if (pos !== limit || code > FLUSH_ADD) fail(what, ST_BAD_END, n, n);
  return out;
}

/** decode_ints: n = contexts.length values (Float64Array). */
export function decodeInts(data, contexts, nContexts, what = 'int stream') {
  const n = contexts.length;
  if (n === 0) {
    if (data.length) throw new CorruptArchiveError(`${what}: ${data.length} bytes for 0 values`);
    return new Float64Array(0);
  }
  checkCount(n, data.length, INTS_PER_BYTE, what);
  return decodeIntsCore(data, n, contexts, nContexts, 0, what);
}

/** The contexts array of decode_ints built only after the count is checked against the bytes. */
export function checkIntCount(n, nbytes, what = 'int stream') {
  if (n === 0 && nbytes) throw new CorruptArchiveError(`${what}: ${nbytes} bytes for 0 values`);
  checkCount(n, nbytes, INTS_PER_BYTE, what);
}

/** decode_residual_matrix: an (M, N) matrix, row-major, as a Float64Array. */
export function decodeResidualMatrix(data, M, N, what = 'residual stream') {
  if (M * N === 0) {
    if (data.length) {
      throw new CorruptArchiveError(`${what}: ${data.length} bytes for a (${M}, ${N}) matrix`);
    }
    return new Float64Array(0);
  }
  checkCount(M * N, data.length, INTS_PER_BYTE, `${what} (${M} x ${N})`);
  return decodeIntsCore(data, M * N, null, RES_CONTEXTS, N, what);
}

/** decode_symbols: n symbols < alphabet with context order `order` (Uint8Array). */
export function decodeSymbols(data, n, alphabet, order, what = 'symbol stream') {
  if (n === 0) {
    if (data.length) throw new CorruptArchiveError(`${what}: ${data.length} bytes for 0 symbols`);
    return new Uint8Array(0);
  }
  if (alphabet >= 2) checkCount(n, data.length, SYMBOLS_PER_BYTE, what);
  else if (n > SYMBOLS_PER_BYTE * Math.max(data.length, 1)) {
    throw new CorruptArchiveError(`${what}: ${n} symbols of a 1-symbol alphabet`);
  }
  const nModels = alphabet ** order;
  if (nModels * alphabet > (1 << 24)) {
    throw new CorruptArchiveError(`${what}: order ${order} with ${alphabet} symbols is too large`);
  }
  const freq = new Int32Array(nModels * alphabet).fill(1);
  const tot = new Int32Array(nModels).fill(alphabet);
  const out = new Uint8Array(n);
  const nd = data.length;
  const limit = nd + SLACK;
  let code = 0;
  for (let i = 0; i < 4; i++) code = code * 256 + (i < nd ? data[i] : 0);
  let rng = INIT_RANGE;
  let pos = 4;
  const top = alphabet ** Math.max(order - 1, 0);
  let c = 0;
  let p1 = 0;
  for (let i = 0; i < n; i++) {
    const base = c * alphabet;
    let t = tot[c];
    const r = ((rng / t) >>> 0);
    const q = ((code / r) >>> 0);
    if (q >= t) fail(what, ST_BAD_SYMBOL, i, n);
    let j = base;
    let cum = 0;
    let f = freq[j];
    while (cum + f <= q) {
      cum += f;
      f = freq[++j];
    }
    code -= r * cum;
    rng = r * f;
    while (rng < TOP) {
      code = ((code << 8) | (pos < nd ? data[pos] : 0)) >>> 0;
      pos++;
      rng *= 256;
    }
    freq[j] = f + INC;
    t += INC;
    if (t > LIMIT) t = halve(freq, base, alphabet);
    tot[c] = t;
    if (pos > limit) fail(what, ST_TRUNCATED, i, n);
    const s = j - base;
    out[i] = s;
    if (order === 1) c = s;
    else if (order === 2) c = p1 * alphabet + s;
    else if (order > 2) c = (c - (i >= order ? out[i - order] * top : 0)) * alphabet + s;
    p1 = s;
  }
  if (pos !== limit || code > FLUSH_ADD) fail(what, ST_BAD_END, n, n);
  return out;
}
