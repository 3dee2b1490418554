// An archive opened for its frames: the header, the mesh (connectivity, vertex order,
// polygons) and the temporal segments' coefficients and bases, each segment read and decoded
// when a frame of it is first asked for (docs/FORMAT.md section 7).
import { decodeColumns } from './basis.js';
import { decodeConnectivity, decodeVertexOrder, restoreFaces } from './connectivity.js';
import { CorruptArchiveError, FormatError, IncompleteArchiveError, within } from './errors.js';
import { decodeResidualMatrix, INTS_PER_BYTE } from './entropy.js';
import { expectedStreams, LAYOUTS, readHeader, segmentHeader } from './header.js';
import { member, plain } from './json.js';
import { meshPatches, partition } from './partition.js';
import { decodePolygons } from './polygons.js';
import { codingSlots, coefficientsFromResiduals, planFor } from './predict.js';
import { storeFor } from './store.js';
import { InternalError, traverse } from './traverse.js';
import { getVarint } from './varint.js';
import { readMetadata, ZarrArray } from './zarr.js';

/** Segments whose coefficients are kept decoded by default (a frame needs at most two). */
const KEEP_SEGMENTS = 3;
/** Frames rebuilt together, a vertex's coefficients read once for all of them. */
const FRAME_BLOCK = 8;

function patchLengths(index, nPatches, where) {
  const lengths = [];
  let pos = 0;
  for (let p = 0; p < nPatches; p++) {
    let length;
    [length, pos] = getVarint(index, pos, `${where}: stream 'patch_index'`);
    lengths.push(length);
  }
  if (pos !== index.length) throw new CorruptArchiveError(`${where}: stream 'patch_index' does not match the patches`);
  return lengths;
}

/** One patch's coding order and predictor (coddyac_batch/patches/coding.py patch_coding). */
function patchCoding(faces, owned, predictor, what) {
  const nCorners = faces.length;
  // Local ids: the increasing distinct global ids of the corners and the owned vertices.
  let lo = Infinity; let hi = -1;
  for (let i = 0; i < nCorners; i++) { if (faces[i] < lo) lo = faces[i]; if (faces[i] > hi) hi = faces[i]; }
  for (let i = 0; i < owned.length; i++) { if (owned[i] < lo) lo = owned[i]; if (owned[i] > hi) hi = owned[i]; }
  if (hi < 0) return { owned: new Int32Array(0), nGhosts: 0, plan: null };
  const table = new Int32Array(hi - lo + 1);
  for (let i = 0; i < nCorners; i++) table[faces[i] - lo] = 1;
  for (let i = 0; i < owned.length; i++) table[owned[i] - lo] = 1;
  let n = 0;
  for (let i = 0; i < table.length; i++) if (table[i]) table[i] = ++n;
  const local = new Int32Array(nCorners);
  for (let i = 0; i < nCorners; i++) local[i] = table[faces[i] - lo] - 1;
  let traversal;
  try {
    traversal = traverse(local, n);
  } catch (err) {
    if (err instanceof InternalError) throw new CorruptArchiveError(`${what}: the patch's traversal failed (${err.message})`);
    throw err;
  }
  const { decoded, d2o } = traversal;
  const ownedIndex = new Int32Array(n).fill(-1);
  for (let i = 0; i < owned.length; i++) ownedIndex[table[owned[i] - lo] - 1] = i;
  const ownedOfDecoded = new Int32Array(d2o.length);
  for (let d = 0; d < d2o.length; d++) ownedOfDecoded[d] = d2o[d] >= 0 ? ownedIndex[d2o[d]] : -1;
  const [slotOfDecoded, originalOfSlot, firsts] = codingSlots(ownedOfDecoded, owned.length, what);
  const plan = planFor(predictor, decoded, slotOfDecoded, firsts, owned.length);
  const ownedInSlotOrder = new Int32Array(owned.length);
  for (let s = 0; s < owned.length; s++) ownedInSlotOrder[s] = owned[originalOfSlot[s]];
  return { owned: ownedInSlotOrder, nGhosts: n - owned.length, plan };
}

