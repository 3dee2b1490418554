// The connectivity and vertex-order streams (docs/format/connectivity.md; the Python side is
// coddyac_batch/connectivity/codec.py, _edgebreaker_decode_kernels.py, _edgebreaker_offset_kernels.py
// and vertex_order.py). Archive format versions 5 and later only (the whole mesh's streams).
import { CorruptArchiveError } from './errors.js';
import { decodeInts, decodeSymbols, INTS_PER_BYTE } from './entropy.js';
import { getVarint } from './varint.js';

const OP_C = 0; const OP_L = 1; const OP_E = 2; const OP_R = 3; const OP_S = 4; const OP_D = 5; const OP_X = 6; const OP_M = 7;
const MAX_ITEMS_PER_BYTE = 64;
const WHAT = 'connectivity stream';

const STATUS = {
  bad_op: 'impossible CLERS symbol for the decoder state',
  bad_offset: 'split offset or merge operand out of range',
  short: 'CLERS string ends inside a component',
  long: 'CLERS symbols left after the last component',
  ints: 'side ints not consumed exactly',
  capacity: 'more triangles or vertices than the header announces',
};

function corrupt(key) {
  return new CorruptArchiveError(`${WHAT}: ${STATUS[key]}`);
}

const FIELDS = ['n_faces', 'n_extra', 'n_components', 'n_symbols', 'n_isolated', 'clers_order',
  'clers_bytes', 'ints_bytes', 'flips_bytes', 'extra_bytes', 'pad_bytes'];

function deriveOffsets(ops, ints, derived) {
  const n = ops.length;
  const stOp = new Int32Array(n + 1);
  const stSum = new Float64Array(n + 1);
  const stAlive = new Uint8Array(n + 1);
  let sp = 0;
  let total = 0;
  let ii = 0;
  derived.fill(-1);
  for (let i = 0; i < n; i++) {
    const op = ops[i];
    if (op > OP_M) throw corrupt('bad_op');
    total += (op === OP_L || op === OP_R) ? -1 : op === OP_E ? -3 : 1;
    if (op === OP_S || op === OP_X) {
      if (op === OP_X) ii++;
      stOp[sp] = i;
      stSum[sp] = total;
      stAlive[sp] = 1;
      sp++;
    } else if (op === OP_M) {
      if (ii + 1 >= ints.length) throw corrupt('ints');
      const s = ints[ii];
      ii += 2;
      if (s < 0 || s >= sp) throw corrupt('bad_offset');
      const pos = sp - 1 - s;
      if (!stAlive[pos]) throw corrupt('bad_offset');
      stAlive[pos] = 0;
    } else if (op === OP_E) {
      while (sp > 0) {
        sp--;
        if (stAlive[sp]) {
          derived[stOp[sp]] = -(total - stSum[sp]) - 1;
          break;
        }
      }
    }
  }
  if (ii > ints.length) throw corrupt('ints');
}

