// The integer predictors of the coefficients (docs/FORMAT.md section 6; coddyac_batch/predict/).
// Integers are held in doubles: every value is checked to stay below LIMIT, where every sum the
// predictors form is exact.
import { CorruptArchiveError } from './errors.js';

// |q| <= 2^32: a weighted sum (weights summing to at most 16 * 16384) stays below 2^53.
const LIMIT = 2 ** 32;
const WEIGHT_ONE = 65536;
const ERR_FLOOR = 4;
const ERR_CAP = 1 << 20;
const MAX_WEIGHTED = 16;

/** coding_slots: [slotOfDecoded (Int32Array), originalOfSlot (Int32Array)]; throws if an original is missing. */
export function codingSlots(ownedOfDecoded, nOriginal, what) {
  const firstSeen = new Int32Array(nOriginal).fill(-1);
  for (let d = ownedOfDecoded.length - 1; d >= 0; d--) {
    const o = ownedOfDecoded[d];
    if (o >= 0) firstSeen[o] = d;
  }
  for (let o = 0; o < nOriginal; o++) {
    if (firstSeen[o] < 0) throw new CorruptArchiveError(`${what}: decoded_to_original does not cover every original vertex`);
  }
  const firsts = Int32Array.from(firstSeen).sort();
  const originalOfSlot = new Int32Array(nOriginal);
  const slotOfOriginal = new Int32Array(nOriginal);
  for (let s = 0; s < nOriginal; s++) {
    originalOfSlot[s] = ownedOfDecoded[firsts[s]];
    slotOfOriginal[originalOfSlot[s]] = s;
  }
  const slotOfDecoded = new Int32Array(ownedOfDecoded.length).fill(-1);
  for (let d = 0; d < ownedOfDecoded.length; d++) {
    const o = ownedOfDecoded[d];
    if (o >= 0) slotOfDecoded[d] = slotOfOriginal[o];
  }
  return [slotOfDecoded, originalOfSlot, firsts];
}

/** The single-parallelogram plan: {ptr, refs, weights, den}. */
function singlePlan(triples, slotOfDecoded, firsts, nSlots) {
  const ptr = new Int32Array(nSlots + 1);
  const refs = new Int32Array(3 * nSlots);
  const weights = new Int32Array(3 * nSlots);
  const den = new Int32Array(nSlots);
  let at = 0;
  const slotOf = (d) => (d >= 0 ? slotOfDecoded[d] : -1);
  for (let s = 0; s < nSlots; s++) {
    const d = firsts[s];
    const a = slotOf(triples[3 * d]); const b = slotOf(triples[3 * d + 1]); const o = slotOf(triples[3 * d + 2]);
    den[s] = 1;
    if (a >= 0 && b >= 0 && o >= 0) {
      refs[at] = a; weights[at++] = 1;
      refs[at] = b; weights[at++] = 1;
      refs[at] = o; weights[at++] = -1;
    } else if (a >= 0 && b >= 0) {
      refs[at] = a; weights[at++] = 1;
      refs[at] = b; weights[at++] = 1;
      den[s] = 2;
    } else if (a >= 0) {
      refs[at] = a; weights[at++] = 1;
    } else if (s > 0) {
      refs[at] = s - 1; weights[at++] = 1;
    }
    ptr[s + 1] = at;
  }
  return { ptr, refs, weights, den };
}