/** decode_patch of a version-7 blob: {owned (slot order), q (Float64Array n x N)}. */
function decodePatch(blob, faces, owned, nBasis, predictor, what) {
  let pos = 0;
  let nOwned; let nGhosts; let nRes;
  [nOwned, pos] = getVarint(blob, pos, what);
  [nGhosts, pos] = getVarint(blob, pos, what);
  [nRes, pos] = getVarint(blob, pos, what);
  if (pos + nRes !== blob.length) throw new CorruptArchiveError(`${what}: stream lengths do not add up to the patch's ${blob.length} bytes`);
  const coding = patchCoding(faces, owned, predictor, what);
  if (nOwned !== coding.owned.length || nGhosts !== coding.nGhosts) {
    throw new CorruptArchiveError(`${what}: the patch header names ${nOwned} owned and ${nGhosts} ghost vertices, ` +
      `the partition of the mesh ${coding.owned.length} and ${coding.nGhosts}`);
  }
  const res = within(what, () => decodeResidualMatrix(blob.subarray(pos), nOwned, nBasis));
  const q = nOwned ? coefficientsFromResiduals(res, nOwned, nBasis, coding.plan, what) : new Float64Array(0);
  return { owned: coding.owned, q };
}

class Segment {
  constructor(k, first, header, basisName, meanName, firstPatch) {
    this.k = k;
    this.first = first;
    this.frames = header.frames;
    this.stop = first + header.frames;
    this.header = header;
    this.basisName = basisName;
    this.meanName = meanName;
    this.firstPatch = firstPatch;
  }
}

export class Archive {
  /** Use openArchive(). */
  constructor(store, where, header, version, description, options = {}) {
    this.store = store;
    this.where = where;
    this.header = header;
    this.version = version;
    this.description = description;
    this.vertexCount = header.vertices;
    this.frameCount = header.frames;
    this.triangleCount = header.triangles;
    // 'traversal' (versions 12 to 15, --any-order): the vertices are numbered as the decoder
    // restores them, not as the input did; 'input' otherwise.
    this.vertexOrder = header.vertex_order || 'input';
    const fps = description && description.fps;
    this.fps = typeof fps === 'number' && Number.isFinite(fps) ? fps : null;
    this.faces = null;
    this.polygons = null;
    this._decoded = new Map();
    this.keepSegments = Math.max(2, options.keepSegments || KEEP_SEGMENTS);
    this._partitions = new Map();
  }

