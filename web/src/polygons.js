// The polygon stream (docs/format/polygons.md; coddyac_batch/connectivity/polygon_stream.py and
// _polygon_kernels.py, decoding side): the restored triangles glued back into the input's polygons.
import { CorruptArchiveError } from './errors.js';
import { decodeInts, decodeSymbols, INTS_PER_BYTE } from './entropy.js';
import { getVarint } from './varint.js';

const FIELDS = ['n_polygons', 'n_joins_predicted', 'n_joins', 'n_starts_predicted', 'n_starts', 'sizes_order',
  'joins_predicted_order', 'joins_order', 'starts_predicted_order', 'starts_order', 'sizes_bytes',
  'joins_predicted_bytes', 'joins_bytes', 'starts_predicted_bytes', 'starts_bytes', 'size_ints_bytes', 'explicit_bytes'];
const SYMBOL_STREAMS = [['sizes', 16, 2], ['joins_predicted', 2, 6], ['joins', 2, 6], ['starts_predicted', 16, 2], ['starts', 16, 2]];
const SIZE_EXPLICIT = 0;
const SIZE_ESCAPE = 15;
const SIZE_SMALLEST_ESCAPED = 17;
const RANK_ESCAPE = 15;
const PREDICTED_SIZE = 4;
const MESSAGES = {
  1: 'more polygons than triangles',
  2: 'a sub-stream ends before the polygons do',
  3: 'a polygon has more corners than the triangles left can hold',
  4: "a polygon's triangles cannot be reached from its first one",
  5: "a polygon's boundary is not one simple cycle",
  6: 'a start rank beyond the polygon\'s corners',
  7: 'an explicit polygon names a taken or missing triangle, or a vertex out of range',
  8: 'triangles left in no polygon',
};

/**
 * edge_mates: for triangle-edge 3t + i (faces[t, i] -> faces[t, i + 1]) the triangle-edge running
 * the other way, where both directed edges occur exactly once among the triangles with three
 * distinct corners; else -1. Edges are bucketed by their tail (a counting sort), each bucket
 * sorted by head, so that memory stays a few typed arrays of 3T.
 */
export function edgeMates(faces, nVertices) {
  const t = faces.length / 3;
  const n = 3 * t;
  const mates = new Int32Array(n).fill(-1);
  const start = new Int32Array(nVertices + 1);
  const head = (e) => faces[3 * ((e / 3) | 0) + (((e % 3) + 1) % 3)];
  const proper = (f) => faces[3 * f] !== faces[3 * f + 1] && faces[3 * f + 1] !== faces[3 * f + 2] && faces[3 * f] !== faces[3 * f + 2];
  for (let f = 0; f < t; f++) if (proper(f)) for (let i = 0; i < 3; i++) start[faces[3 * f + i] + 1]++;
  for (let v = 0; v < nVertices; v++) start[v + 1] += start[v];
  const fill = start.slice(0, nVertices);
  const bucket = new Int32Array(start[nVertices]);
  const heads = new Int32Array(start[nVertices]);
  for (let f = 0; f < t; f++) if (proper(f)) for (let i = 0; i < 3; i++) bucket[fill[faces[3 * f + i]]++] = 3 * f + i;
  for (let v = 0; v < nVertices; v++) {
    const lo = start[v]; const hi = start[v + 1];
    // Insertion sort by head (a vertex's star is short); ties keep edge order.
    for (let j = lo + 1; j < hi; j++) {
      const e = bucket[j]; const h = head(e);
      let k = j - 1;
      while (k >= lo && head(bucket[k]) > h) { bucket[k + 1] = bucket[k]; k--; }
      bucket[k + 1] = e;
    }
    for (let j = lo; j < hi; j++) heads[j] = head(bucket[j]);
  }
  // The one edge u -> w, or -1 where there is none or several.
  const single = (u, w) => {
    let lo = start[u]; let hi = start[u + 1];
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (heads[mid] < w) lo = mid + 1; else hi = mid;
    }
    if (lo >= start[u + 1] || heads[lo] !== w) return -1;
    if (lo + 1 < start[u + 1] && heads[lo + 1] === w) return -1;
    return bucket[lo];
  };
  for (let u = 0; u < nVertices; u++) {
    for (let j = start[u]; j < start[u + 1]; j++) {
      const w = heads[j];
      if ((j > start[u] && heads[j - 1] === w) || (j + 1 < start[u + 1] && heads[j + 1] === w)) continue;
      const other = single(w, u);
      if (other >= 0) mates[bucket[j]] = other;
    }
  }
  return mates;
}