/** _across: the tip across the edge each corner faces (-1 on a border), as the Python kernel pairs them. */
function across(faces) {
  const t = faces.length / 3;
  const n = 3 * t;
  let span = 0;
  for (let k = 0; k < faces.length; k++) if (faces[k] + 1 > span) span = faces[k] + 1;
  const low = new Int32Array(n); const high = new Int32Array(n);
  const start = new Int32Array(span + 1);
  for (let f = 0; f < t; f++) {
    for (let k = 0; k < 3; k++) {
      const a = faces[3 * f + ((k + 1) % 3)]; const b = faces[3 * f + ((k + 2) % 3)];
      low[3 * f + k] = a < b ? a : b;
      high[3 * f + k] = a < b ? b : a;
      start[(a < b ? a : b) + 1]++;
    }
  }
  for (let v = 0; v < span; v++) start[v + 1] += start[v];
  const fill = start.slice(0, span);
  const order = new Int32Array(n);
  for (let c = 0; c < n; c++) order[fill[low[c]]++] = c;
  for (let v = 0; v < span; v++) {
    const s = start[v]; const e = start[v + 1];
    if (e - s > 32) {
      const sub = Array.from(order.subarray(s, e));
      sub.sort((x, y) => high[x] - high[y] || x - y);
      for (let j = 0; j < sub.length; j++) order[s + j] = sub[j];
      continue;
    }
    for (let j = s + 1; j < e; j++) {
      const x = order[j];
      let k = j - 1;
      while (k >= s && high[order[k]] > high[x]) { order[k + 1] = order[k]; k--; }
      order[k + 1] = x;
    }
  }
  const out = new Int32Array(n).fill(-1);
  for (let i = 0; i + 1 < n; i++) {
    const c = order[i]; const d = order[i + 1];
    if (low[c] === low[d] && high[c] === high[d]) out[c] = faces[d];
  }
  for (let i = 0; i + 1 < n; i++) {
    const c = order[i]; const d = order[i + 1];
    if (low[c] === low[d] && high[c] === high[d]) out[d] = faces[c];
  }
  return out;
}

function multiPlan(faces, slotOfDecoded, nSlots, single) {
  const t = faces.length / 3;
  const counts = new Int32Array(nSlots);
  const acr = t ? across(faces) : new Int32Array(0);
  const target = new Int32Array(3 * t).fill(-1);
  for (let c = 0; c < 3 * t; c++) {
    if (acr[c] < 0) continue;
    const f = (c / 3) | 0; const k = c - 3 * f;
    const s = slotOfDecoded[faces[c]];
    const x = slotOfDecoded[faces[3 * f + ((k + 1) % 3)]];
    const y = slotOfDecoded[faces[3 * f + ((k + 2) % 3)]];
    const o = slotOfDecoded[acr[c]];
    if (s >= 0 && x >= 0 && x < s && y >= 0 && y < s && o >= 0 && o < s) {
      target[c] = s;
      counts[s]++;
    }
  }
  const first = new Int32Array(nSlots + 1);
  for (let s = 0; s < nSlots; s++) first[s + 1] = first[s] + counts[s];
  const quads = new Int32Array(3 * first[nSlots]);
  const fill = first.slice(0, nSlots);
  for (let c = 0; c < 3 * t; c++) {
    const s = target[c];
    if (s < 0) continue;
    const f = (c / 3) | 0; const k = c - 3 * f;
    const i = fill[s]++;
    quads[3 * i] = slotOfDecoded[faces[3 * f + ((k + 1) % 3)]];
    quads[3 * i + 1] = slotOfDecoded[faces[3 * f + ((k + 2) % 3)]];
    quads[3 * i + 2] = slotOfDecoded[acr[c]];
  }
  const ptr = new Int32Array(nSlots + 1);
  const den = new Int32Array(nSlots);
  for (let s = 0; s < nSlots; s++) {
    if (counts[s]) { ptr[s + 1] = ptr[s] + 3 * counts[s]; den[s] = counts[s]; } else {
      ptr[s + 1] = ptr[s] + single.ptr[s + 1] - single.ptr[s];
      den[s] = single.den[s];
    }
  }
  const refs = new Int32Array(ptr[nSlots]);
  const weights = new Int32Array(ptr[nSlots]);
  for (let s = 0; s < nSlots; s++) {
    let p = ptr[s];
    if (counts[s]) {
      // The Python plan sorts each slot's (x, y, o) triples; their order changes no sum (every
      // predictor, the weighted one included, uses them only through sums), so they stay in
      // corner order here.
      for (let i = first[s]; i < first[s + 1]; i++) {
        refs[p] = quads[3 * i]; refs[p + 1] = quads[3 * i + 1]; refs[p + 2] = quads[3 * i + 2];
        weights[p] = 1; weights[p + 1] = 1; weights[p + 2] = -1;
        p += 3;
      }
    } else {
      for (let j = single.ptr[s]; j < single.ptr[s + 1]; j++) { refs[p] = single.refs[j]; weights[p] = single.weights[j]; p++; }
    }
  }
  return { ptr, refs, weights, den };
}