  async _open() {
    const h = this.header;
    const where = this.where;
    const streamsArray = await ZarrArray.open(this.store, 'streams', where);
    if (streamsArray.dtype !== 'uint8' || streamsArray.shape.length !== 1) throw new FormatError(`${where}: array 'streams' must be 1-D uint8`);
    const blob = await streamsArray.whole();
    const expected = expectedStreams(h, this.version);
    const listed = Object.keys(h.streams).sort();
    if (listed.join(',') !== [...expected].sort().join(',')) {
      throw new FormatError(`${where}: header field 'streams' lists ${listed.join(', ')}, expected ${[...expected].sort().join(', ')}`);
    }
    this.streams = {};
    for (const name of expected) {
      const span = h.streams[name];
      if (!(Array.isArray(span) && span.length === 2 && span.every((v) => Number.isInteger(v) && v >= 0) && span[0] + span[1] <= blob.length)) {
        throw new FormatError(`${where}: header field 'streams.${name}' does not fit the streams array`);
      }
      this.streams[name] = blob.subarray(span[0], span[0] + span[1]);
    }
    const frames = h.frames;
    if (h.basis_codec !== 'quantized') {
      const basis = await ZarrArray.open(this.store, 'basis', where);
      if (basis.shape.length !== 2 || basis.shape[0] !== 3 * frames || basis.shape[1] !== h.basis_size || basis.dtype !== h.basis_codec) {
        throw new FormatError(`${where}: array 'basis' has shape (${basis.shape}) ${basis.dtype}, expected (${3 * frames}, ${h.basis_size}) ${h.basis_codec}`);
      }
      this._basisArray = Float64Array.from(await basis.whole());
      if (h.mean) {
        const mean = await ZarrArray.open(this.store, 'mean', where);
        if (mean.shape.length !== 1 || mean.shape[0] !== 3 * frames || mean.dtype !== 'float32') {
          throw new FormatError(`${where}: array 'mean' has shape (${mean.shape}) ${mean.dtype}, expected (${3 * frames},) float32`);
        }
        this._meanArray = Float64Array.from(await mean.whole());
      }
    }
    this.patchLengths = patchLengths(this.streams.patch_index, h.patches, where);
    this.patchesArray = await ZarrArray.open(this.store, 'patches', where);
    const pa = this.patchesArray;
    const longest = this.patchLengths.reduce((a, x) => (x > a ? x : a), 0);
    if (pa.dtype !== 'uint8' || pa.shape.length !== 2 || pa.shape[0] !== h.patches || pa.chunks[0] !== 1 || longest > pa.shape[1] || !pa.zstd) {
      throw new FormatError(`${where}: array 'patches' has shape (${pa.shape}) ${pa.dtype} and chunks (${pa.chunks}), ` +
        `which do not hold ${h.patches} patches of up to ${longest} bytes`);
    }
    // The mesh: connectivity, vertex order, restored faces (docs/FORMAT.md section 7 step 3).
    const decoded = within(`${where}: stream 'connectivity'`, () => decodeConnectivity(this.streams.connectivity, this.version));
    const order = within(`${where}: stream 'order'`, () => decodeVertexOrder(this.streams.order, decoded, h.vertices));
    const faces = within(where, () => restoreFaces(decoded, order));
    if (faces.length / 3 !== h.triangles) {
      throw new CorruptArchiveError(`${where}: the connectivity gives ${faces.length / 3} triangles, header says ${h.triangles}`);
    }
    this._restored = faces;
    this.faces = Uint32Array.from(faces);
    if (LAYOUTS[this.version].polygons) {
      const what = `${where}: stream 'polygons'`;
      const polygons = within(what, () => decodePolygons(this.streams.polygons, faces, h.vertices, what));
      if (polygons.sizes.length !== h.polygons) {
        throw new CorruptArchiveError(`${where}: stream 'polygons' holds ${polygons.sizes.length} polygons, the header says ${h.polygons}`);
      }
      this.polygons = polygons;
    }
    // The temporal segments, each as the version-7 archive of its frames.
    this.segments = [];
    if (h.segments) {
      let firstPatch = 0;
      h.segments.forEach((e, k) => {
        const view = segmentHeader(h, k);
        this.segments.push(new Segment(k, e.first, view, `basis.${k}`, h.mean ? `mean.${k}` : null, firstPatch));
        firstPatch += e.patches;
      });
    } else {
      this.segments.push(new Segment(0, 0, h, 'basis', h.mean ? 'mean' : null, 0));
    }
    return this;
  }

  _partition(chunkVertices, nPatches) {
    if (!this._partitions.has(chunkVertices)) {
      const parts = partition(this.header.vertices, this._restored, chunkVertices);
      this._partitions.set(chunkVertices, [parts.nPatches, meshPatches(parts, this._restored)]);
    }
    const [count, pieces] = this._partitions.get(chunkVertices);
    if (count !== nPatches) {
      throw new CorruptArchiveError(`${this.where}: the mesh cuts into ${count} patches of at most ${chunkVertices} vertices, the header says ${nPatches}`);
    }
    return pieces;
  }