function ebDecode(ops, derived, ints, nComp, faces, triples, isDummy) {
  const n = ops.length;
  const cap = 3 * nComp + n + 1;
  const occV = new Int32Array(cap);
  const occNext = new Int32Array(cap);
  const occPrev = new Int32Array(cap);
  const occOpp = new Int32Array(cap);
  const stG = new Int32Array(n + 1);
  const stLen = new Int32Array(n + 1);
  const stAlive = new Uint8Array(n + 1);
  const nVcap = isDummy.length;
  const nFcap = faces.length / 3;
  let nOcc = 0; let nTri = 0; let nDec = 0; let sp = 0; let i = 0; let ii = 0;
  for (let comp = 0; comp < nComp; comp++) {
    if (nDec + 3 > nVcap || nTri >= nFcap) throw corrupt('capacity');
    const v0 = nDec;
    for (let j = 0; j < 3; j++) {
      isDummy[v0 + j] = 0;
      triples[3 * (v0 + j)] = -1;
      triples[3 * (v0 + j) + 1] = -1;
      triples[3 * (v0 + j) + 2] = -1;
    }
    triples[3 * (v0 + 1)] = v0;
    triples[3 * (v0 + 2)] = v0;
    triples[3 * (v0 + 2) + 1] = v0 + 1;
    nDec += 3;
    faces[3 * nTri] = v0; faces[3 * nTri + 1] = v0 + 1; faces[3 * nTri + 2] = v0 + 2;
    nTri++;
    const o0 = nOcc; const o1 = nOcc + 1; const o2 = nOcc + 2;
    nOcc += 3;
    occV[o0] = v0; occV[o1] = v0 + 1; occV[o2] = v0 + 2;
    occNext[o0] = o2; occNext[o2] = o1; occNext[o1] = o0;
    occPrev[o2] = o0; occPrev[o1] = o2; occPrev[o0] = o1;
    occOpp[o0] = v0 + 1; occOpp[o2] = v0; occOpp[o1] = v0 + 2;
    let g = o1;
    let length = 3;
    for (;;) {
      if (i >= n) throw corrupt('short');
      const op = ops[i++];
      if (nTri >= nFcap || nOcc >= cap) throw corrupt('capacity');
      const rOcc = occNext[g];
      const lv = occV[g];
      const rv = occV[rOcc];
      if (op === OP_C || op === OP_D) {
        if (nDec >= nVcap) throw corrupt('capacity');
        const nv = nDec++;
        if (op === OP_D) {
          isDummy[nv] = 1;
          triples[3 * nv] = -1; triples[3 * nv + 1] = -1; triples[3 * nv + 2] = -1;
        } else {
          isDummy[nv] = 0;
          const o = occOpp[g];
          triples[3 * nv] = isDummy[lv] ? -1 : lv;
          triples[3 * nv + 1] = isDummy[rv] ? -1 : rv;
          triples[3 * nv + 2] = isDummy[o] ? -1 : o;
        }
        faces[3 * nTri] = nv; faces[3 * nTri + 1] = lv; faces[3 * nTri + 2] = rv;
        nTri++;
        const x = nOcc++;
        occV[x] = nv;
        occNext[g] = x; occPrev[x] = g; occNext[x] = rOcc; occPrev[rOcc] = x;
        occOpp[x] = lv; occOpp[g] = rv;
        g = x;
        length++;
      } else if (op === OP_R) {
        if (length < 3) throw corrupt('bad_op');
        const t = occNext[rOcc];
        faces[3 * nTri] = occV[t]; faces[3 * nTri + 1] = lv; faces[3 * nTri + 2] = rv;
        nTri++;
        occNext[g] = t; occPrev[t] = g; occOpp[g] = rv;
        length--;
      } else if (op === OP_L) {
        if (length < 3) throw corrupt('bad_op');
        const t = occPrev[g];
        faces[3 * nTri] = occV[t]; faces[3 * nTri + 1] = lv; faces[3 * nTri + 2] = rv;
        nTri++;
        occNext[t] = rOcc; occPrev[rOcc] = t; occOpp[t] = lv;
        g = t;
        length--;
      } else if (op === OP_E) {
        if (length !== 3) throw corrupt('bad_op');
        const t = occNext[rOcc];
        faces[3 * nTri] = occV[t]; faces[3 * nTri + 1] = lv; faces[3 * nTri + 2] = rv;
        nTri++;
        let found = false;
        while (sp > 0) {
          sp--;
          if (stAlive[sp]) {
            g = stG[sp];
            length = stLen[sp];
            found = true;
            break;
          }
        }
        if (!found) break;
      } else if (op === OP_S || op === OP_X || op === OP_M) {
        const split = op !== OP_M;
        let t;
        let len2 = 0;
        if (split) {
          let kk;
          if (op === OP_S) {
            kk = derived[i - 1];
          } else {
            if (ii >= ints.length) throw corrupt('ints');
            kk = ints[ii++];
          }
          if (kk < 1 || kk > length - 2) throw corrupt('bad_offset');
          if (kk <= length - 1 - kk) {
            t = rOcc;
            for (let s = 0; s < kk; s++) t = occNext[t];
          } else {
            t = g;
            for (let s = 0; s < length - 1 - kk; s++) t = occPrev[t];
          }
          len2 = length - kk;
          length = kk + 1;
        } else {
          if (ii + 1 >= ints.length) throw corrupt('ints');
          const s = ints[ii];
          const off = ints[ii + 1];
          ii += 2;
          if (s < 0 || s >= sp) throw corrupt('bad_offset');
          const pos = sp - 1 - s;
          if (!stAlive[pos]) throw corrupt('bad_offset');
          const mLen = stLen[pos];
          if (off < 0 || off >= mLen) throw corrupt('bad_offset');
          t = stG[pos];
          if (off <= mLen - off) {
            for (let k = 0; k < off; k++) t = occNext[t];
          } else {
            for (let k = 0; k < mLen - off; k++) t = occPrev[t];
          }
          stAlive[pos] = 0;
          length = length + mLen + 1;
        }
        const tip = occV[t];
        faces[3 * nTri] = tip; faces[3 * nTri + 1] = lv; faces[3 * nTri + 2] = rv;
        nTri++;
        const x = nOcc++;
        occV[x] = tip;
        const oldNext = occNext[t];
        const oldOpp = occOpp[t];
        occNext[t] = rOcc; occPrev[rOcc] = t; occOpp[t] = lv;
        occNext[g] = x; occPrev[x] = g; occNext[x] = oldNext; occPrev[oldNext] = x;
        occOpp[x] = oldOpp; occOpp[g] = rv;
        if (split) {
          stG[sp] = g;
          stLen[sp] = len2;
          stAlive[sp] = 1;
          sp++;
        }
        g = t;
      } else {
        throw corrupt('bad_op');
      }
    }
  }
  if (i !== n) throw corrupt('long');
  if (ii !== ints.length) throw corrupt('ints');
  return [nTri, nDec];
}