/** plan_for: the predictor a header names, over a patch's decoded view and coding slots. */
export function planFor(predictor, decoded, slotOfDecoded, firsts, nSlots) {
  const single = singlePlan(decoded.triples, slotOfDecoded, firsts, nSlots);
  if (predictor === 'parallelogram') return { ...single, adaptive: false };
  const plan = multiPlan(decoded.traversalFaces, slotOfDecoded, nSlots, single);
  plan.adaptive = predictor === 'weighted-parallelogram';
  return plan;
}

function floorDiv(a, b) {
  let q = Math.floor(a / b);
  const r = a - q * b;
  if (r < 0) q -= 1;
  else if (r >= b) q += 1;
  return q;
}

function isWeighted(plan, s) {
  const d = plan.den[s];
  const a = plan.ptr[s];
  if (d < 2 || d > MAX_WEIGHTED || plan.ptr[s + 1] - a !== 3 * d) return false;
  const w = plan.weights;
  for (let j = 0; j < d; j++) {
    if (w[a + 3 * j] !== 1 || w[a + 3 * j + 1] !== 1 || w[a + 3 * j + 2] !== -1) return false;
  }
  return true;
}

/** coefficients_from_residuals: Q (Float64Array, M x N row-major) in coding order. */
export function coefficientsFromResiduals(res, M, N, plan, what) {
  const q = new Float64Array(M * N);
  const pred = new Float64Array(N);
  const err = new Float64Array(MAX_WEIGHTED);
  const par = new Float64Array(MAX_WEIGHTED);
  const { ptr, refs, weights, den } = plan;
  for (let s = 0; s < M; s++) {
    const row = s * N;
    const weighted = plan.adaptive && isWeighted(plan, s);
    if (weighted) {
      const d = den[s];
      const a = ptr[s];
      err.fill(0, 0, d);
      for (let k = 0; k < N; k++) {
        let num = 0; let total = 0;
        for (let j = 0; j < d; j++) {
          const p = q[refs[a + 3 * j] * N + k] + q[refs[a + 3 * j + 1] * N + k] - q[refs[a + 3 * j + 2] * N + k];
          par[j] = p;
          const w = Math.floor(WEIGHT_ONE / (err[j] + ERR_FLOOR));
          num += w * p;
          total += w;
        }
        if (total === 0) {
          num = 0;
          for (let j = 0; j < d; j++) num += par[j];
          total = d;
        }
        const value = res[row + k] + floorDiv(num + Math.floor(total / 2), total);
        if (!(Math.abs(value) <= LIMIT)) throw new CorruptArchiveError(`${what}: a coefficient beyond 2^32 (this decoder's bound)`);
        q[row + k] = value;
        for (let j = 0; j < d; j++) {
          const diff = par[j] - value;
          const sq = diff >= -1024 && diff <= 1024 ? diff * diff : ERR_CAP;
          const e = err[j] + sq;
          err[j] = e < ERR_CAP ? e : ERR_CAP;
        }
      }
      continue;
    }
    pred.fill(0);
    for (let j = ptr[s]; j < ptr[s + 1]; j++) {
      const r = refs[j] * N;
      const w = weights[j];
      for (let k = 0; k < N; k++) pred[k] += w * q[r + k];
    }
    const dd = den[s];
    if (dd !== 1) {
      const half = Math.floor(dd / 2);
      for (let k = 0; k < N; k++) pred[k] = floorDiv(pred[k] + half, dd);
    }
    for (let k = 0; k < N; k++) {
      const value = res[row + k] + pred[k];
      if (!(Math.abs(value) <= LIMIT)) throw new CorruptArchiveError(`${what}: a coefficient beyond 2^32 (this decoder's bound)`);
      q[row + k] = value;
    }
  }
  return q;
}