  async _readPatch(row) {
    const length = this.patchLengths[row];
    const width = this.patchesArray.chunks[1];
    const n = Math.ceil(length / width);
    const chunks = [];
    // One chunk after the other, and the blob allocated once they are all there: a patch index
    // naming more bytes than exist fails on a missing chunk, not on the allocation.
    for (let j = 0; j < n; j++) {
      chunks.push(await this.patchesArray.chunk([row, j], `${this.where}: patch ${row} (array 'patches' chunk ${row}/${j})`));
    }
    if (n === 1) return chunks[0].subarray(0, length);
    const out = new Uint8Array(length);
    chunks.forEach((c, j) => out.set(c.subarray(0, Math.min(width, length - j * width)), j * width));
    return out;
  }

  /** The decoded state of segment k (its coefficients by cell and its bases), cached. */
  _segment(k) {
    if (!this._decoded.has(k)) {
      const promise = this._decodeSegment(k);
      this._decoded.set(k, promise);
      promise.catch(() => this._decoded.delete(k));
      while (this._decoded.size > this.keepSegments) this._decoded.delete(this._decoded.keys().next().value);
    } else {
      const p = this._decoded.get(k);
      this._decoded.delete(k);
      this._decoded.set(k, p);
    }
    return this._decoded.get(k);
  }

  async _decodeSegment(k) {
    const seg = this.segments[k];
    const sh = seg.header;
    const where = this.segments.length > 1 ? `${this.where}: segment ${k}` : this.where;
    const V = this.header.vertices;
    const cells = sh.cells;
    const lengths = this.patchLengths.slice(seg.firstPatch, seg.firstPatch + sh.patches);
    const stored = lengths.reduce((a, b) => a + b, 0);
    const fewest = cells.reduce((a, c) => (c[1] < a ? c[1] : a), Infinity);
    if (V * fewest > INTS_PER_BYTE * stored) {
      throw new CorruptArchiveError(`${where}: the header's ${V} vertices of at least ${fewest} coefficients do not fit in ${stored} bytes of patches`);
    }
    const blobs = await Promise.all(lengths.map((_, p) => this._readPatch(seg.firstPatch + p)));
    const pieces = this._partition(sh.chunk_vertices, sh.patches);
    const rows = 3 * sh.frames;
    // Bases first (their streams are checked against the frame count before coefficients are held).
    const bases = this._bases(seg, rows, where);
    // Every vertex's cell and its row among its patch's coefficients (slot order).
    const cellOf = new Int32Array(V).fill(-1);
    const patchOf = new Int32Array(V);
    const slotOf = new Int32Array(V);
    const decodedQ = [];
    const counts = new Int32Array(cells.length);
    let p = 0;
    cells.forEach(([count, n], c) => {
      for (let i = 0; i < count; i++, p++) {
        const what = `${where}: patch ${p}`;
        const patch = decodePatch(blobs[p], pieces[p].faces, pieces[p].owned, n, sh.predictor, what);
        const owned = patch.owned;
        for (let j = 0; j < owned.length; j++) {
          const v = owned[j];
          if (cellOf[v] >= 0) throw new CorruptArchiveError(`${where}: vertex ${v} is owned by 2 patches, not one`);
          cellOf[v] = c;
          patchOf[v] = p;
          slotOf[v] = j;
        }
        counts[c] += owned.length;
        decodedQ.push(patch.q);
      }
    });
    // Each cell's vertices in increasing id (the output is then written in order), each with its
    // coefficients times the cell's step (the float64 values Python multiplies by).
    const state = cells.map(([, n], c) => ({
      ids: new Int32Array(counts[c]), coef: new Float64Array(counts[c] * n), n, basis: bases[c].basis, mean: bases[c].mean,
    }));
    const fill = new Int32Array(cells.length);
    for (let v = 0; v < V; v++) {
      const c = cellOf[v];
      if (c < 0) throw new CorruptArchiveError(`${where}: vertex ${v} is owned by 0 patches, not one`);
      const cell = state[c];
      const n = cell.n;
      const step = cells[c][2];
      const at = fill[c]++;
      cell.ids[at] = v;
      const q = decodedQ[patchOf[v]];
      const from = slotOf[v] * n;
      const to = at * n;
      for (let k = 0; k < n; k++) cell.coef[to + k] = q[from + k] * step;
    }
    return { first: seg.first, frames: sh.frames, cells: state };
  }

