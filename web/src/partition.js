// The partition of the decoded mesh into patches (docs/FORMAT.md section 5, normative from
// version 5 on): recursive geodesic bisection of the vertex graph, faces to the lowest cell of
// their corners, vertices to their owners. A port of coddyac_batch/patches/_kernels.py.

function sortRange(a, lo, hi) {
  if (hi - lo > 32) {
    a.subarray(lo, hi).sort();
    return;
  }
  for (let i = lo + 1; i < hi; i++) {
    const x = a[i];
    let j = i - 1;
    while (j >= lo && a[j] > x) { a[j + 1] = a[j]; j--; }
    a[j + 1] = x;
  }
}

/** CSR vertex graph of the triangle edges, rows sorted, no repeats or self loops. */
function adjacency(faces, n) {
  const deg = new Int32Array(n + 1);
  const t = faces.length / 3;
  for (let f = 0; f < t; f++) {
    for (let k = 0; k < 3; k++) {
      const a = faces[3 * f + k]; const b = faces[3 * f + ((k + 1) % 3)];
      if (a !== b) { deg[a + 1]++; deg[b + 1]++; }
    }
  }
  for (let v = 0; v < n; v++) deg[v + 1] += deg[v];
  const indices = new Int32Array(deg[n]);
  const pos = deg.slice(0, n);
  for (let f = 0; f < t; f++) {
    for (let k = 0; k < 3; k++) {
      const a = faces[3 * f + k]; const b = faces[3 * f + ((k + 1) % 3)];
      if (a !== b) { indices[pos[a]++] = b; indices[pos[b]++] = a; }
    }
  }
  const indptr = new Int32Array(n + 1);
  let out = 0;
  for (let v = 0; v < n; v++) {
    const lo = deg[v]; const hi = deg[v + 1];
    indptr[v] = out;
    sortRange(indices, lo, hi);
    let last = -1;
    for (let i = lo; i < hi; i++) {
      const w = indices[i];
      if (w !== last) { indices[out++] = w; last = w; }
    }
  }
  indptr[n] = out;
  return [indptr, indices];
}

class Bisection {
  constructor(indptr, indices, n) {
    this.indptr = indptr;
    this.indices = indices;
    this.stamp = new Int32Array(n);
    this.distA = new Int32Array(n);
    this.distB = new Int32Array(n);
    this.queue = new Int32Array(n);
    this.comp = new Int32Array(n);
    this.keys = new Float64Array(n);
    this.n = n;
  }

  bfs(source, tag, dist, start) {
    const { indptr, indices, stamp, queue } = this;
    queue[start] = source;
    stamp[source] = tag + 1;
    dist[source] = 0;
    let head = start; let tail = start + 1;
    while (head < tail) {
      const v = queue[head++];
      const dv = dist[v] + 1;
      const end = indptr[v + 1];
      for (let i = indptr[v]; i < end; i++) {
        const w = indices[i];
        if (stamp[w] === tag) {
          stamp[w] = tag + 1;
          dist[w] = dv;
          queue[tail++] = w;
        }
      }
    }
    return tail - start;
  }

  static farthest(queue, lo, hi, dist) {
    let best = queue[lo];
    for (let i = lo + 1; i < hi; i++) {
      const v = queue[i];
      if (dist[v] > dist[best] || (dist[v] === dist[best] && v < best)) best = v;
    }
    return best;
  }

  geodesicOrder(perm, lo, hi, tag) {
    const { distA, distB, queue, keys } = this;
    const n = hi - lo;
    const a = Bisection.farthest(perm, lo, hi, distA);
    this.bfs(a, tag + 1, distA, lo);
    const b = Bisection.farthest(perm, lo, hi, distA);
    this.bfs(b, tag + 2, distB, lo);
    const reach = distA[b];
    const nIds = this.n;
    const start = new Float64Array(2 * reach + 2);
    for (let i = 0; i < n; i++) {
      const v = perm[lo + i];
      start[distA[v] - distB[v] + reach + 1]++;
    }
    for (let j = 0; j < 2 * reach + 1; j++) start[j + 1] += start[j];
    for (let i = 0; i < n; i++) {
      const v = perm[lo + i];
      const j = distA[v] - distB[v] + reach;
      keys[start[j]++] = distA[v] * nIds + v;
    }
    let levelLo = 0;
    for (let j = 0; j < 2 * reach + 1; j++) {
      sortRange(keys, levelLo, start[j]);
      levelLo = start[j];
    }
    for (let i = 0; i < n; i++) perm[lo + i] = keys[i] % nIds;
    void queue;
  }

  split(perm, lo, hi, nLeft, tag) {
    const { stamp, distA, queue, comp, keys } = this;
    for (let i = lo; i < hi; i++) stamp[perm[i]] = tag;
    let nComp = 0;
    let end = lo;
    for (let i = lo; i < hi; i++) {
      const v = perm[i];
      if (stamp[v] === tag) {
        comp[nComp++] = end;
        end += this.bfs(v, tag, distA, end);
      }
    }
    if (nComp === 1) {
      perm.set(queue.subarray(lo, hi), lo);
      this.geodesicOrder(perm, lo, hi, tag);
      return;
    }
    for (let c = 0; c < nComp; c++) {
      const cLo = comp[c]; const cHi = c + 1 < nComp ? comp[c + 1] : hi;
      let m = queue[cLo];
      for (let i = cLo + 1; i < cHi; i++) if (queue[i] < m) m = queue[i];
      keys[c] = m * nComp + c;
    }
    keys.subarray(0, nComp).sort();
    let out = lo;
    let cutLo = -1; let cutHi = -1;
    for (let j = 0; j < nComp; j++) {
      const c = keys[j] % nComp;
      const cLo = comp[c]; const cHi = c + 1 < nComp ? comp[c + 1] : hi;
      if (out - lo < nLeft && nLeft < out - lo + cHi - cLo) { cutLo = out; cutHi = out + cHi - cLo; }
      for (let i = cLo; i < cHi; i++) perm[out++] = queue[i];
    }
    if (cutLo >= 0) this.geodesicOrder(perm, cutLo, cutHi, tag);
  }
}