function header(buf, what) {
  if (buf.length < 5 || buf[0] !== 0x43 || buf[1] !== 0x42 || buf[2] !== 0x70 || buf[3] !== 0x67) {
    throw new CorruptArchiveError(`${what}: bad magic (not a polygon stream)`);
  }
  if (buf[4] !== 1) throw new CorruptArchiveError(`${what}: unsupported version ${buf[4]} (this reader: 1)`);
  const v = {};
  let pos = 5;
  for (const name of FIELDS) [v[name], pos] = getVarint(buf, pos, what);
  return [v, pos];
}

/** decode_polygons: {sizes (Uint32Array P), corners (Uint32Array)} over the restored faces. */
export function decodePolygons(buf, faces, nVertices, what = 'polygon stream') {
  const nFaces = faces.length / 3;
  const [v, pos0] = header(buf, what);
  const lengths = [...SYMBOL_STREAMS.map(([name]) => v[`${name}_bytes`]), v.size_ints_bytes, v.explicit_bytes];
  const total = pos0 + lengths.reduce((a, b) => a + b, 0);
  if (total !== buf.length) throw new CorruptArchiveError(`${what}: ${buf.length} bytes, its header announces ${total}`);
  const P = v.n_polygons;
  if (!(P >= 1 && P <= nFaces) || v.n_joins_predicted + v.n_joins > nFaces || v.n_starts_predicted + v.n_starts > P) {
    throw new CorruptArchiveError(`${what}: ${P} polygons with ${v.n_joins_predicted + v.n_joins} joins and ` +
      `${v.n_starts_predicted + v.n_starts} starts do not fit ${nFaces} triangles`);
  }
  const counts = { sizes: P, joins_predicted: v.n_joins_predicted, joins: v.n_joins, starts_predicted: v.n_starts_predicted, starts: v.n_starts };
  const parts = [];
  let at = pos0;
  for (const len of lengths) { parts.push(buf.subarray(at, at + len)); at += len; }
  const symbols = SYMBOL_STREAMS.map(([name, alphabet, highest], i) => {
    const order = v[`${name}_order`];
    if (order > highest) throw new CorruptArchiveError(`${what}: sub-stream '${name}' has context order ${order}, at most ${highest}`);
    return decodeSymbols(parts[i], counts[name], alphabet, order);
  });
  const [sizesS, joinsP, joins, startsP, starts] = symbols;
  const escaped = [];
  for (let i = 0; i < P; i++) if (sizesS[i] === SIZE_EXPLICIT || sizesS[i] === SIZE_ESCAPE) escaped.push(sizesS[i]);
  const sizeCtx = Int32Array.from(escaped, (s) => (s === SIZE_ESCAPE ? 1 : 0));
  const sizeInts = decodeInts(parts[5], sizeCtx, 2);
  for (let i = 0; i < sizeInts.length; i++) {
    if (sizeInts[i] < 0 || sizeInts[i] > nFaces) throw new CorruptArchiveError(`${what}: a polygon size out of range`);
  }
  const explicitN = [];
  for (let i = 0; i < escaped.length; i++) if (escaped[i] === SIZE_EXPLICIT) explicitN.push(sizeInts[i] + 3);
  if (explicitN.reduce((a, b) => a + b, 0) - 2 * explicitN.length > nFaces) {
    throw new CorruptArchiveError(`${what}: explicit polygons of more corners than the triangles hold`);
  }
  let nLong = 0;
  for (const s of startsP) if (s === RANK_ESCAPE) nLong++;
  for (const s of starts) if (s === RANK_ESCAPE) nLong++;
  const nExplicitCtx = explicitN.reduce((a, n) => a + 2 * n - 3, 0) + nLong;
  if (nExplicitCtx > INTS_PER_BYTE * parts[6].length && nExplicitCtx) {
    throw new CorruptArchiveError(`int stream: ${parts[6].length} bytes cannot hold ${nExplicitCtx} values (stream truncated or count wrong)`);
  }
  const explicitCtx = new Int32Array(nExplicitCtx);
  let c = 0;
  for (const n of explicitN) {
    for (let k = 0; k < n - 3; k++) explicitCtx[c++] = 0;
    for (let k = 0; k < n; k++) explicitCtx[c++] = 1;
  }
  explicitCtx.fill(2, c);
  const explicit = decodeInts(parts[6], explicitCtx, 3);
  const nExplicitValues = explicit.length - nLong;
  let largest = 3;
  for (let i = 0, e = 0; i < P; i++) {
    const s = sizesS[i];
    if (s === SIZE_EXPLICIT || s === SIZE_ESCAPE) {
      if (e < sizeInts.length) largest = Math.max(largest, sizeInts[e] + (s === SIZE_EXPLICIT ? 3 : SIZE_SMALLEST_ESCAPED));
      e++;
    } else largest = Math.max(largest, s + 2);
  }
  const streams = [sizesS, sizeInts, joinsP, joins, startsP, starts, explicit.subarray(0, nExplicitValues), explicit.subarray(nExplicitValues)];
  const read = new Int32Array(8);
  const outSizes = new Uint32Array(P);
  const outCorners = new Uint32Array(nFaces + 2 * P);
  const mates = edgeMates(faces, nVertices);
  const [status, bad, cornersUsed] = walk(faces, mates, nVertices, P, largest, streams, read, outSizes, outCorners);
  if (status !== 0) throw new CorruptArchiveError(`${what}: ${MESSAGES[status] || `status ${status}`} (polygon ${bad})`);
  let left = 0;
  for (let i = 0; i < 8; i++) left += streams[i].length - read[i];
  if (left) throw new CorruptArchiveError(`${what}: ${left} values left over after the last polygon`);
  return { sizes: outSizes, corners: outCorners.subarray(0, cornersUsed) };
}