  /** Every cell's basis (row-major (3F, N_k) Float64Array) and mean (3F) of a segment. */
  _bases(seg, rows, where) {
    const sh = seg.header;
    const sizes = sh.cells.map((c) => c[1]);
    if (sh.basis_codec !== 'quantized') {
      return [{ basis: this._basisArray, mean: this._meanArray || new Float64Array(rows) }];
    }
    const ranks = sizes.flatMap((n) => Array.from({ length: n }, (_, j) => j));
    const total = ranks.length;
    const columns = within(where, () => decodeColumns(this.streams[seg.basisName], rows, total, 'basis', ranks));
    let means = null;
    if (sh.mean) means = within(where, () => decodeColumns(this.streams[seg.meanName], rows, sizes.length, 'mean', sizes.map(() => 0)));
    const out = [];
    let j0 = 0;
    sizes.forEach((n, c) => {
      const basis = new Float64Array(rows * n);
      for (let j = 0; j < n; j++) {
        const col = (j0 + j) * rows;
        for (let r = 0; r < rows; r++) basis[r * n + j] = columns[col + r];
      }
      j0 += n;
      out.push({ basis, mean: means ? means.slice(c * rows, (c + 1) * rows) : new Float64Array(rows) });
    });
    return out;
  }

  /**
   * Frames a..b-1 of one segment (its own frame numbers) into out (Float32Array), frame a at
   * offset: each coordinate the float64 sum over k of basis[3f + c, k] * coefficient[k], in
   * k order, plus the mean, rounded once to float32. Frames go in blocks, each vertex's
   * coefficients read once a block (the coefficients of a large mesh do not fit in a cache).
   */
  static rebuild(state, a, b, out, offset, stride) {
    for (const cell of state.cells) {
      const { ids, coef, n, basis, mean } = cell;
      const count = ids.length;
      for (let f0 = a; f0 < b; f0 += FRAME_BLOCK) {
        const f1 = Math.min(b, f0 + FRAME_BLOCK);
        let i = 0;
        // Two vertices at a time: six independent sums, each basis value loaded once for both.
        for (; i + 1 < count; i += 2) {
          const c = i * n;
          const d = c + n;
          const vi = offset + 3 * ids[i] - a * stride;
          const vj = offset + 3 * ids[i + 1] - a * stride;
          for (let f = f0; f < f1; f++) {
            const r0 = 3 * f * n; const r1 = r0 + n; const r2 = r1 + n;
            let x = 0; let y = 0; let z = 0; let x2 = 0; let y2 = 0; let z2 = 0;
            for (let k = 0; k < n; k++) {
              const w = coef[c + k];
              const w2 = coef[d + k];
              const b0 = basis[r0 + k]; const b1 = basis[r1 + k]; const b2 = basis[r2 + k];
              x += b0 * w; y += b1 * w; z += b2 * w;
              x2 += b0 * w2; y2 += b1 * w2; z2 += b2 * w2;
            }
            const m0 = mean[3 * f]; const m1 = mean[3 * f + 1]; const m2 = mean[3 * f + 2];
            const v = vi + f * stride;
            out[v] = x + m0; out[v + 1] = y + m1; out[v + 2] = z + m2;
            const u = vj + f * stride;
            out[u] = x2 + m0; out[u + 1] = y2 + m1; out[u + 2] = z2 + m2;
          }
        }
        for (; i < count; i++) {
          const c = i * n;
          const vi = offset + 3 * ids[i] - a * stride;
          for (let f = f0; f < f1; f++) {
            const r0 = 3 * f * n; const r1 = r0 + n; const r2 = r1 + n;
            let x = 0; let y = 0; let z = 0;
            for (let k = 0; k < n; k++) {
              const w = coef[c + k];
              x += basis[r0 + k] * w;
              y += basis[r1 + k] * w;
              z += basis[r2 + k] * w;
            }
            const v = vi + f * stride;
            out[v] = x + mean[3 * f];
            out[v + 1] = y + mean[3 * f + 1];
            out[v + 2] = z + mean[3 * f + 2];
          }
        }
      }
    }
  }