/** decode_connectivity: the decoded view of a connectivity stream. */
export function decodeConnectivity(buf, formatVersion) {
  if (buf.length < 6 || buf[0] !== 0x43 || buf[1] !== 0x42 || buf[2] !== 0x63 || buf[3] !== 0x6e) {
    throw new CorruptArchiveError(`${WHAT}: bad magic (not a connectivity stream)`);
  }
  if (buf[4] !== 1) throw new CorruptArchiveError(`${WHAT}: unsupported version ${buf[4]} (this reader: 1)`);
  if (buf[5] !== 11) throw new CorruptArchiveError(`${WHAT}: ${buf[5]} header fields, version 1 has 11`);
  let pos = 6;
  const v = {};
  for (const name of FIELDS) [v[name], pos] = getVarint(buf, pos, WHAT);
  const sizes = [v.clers_bytes, v.ints_bytes, v.flips_bytes, v.extra_bytes, v.pad_bytes];
  const total = pos + sizes.reduce((a, b) => a + b, 0);
  if (total !== buf.length) throw new CorruptArchiveError(`${WHAT}: ${buf.length} bytes, header announces ${total}`);
  const items = v.n_symbols + v.n_isolated + 3 * v.n_extra + v.n_components;
  if (items > MAX_ITEMS_PER_BYTE * buf.length) {
    throw new CorruptArchiveError(`${WHAT}: counts too large for a stream of ${buf.length} bytes`);
  }
  const nOps = v.n_symbols; const nComp = v.n_components; const nExtra = v.n_extra; const nIso = v.n_isolated;
  if (nComp > nOps || v.clers_order > 6 || nExtra > v.n_faces) throw new CorruptArchiveError(`${WHAT}: inconsistent header counts`);
  if (v.clers_order > 2 && formatVersion !== undefined && formatVersion < 4) {
    throw new CorruptArchiveError(`${WHAT}: CLERS context order ${v.clers_order} appears from archive format version 4 on, this archive is version ${formatVersion}`);
  }
  const parts = [];
  for (const s of sizes) {
    parts.push(buf.subarray(pos, pos + s));
    pos += s;
  }
  const [clersData, intsData, flipsData, extraData, pad] = parts;
  if (pad.some((b) => b !== 0)) throw new CorruptArchiveError(`${WHAT}: non-zero padding`);
  const ops = decodeSymbols(clersData, nOps, 8, v.clers_order, 'symbol stream');
  let nInts = 0;
  for (let i = 0; i < nOps; i++) nInts += ops[i] === OP_X ? 1 : ops[i] === OP_M ? 2 : 0;
  const ctx = new Int32Array(nInts);
  for (let i = 0, at = 0; i < nOps; i++) {
    if (ops[i] === OP_X) ctx[at++] = 0;
    else if (ops[i] === OP_M) { ctx[at++] = 1; ctx[at++] = 2; }
  }
  const side = decodeInts(intsData, ctx, 3);
  const derived = new Float64Array(nOps);
  deriveOffsets(ops, side, derived);
  let nCD = 0;
  for (let i = 0; i < nOps; i++) if (ops[i] === OP_C || ops[i] === OP_D) nCD++;
  const nTravV = 3 * nComp + nCD;
  const nAll = nTravV + nIso;
  const faces = new Int32Array(3 * (nOps + nComp));
  const triples = new Int32Array(3 * nAll).fill(-1);
  const isDummy = new Uint8Array(nAll);
  const [nTri, nDec] = ebDecode(ops, derived, side, nComp, faces, triples.subarray(0, 3 * nTravV), isDummy.subarray(0, nTravV));
  if (nTri !== nOps + nComp || nDec !== nTravV) throw new CorruptArchiveError(`${WHAT}: traversal does not match the symbol counts`);
  let nReal = 0;
  for (let t = 0; t < nTri; t++) {
    if (!isDummy[faces[3 * t]] && !isDummy[faces[3 * t + 1]] && !isDummy[faces[3 * t + 2]]) nReal++;
  }
  const traversalFaces = new Int32Array(3 * nReal);
  for (let t = 0, r = 0; t < nTri; t++) {
    const a = faces[3 * t]; const b = faces[3 * t + 1]; const c = faces[3 * t + 2];
    if (!isDummy[a] && !isDummy[b] && !isDummy[c]) {
      traversalFaces[3 * r] = a; traversalFaces[3 * r + 1] = b; traversalFaces[3 * r + 2] = c;
      r++;
    }
  }
  if (nReal + nExtra !== v.n_faces) throw new CorruptArchiveError(`${WHAT}: ${nReal} + ${nExtra} faces, header says ${v.n_faces}`);
  const flips = flipsData.length ? decodeSymbols(flipsData, nReal, 2, 1, 'symbol stream') : new Uint8Array(nReal);
  const ectx = new Int32Array(3 * nExtra);
  for (let i = 0; i < ectx.length; i++) ectx[i] = i % 3;
  const ev = decodeInts(extraData, ectx, 3);
  const extra = new Float64Array(3 * nExtra);
  let first = 0;
  for (let f = 0; f < nExtra; f++) {
    first += ev[3 * f];
    extra[3 * f] = first;
    extra[3 * f + 1] = ev[3 * f + 1] + first;
    extra[3 * f + 2] = ev[3 * f + 2] + first;
  }
  for (let k = 0; k < extra.length; k++) {
    const x = extra[k];
    if (x < 0 || x >= nAll || isDummy[x]) throw new CorruptArchiveError(`${WHAT}: extra face names a missing or dummy vertex`);
  }
  return {
    nDecoded: nAll, isDummy, traversalFaces, triples, flips, extraFaces: Int32Array.from(extra),
    nFaces: v.n_faces, nComponents: nComp, nIsolated: nIso,
  };
}