const MAX_TAG = 2 ** 31 - 8;

/** The bisection cell (Int32Array) of every vertex, cells 0 .. nPatches - 1. */
function bisect(faces, n, nPatches) {
  const [indptr, indices] = adjacency(faces, n);
  const bis = new Bisection(indptr, indices, n);
  const cell = new Int32Array(n);
  const perm = new Int32Array(n);
  for (let v = 0; v < n; v++) perm[v] = v;
  const stack = [[0, n, nPatches]];
  let nextCell = 0;
  let tag = 0;
  while (stack.length) {
    const [lo, hi, k] = stack.pop();
    if (k === 1) {
      for (let i = lo; i < hi; i++) cell[perm[i]] = nextCell;
      nextCell++;
      continue;
    }
    const kLeft = Math.floor(k / 2);
    const nLeft = Math.floor((2 * (hi - lo) * kLeft + k) / (2 * k));
    tag += 4;
    if (tag > MAX_TAG) { bis.stamp.fill(0); tag = 4; }
    bis.split(perm, lo, hi, nLeft, tag);
    stack.push([lo + nLeft, hi, k - kLeft]);
    stack.push([lo, lo + nLeft, kLeft]);
  }
  return cell;
}

/**
 * partition(V, faces, chunkVertices): {owner (Int32Array V), facePatch (Int32Array T), nPatches}.
 */
export function partition(n, faces, chunkVertices) {
  const t = faces.length / 3;
  const nPatches = Math.max(1, Math.ceil(n / chunkVertices));
  if (nPatches === 1) return { owner: new Int32Array(n), facePatch: new Int32Array(t), nPatches: 1 };
  const cell = bisect(faces, n, nPatches);
  const facePatch = new Int32Array(t);
  for (let f = 0; f < t; f++) facePatch[f] = Math.min(cell[faces[3 * f]], cell[faces[3 * f + 1]], cell[faces[3 * f + 2]]);
  const start = new Int32Array(n + 1);
  for (let f = 0; f < t; f++) {
    const a = faces[3 * f]; const b = faces[3 * f + 1]; const c = faces[3 * f + 2];
    start[a + 1]++;
    if (b !== a) start[b + 1]++;
    if (c !== a && c !== b) start[c + 1]++;
  }
  for (let v = 0; v < n; v++) start[v + 1] += start[v];
  const patches = new Int32Array(start[n]);
  const pos = start.slice(0, n);
  for (let f = 0; f < t; f++) {
    const p = facePatch[f];
    const a = faces[3 * f]; const b = faces[3 * f + 1]; const c = faces[3 * f + 2];
    patches[pos[a]++] = p;
    if (b !== a) patches[pos[b]++] = p;
    if (c !== a && c !== b) patches[pos[c]++] = p;
  }
  const owner = new Int32Array(n);
  for (let v = 0; v < n; v++) {
    const lo = start[v]; const hi = start[v + 1];
    let own = cell[v];
    if (hi > lo) {
      sortRange(patches, lo, hi);
      let best = -1; let bestCount = 0;
      let i = lo;
      while (i < hi) {
        const p = patches[i];
        let j = i + 1;
        while (j < hi && patches[j] === p) j++;
        if (p === own) { best = p; break; }
        if (j - i > bestCount) { best = p; bestCount = j - i; }
        i = j;
      }
      own = best;
    }
    owner[v] = own;
  }
  return { owner, facePatch, nPatches };
}

/** mesh_patches: per patch, its faces (Int32Array, increasing face index) and owned ids (increasing). */
export function meshPatches(parts, faces) {
  const { owner, facePatch, nPatches } = parts;
  const fCount = new Int32Array(nPatches); const vCount = new Int32Array(nPatches);
  for (let f = 0; f < facePatch.length; f++) fCount[facePatch[f]]++;
  for (let v = 0; v < owner.length; v++) vCount[owner[v]]++;
  const out = [];
  for (let p = 0; p < nPatches; p++) out.push({ faces: new Int32Array(3 * fCount[p]), owned: new Int32Array(vCount[p]), nf: 0, nv: 0 });
  for (let f = 0; f < facePatch.length; f++) {
    const o = out[facePatch[f]];
    o.faces[3 * o.nf] = faces[3 * f]; o.faces[3 * o.nf + 1] = faces[3 * f + 1]; o.faces[3 * o.nf + 2] = faces[3 * f + 2];
    o.nf++;
  }
  for (let v = 0; v < owner.length; v++) { const o = out[owner[v]]; o.owned[o.nv++] = v; }
  return out.map(({ faces: f, owned }) => ({ faces: f, owned }));
}