  /** Frames a..b-1 (0 <= a < b <= frameCount) as one Float32Array of (b - a) * 3 * vertexCount values. */
  async frames(a, b) {
    if (!(Number.isInteger(a) && Number.isInteger(b) && a >= 0 && a < b && b <= this.frameCount)) {
      throw new RangeError(`frames ${a}:${b} outside the archive's 0:${this.frameCount}`);
    }
    const stride = 3 * this.vertexCount;
    const segs = this.segments;
    const covering = segs.filter((s) => s.first < b && a < s.stop);
    // The segments first: decoding them checks the header's counts against the bytes before the
    // output those counts size is allocated.
    const states = await Promise.all(covering.map((s) => this._segment(s.k)));
    const out = new Float32Array((b - a) * stride);
    const stateOf = new Map(covering.map((s, i) => [s.k, states[i]]));
    const marks = [...new Set([a, b, ...segs.flatMap((s) => [s.first, s.stop]).filter((x) => a < x && x < b)])].sort((x, y) => x - y);
    for (let m = 0; m + 1 < marks.length; m++) {
      const lo = marks[m]; const hi = marks[m + 1];
      const holding = segs.filter((s) => s.first < hi && lo < s.stop);
      const s0 = holding[0];
      const st0 = stateOf.get(s0.k);
      Archive.rebuild(st0, lo - s0.first, hi - s0.first, out, (lo - a) * stride, stride);
      if (holding.length > 1) {
        const s1 = holding[1];
        const st1 = stateOf.get(s1.k);
        const other = new Float32Array((hi - lo) * stride);
        Archive.rebuild(st1, lo - s1.first, hi - s1.first, other, 0, stride);
        const shared = s0.stop - s1.first;
        for (let f = lo; f < hi; f++) {
          const w = (f - s1.first + 1) / (shared + 1);
          const u = 1 - w;
          const o = (f - a) * stride;
          const p = (f - lo) * stride;
          for (let i = 0; i < stride; i++) out[o + i] = u * out[o + i] + w * other[p + i];
        }
      }
    }
    return out;
  }

  /** Frame i as a Float32Array of 3 * vertexCount positions (x, y, z a vertex). */
  async frame(i) {
    if (!Number.isInteger(i) || i < 0 || i >= this.frameCount) throw new RangeError(`frame ${i} outside the archive's 0:${this.frameCount}`);
    return this.frames(i, i + 1);
  }

  /** Fetch and decode the segments holding frames a..b-1 ahead of time (resolves when done). */
  async prefetch(a, b = a + 1) {
    const covering = this.segments.filter((s) => s.first < b && a < s.stop);
    await Promise.all(covering.map((s) => this._segment(s.k)));
  }

  /** The segment index and frame range of every temporal segment. */
  get segmentRanges() {
    return this.segments.map((s) => ({ first: s.first, stop: s.stop }));
  }
}

/**
 * Open an archive: `source` is a URL (http(s), fetched key by key), a file path or file: URL in
 * node, or a store object with `async get(key) -> Uint8Array | null`. Reads the header, the
 * connectivity, vertex order and polygons; segments are read when a frame of theirs is asked for.
 * Options: keepSegments, how many decoded segments are kept (default 3, at least 2).
 */
export async function openArchive(source, options = {}) {
  const store = await storeFor(source);
  const where = store.label || String(source);
  const meta = await readMetadata(store, '', where);
  if (meta === null) throw new IncompleteArchiveError(`${where}: no zarr.json (not an archive, or the archive is missing)`);
  const [header, version] = readHeader(where, meta);
  const attrs = member(meta, 'attributes');
  const desc = attrs && member(attrs, 'coddyac_source');
  const description = desc && desc.t === 'o' ? plain(desc) : null;
  const archive = new Archive(store, where, header, version, description, options);
  return archive._open();
}