const ORDER_WHAT = 'vertex-order stream';
const ORDER_CLASSES = 2 + 2 * 41;

function deltas(cls, mantData) {
  const n = cls.length;
  let nWide = 0;
  for (let i = 0; i < n; i++) if (cls[i] >= 4) nWide++;
  if (nWide > INTS_PER_BYTE * mantData.length && nWide) {
    throw new CorruptArchiveError(`int stream: ${mantData.length} bytes cannot hold ${nWide} values (stream truncated or count wrong)`);
  }
  const ctx = new Int32Array(nWide);
  for (let i = 0, at = 0; i < n; i++) if (cls[i] >= 4) ctx[at++] = (cls[i] - 2) >> 1;
  const mant = decodeInts(mantData, ctx, 41);
  const delta = new Float64Array(n);
  for (let i = 0, at = 0; i < n; i++) {
    const c = cls[i];
    if (c === 0) delta[i] = 1;
    else if (c === 1) delta[i] = 0;
    else {
      const e = (c - 2) >> 1;
      let m = 2 ** e - 1;
      if (e >= 1) {
        const half = 2 ** (e - 1);
        const x = mant[at++];
        if (x < -half || x >= half) throw new CorruptArchiveError(`${ORDER_WHAT}: mantissa out of range`);
        m += x + half;
      }
      delta[i] = c % 2 === 0 ? m + 2 : -m - 1;
    }
  }
  return delta;
}

function subStream(buf, pos, what) {
  if (pos >= buf.length || buf[pos] > 2) throw new CorruptArchiveError(`${ORDER_WHAT}: ${what}: missing or bad symbol order`);
  const [size, start] = getVarint(buf, pos + 1, ORDER_WHAT);
  if (start + size > buf.length) throw new CorruptArchiveError(`${ORDER_WHAT}: ${what} runs past the end`);
  return [buf[pos], buf.subarray(start, start + size), start + size];
}