const S_SIZES = 0; const S_SIZE_INTS = 1; const S_JOINS_PREDICTED = 2; const S_JOINS = 3;
const S_STARTS_PREDICTED = 4; const S_STARTS = 5; const S_EXPLICIT = 6; const S_LONG = 7;

function walk(faces, mates, nVertices, nPolygons, largest, streams, pos, outSizes, outCorners) {
  const nFaces = faces.length / 3;
  const assigned = new Int32Array(nFaces).fill(-1);
  const edgePosition = new Int32Array(3 * nFaces).fill(-1);
  const polygonSize = new Int32Array(Math.max(nPolygons, 1));
  const joined = new Uint8Array(3 * nFaces);
  const tailEdge = new Int32Array(nVertices).fill(-1);
  const hubCount = new Int32Array(nVertices);
  const queue = new Int32Array(3 * largest);
  const members = new Int32Array(largest);
  const cycle = new Int32Array(largest);
  const cycleEdges = new Int32Array(largest);
  const hub = new Uint8Array(largest);
  const ranked = new Int32Array(largest);
  const read = (slot) => {
    const s = streams[slot];
    if (pos[slot] >= s.length) return null;
    return s[pos[slot]++];
  };
  const headOf = (e) => { const t = (e / 3) | 0; return faces[3 * t + ((e - 3 * t + 1) % 3)]; };
  const candidate = (e) => { const m = mates[e]; return m >= 0 && assigned[(m / 3) | 0] < 0; };
  const neighbourPosition = (e, p) => {
    const m = mates[e];
    if (m < 0) return -1;
    const q = assigned[(m / 3) | 0];
    if (q < 0 || q === p || polygonSize[q] !== PREDICTED_SIZE) return -1;
    return edgePosition[m];
  };

  // Returns [status, count, first corner index].
  function implicit(p, t0, n) {
    assigned[t0] = p;
    members[0] = t0;
    let count = 1;
    let predicted = -1; let source = -1;
    if (n === PREDICTED_SIZE) {
      for (let i = 0; i < 3; i++) {
        const k = neighbourPosition(3 * t0 + i, p);
        if (k >= 0) {
          const j = (k + 2) % 4;
          predicted = 3 * t0 + (j % 2 === 0 ? (i + 2) % 3 : (i + 1) % 3);
          source = 3 * t0 + i;
          break;
        }
      }
    }
    let head = 0; let tail = 0;
    if (predicted >= 0 && candidate(predicted)) queue[tail++] = predicted;
    for (let i = 0; i < 3; i++) {
      const e = 3 * t0 + i;
      if (e !== predicted && candidate(e)) queue[tail++] = e;
    }
    let needed = n - 3;
    while (needed > 0) {
      if (head === tail) return [4, count, 0];
      const e = queue[head++];
      const m = mates[e];
      const tm = (m / 3) | 0;
      if (assigned[tm] >= 0) continue;
      let join;
      if (head < tail) {
        const symbol = read(e === predicted ? S_JOINS_PREDICTED : S_JOINS);
        if (symbol === null) return [2, count, 0];
        join = symbol === 1;
      } else join = true;
      if (join) {
        assigned[tm] = p;
        members[count++] = tm;
        needed--;
        joined[e] = 1;
        joined[m] = 1;
        const entry = m - 3 * tm;
        for (let step = 1; step <= 2; step++) {
          const e2 = 3 * tm + ((entry + step) % 3);
          if (candidate(e2)) queue[tail++] = e2;
        }
      }
    }
    // The boundary as one cycle from faces[t0, 0].
    let status = 0;
    for (let k = 0; k < count; k++) {
      const t = members[k];
      for (let i = 0; i < 3; i++) {
        hubCount[faces[3 * t + i]]++;
        const e = 3 * t + i;
        if (!joined[e]) {
          const u = faces[3 * t + i];
          if (tailEdge[u] >= 0) status = 5;
          else tailEdge[u] = e;
        }
      }
    }
    if (status === 0) {
      const start = faces[3 * t0];
      let vtx = start;
      for (let c = 0; c < n; c++) {
        const e = tailEdge[vtx];
        if (e < 0 || (c > 0 && vtx === start)) { status = 5; break; }
        cycle[c] = vtx;
        cycleEdges[c] = e;
        vtx = headOf(e);
      }
      if (status === 0 && vtx !== start) status = 5;
    }
    if (status === 0) {
      let most = 0;
      for (let c = 0; c < n; c++) most = Math.max(most, hubCount[cycle[c]]);
      for (let c = 0; c < n; c++) hub[c] = hubCount[cycle[c]] === most ? 1 : 0;
    }
    for (let k = 0; k < count; k++) {
      const t = members[k];
      for (let i = 0; i < 3; i++) { hubCount[faces[3 * t + i]] = 0; tailEdge[faces[3 * t + i]] = -1; }
    }
    if (status !== 0) return [status, count, 0];
    let predictedStart = -1;
    if (n === PREDICTED_SIZE) {
      for (let c = 0; c < n; c++) {
        const e = cycleEdges[c];
        if (source >= 0 && e !== source) continue;
        const k = neighbourPosition(e, p);
        if (k >= 0) { predictedStart = (((c - (k + 2) % 4) % 4) + 4) % 4; break; }
      }
    }
    const reference = Math.max(predictedStart, 0);
    let r = 0;
    for (const want of [1, 0]) {
      for (let k = 0; k < n; k++) {
        const c = (reference + k) % n;
        if (hub[c] === want) ranked[r++] = c;
      }
    }
    let rank = read(predictedStart >= 0 ? S_STARTS_PREDICTED : S_STARTS);
    if (rank === null) return [2, count, 0];
    if (rank === RANK_ESCAPE) {
      const more = read(S_LONG);
      if (more === null) return [2, count, 0];
      if (more < 0) return [6, count, 0];
      rank += more;
    }
    if (rank >= n) return [6, count, 0];
    return [0, count, ranked[rank]];
  }

  let free = nFaces;
  let firstFree = 0;
  let cornerAt = 0;
  let previousCorner = 0;
  for (let p = 0; p < nPolygons; p++) {
    while (firstFree < nFaces && assigned[firstFree] >= 0) firstFree++;
    if (firstFree === nFaces) return [1, p, 0];
    const t0 = firstFree;
    const symbol = read(S_SIZES);
    if (symbol === null) return [2, p, 0];
    const explicitPolygon = symbol === SIZE_EXPLICIT;
    let n = symbol + 2;
    if (explicitPolygon || symbol === SIZE_ESCAPE) {
      const more = read(S_SIZE_INTS);
      if (more === null) return [2, p, 0];
      if (more < 0) return [3, p, 0];
      n = more + (explicitPolygon ? 3 : SIZE_SMALLEST_ESCAPED);
    }
    if (n - 2 > free || n > largest) return [3, p, 0];
    if (!explicitPolygon) {
      const [status, , first] = implicit(p, t0, n);
      if (status !== 0) return [status, p, 0];
      for (let k = 0; k < n; k++) {
        edgePosition[cycleEdges[(first + k) % n]] = k;
        outCorners[cornerAt + k] = cycle[(first + k) % n];
      }
    } else {
      assigned[t0] = p;
      let t = t0;
      for (let k = 0; k < n - 3; k++) {
        const gap = read(S_EXPLICIT);
        if (gap === null) return [2, p, 0];
        if (gap < 0 || gap >= nFaces) return [7, p, 0];
        t += gap + 1;
        if (t >= nFaces || assigned[t] >= 0) return [7, p, 0];
        assigned[t] = p;
      }
      for (let k = 0; k < n; k++) {
        const delta = read(S_EXPLICIT);
        if (delta === null) return [2, p, 0];
        const corner = previousCorner + delta;
        if (corner < 0 || corner >= nVertices) return [7, p, 0];
        outCorners[cornerAt + k] = corner;
        previousCorner = corner;
      }
    }
    polygonSize[p] = explicitPolygon ? 0 : n;
    outSizes[p] = n;
    cornerAt += n;
    free -= n - 2;
  }
  if (free !== 0) return [8, nPolygons, 0];
  return [0, nPolygons, cornerAt];
}