/** decode_vertex_order: original id per decoded vertex (Int32Array, -1 at dummies). */
export function decodeVertexOrder(buf, decoded, nOriginal, complete = true) {
  const { isDummy } = decoded;
  let nReal = 0;
  for (let i = 0; i < isDummy.length; i++) if (!isDummy[i]) nReal++;
  if (nOriginal < 0 || (complete && nOriginal > nReal)) {
    throw new CorruptArchiveError(`${ORDER_WHAT}: ${nOriginal} original vertices for ${nReal} decoded non-dummy vertices`);
  }
  if (buf.length < 4 || buf[0] !== 1 || buf[1] >= 4) throw new CorruptArchiveError(`${ORDER_WHAT}: bad version or mode`);
  const ids = new Float64Array(nReal);
  const mode = buf[1];
  if (mode === 3) {
    if (buf.length < 6) throw new CorruptArchiveError(`${ORDER_WHAT}: truncated header`);
    const nSlots = buf[2]; const nearBits = buf[3];
    if (nSlots < 2 || nSlots > 16 || nearBits > 41) throw new CorruptArchiveError(`${ORDER_WHAT}: bad slot count ${nSlots} or threshold ${nearBits}`);
    let [order, data, pos] = subStream(buf, 4, 'slot stream');
    const slot = decodeSymbols(data, nReal, nSlots, order);
    const cls = new Uint8Array(nReal);
    for (let j = 0; j < nSlots; j++) {
      let count = 0;
      for (let i = 0; i < nReal; i++) if (slot[i] === j) count++;
      [order, data, pos] = subStream(buf, pos, `class stream of slot ${j}`);
      const c = decodeSymbols(data, count, ORDER_CLASSES, order);
      for (let i = 0, at = 0; i < nReal; i++) if (slot[i] === j) cls[i] = c[at++];
    }
    const delta = deltas(cls, buf.subarray(pos));
    const cache = new Float64Array(nSlots).fill(-1);
    const near = 2 ** nearBits;
    for (let i = 0; i < nReal; i++) {
      const x = cache[slot[i]] + delta[i];
      ids[i] = x;
      const last = Math.abs(delta[i] - 1) < near ? slot[i] : nSlots - 1;
      for (let j = last; j > 0; j--) cache[j] = cache[j - 1];
      cache[0] = x;
    }
  } else {
    const order = buf[2];
    if (order > 2) throw new CorruptArchiveError(`${ORDER_WHAT}: bad symbol order ${order}`);
    const [nSym, pos] = getVarint(buf, 3, ORDER_WHAT);
    if (pos + nSym > buf.length) throw new CorruptArchiveError(`${ORDER_WHAT}: symbol stream runs past the end`);
    const alphabet = mode === 1 ? 2 * ORDER_CLASSES : ORDER_CLASSES;
    const sym = decodeSymbols(buf.subarray(pos, pos + nSym), nReal, alphabet, order);
    const cls = mode === 1 ? sym.map((s) => s >> 1) : sym;
    const delta = deltas(cls, buf.subarray(pos + nSym));
    let p1 = -1; let p2 = -1;
    for (let i = 0; i < nReal; i++) {
      const pred = mode === 0 ? p1 : mode === 1 ? ((sym[i] & 1) ? p2 : p1) : -1;
      const x = pred + delta[i];
      ids[i] = x;
      p2 = p1;
      p1 = x;
    }
  }
  for (let i = 0; i < nReal; i++) {
    if (!(ids[i] >= 0 && ids[i] < nOriginal)) throw new CorruptArchiveError(`${ORDER_WHAT}: vertex id out of [0, ${nOriginal})`);
  }
  if (complete) {
    const seen = new Uint8Array(nOriginal);
    for (let i = 0; i < nReal; i++) seen[ids[i]] = 1;
    for (let i = 0; i < nOriginal; i++) if (!seen[i]) throw new CorruptArchiveError(`${ORDER_WHAT}: an original vertex id is missing`);
  }
  const out = new Int32Array(isDummy.length).fill(-1);
  for (let d = 0, r = 0; d < isDummy.length; d++) if (!isDummy[d]) out[d] = ids[r++];
  return out;
}

/** restore_faces: the input's faces in original ids (Int32Array, 3 a face). */
export function restoreFaces(decoded, d2o) {
  const tf = decoded.traversalFaces;
  const nT = tf.length / 3;
  const ex = decoded.extraFaces;
  const out = new Int32Array(tf.length + ex.length);
  for (let t = 0; t < nT; t++) {
    const a = tf[3 * t]; let b = tf[3 * t + 1]; let c = tf[3 * t + 2];
    if (decoded.flips[t]) { const s = b; b = c; c = s; }
    out[3 * t] = d2o[a]; out[3 * t + 1] = d2o[b]; out[3 * t + 2] = d2o[c];
  }
  for (let k = 0; k < ex.length; k++) out[tf.length + k] = d2o[ex[k]];
  for (let k = 0; k < out.length; k++) if (out[k] < 0) throw new CorruptArchiveError('vertex order maps a face vertex to a dummy');
  return out;
}
