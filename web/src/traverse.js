// The EdgeBreaker encoder's traversal of a triangle soup (docs/format/connectivity.md 1.9, steps 1
// to 4), normative for the patches of format versions 5 and later: each patch's coding order is
// the traversal of its own faces. A port of coddyac_batch/connectivity/_manifold.py,
// _manifold_kernels.py and _edgebreaker_encode_kernels.py (the decoded view only: the CLERS
// symbols themselves are not needed).

const nx = (c) => (c % 3 !== 2 ? c + 1 : c - 2);
const pv = (c) => (c % 3 !== 0 ? c - 1 : c + 2);

/** The corner table is not what the manifold builder promises (a bug, never the input's fault). */
export class InternalError extends Error {}

/** Counting sort of items by `lo` (stable): [order, start]. */
function bucketByLow(lo, nLo) {
  const n = lo.length;
  const start = new Int32Array(nLo + 1);
  for (let i = 0; i < n; i++) start[lo[i] + 1]++;
  for (let v = 0; v < nLo; v++) start[v + 1] += start[v];
  const pos = start.slice(0, nLo);
  const order = new Int32Array(n);
  for (let i = 0; i < n; i++) order[pos[lo[i]]++] = i;
  return [order, start];
}

/** Stable sort of order[s:e] by key[order[j]] (insertion sort; a copy sorted above 32 items). */
function sortRun(order, s, e, key) {
  if (e - s <= 32) {
    for (let j = s + 1; j < e; j++) {
      const x = order[j];
      const kx = key[x];
      let k = j - 1;
      while (k >= s && key[order[k]] > kx) {
        order[k + 1] = order[k];
        k--;
      }
      order[k + 1] = x;
    }
    return;
  }
  const sub = Array.from(order.subarray(s, e));
  sub.sort((a, b) => key[a] - key[b] || a - b);
  for (let j = 0; j < sub.length; j++) order[s + j] = sub[j];
}

/** Faces with a repeated index or an earlier face's vertex set (1), the others (0). */
function extraFaceMask(faces, t, nV) {
  const lo = new Int32Array(t);
  const key = new Float64Array(t);
  const extra = new Uint8Array(t);
  for (let f = 0; f < t; f++) {
    const x = faces[3 * f]; const y = faces[3 * f + 1]; const z = faces[3 * f + 2];
    const a = Math.min(x, y, z); const c = Math.max(x, y, z);
    lo[f] = a;
    key[f] = (x + y + z - a - c) * nV + c;
    extra[f] = (x === y || y === z || x === z) ? 1 : 0;
  }
  const [order, start] = bucketByLow(lo, nV);
  for (let v = 0; v < nV; v++) {
    const s = start[v]; const e = start[v + 1];
    if (e - s < 2) continue;
    sortRun(order, s, e, key);
    for (let i = s + 1; i < e; i++) if (key[order[i]] === key[order[i - 1]]) extra[order[i]] = 1;
  }
  return extra;
}

/** Pair the corners of faces sharing an edge with exactly one other face: mate, same. */
function pairEdges(fm, tm, nV) {
  const n = 3 * tm;
  const lo = new Int32Array(n);
  const key = new Float64Array(n); // 2 * higher end + 1 when the edge runs low -> high
  for (let c = 0; c < n; c++) {
    const f = (c / 3) | 0; const j = c - 3 * f;
    const u = fm[3 * f + ((j + 1) % 3)]; const w = fm[3 * f + ((j + 2) % 3)];
    if (u < w) { lo[c] = u; key[c] = 2 * w + 1; } else { lo[c] = w; key[c] = 2 * u; }
  }
  const mate = new Int32Array(n).fill(-1);
  const same = new Uint8Array(n);
  const [order, start] = bucketByLow(lo, nV);
  const high = new Float64Array(n);
  for (let c = 0; c < n; c++) high[c] = Math.floor(key[c] / 2);
  for (let v = 0; v < nV; v++) {
    const s = start[v]; const e = start[v + 1];
    if (e - s <= 1) continue;
    sortRun(order, s, e, high);
    let i = s;
    while (i < e) {
      const h = high[order[i]];
      let j = i + 1;
      while (j < e && high[order[j]] === h) j++;
      if (j - i === 2) {
        const c = order[i]; const d = order[i + 1];
        mate[c] = d; mate[d] = c;
        const sd = (key[c] % 2) === (key[d] % 2) ? 1 : 0;
        same[c] = sd; same[d] = sd;
      }
      i = j;
    }
  }
  return [mate, same];
}

function orientBfs(mate, same, tm) {
  const flip = new Uint8Array(tm);
  const comp = new Int32Array(tm).fill(-1);
  const queue = new Int32Array(tm);
  let nComp = 0;
  for (let root = 0; root < tm; root++) {
    if (comp[root] >= 0) continue;
    comp[root] = nComp;
    flip[root] = 0;
    let head = 0; let tail = 0;
    queue[tail++] = root;
    while (head < tail) {
      const f = queue[head++];
      for (let i = 0; i < 3; i++) {
        const h = 3 * f + i;
        const m = mate[h];
        if (m < 0) continue;
        const g = (m / 3) | 0;
        if (comp[g] >= 0) continue;
        comp[g] = nComp;
        flip[g] = flip[f] ^ same[h];
        queue[tail++] = g;
      }
    }
    nComp++;
  }
  // Keep, per component, the orientation that flips fewer faces.
  const nFlip = new Int32Array(nComp);
  const size = new Int32Array(nComp);
  for (let f = 0; f < tm; f++) { nFlip[comp[f]] += flip[f]; size[comp[f]]++; }
  for (let f = 0; f < tm; f++) if (2 * nFlip[comp[f]] > size[comp[f]]) flip[f] ^= 1;
  return flip;
}

function glue(mate, same, flip, n) {
  const co = new Int32Array(n).fill(-1);
  for (let c = 0; c < n; c++) {
    const m = mate[c];
    if (m < c) continue;
    const f = (c / 3) | 0; const g = (m / 3) | 0;
    if ((same[c] ^ flip[f] ^ flip[g]) !== 0) continue;
    const jc = c % 3; const jm = m % 3;
    const rc = flip[f] && jc !== 0 ? 3 * f + 3 - jc : c;
    const rm = flip[g] && jm !== 0 ? 3 * g + 3 - jm : m;
    co[rc] = rm;
    co[rm] = rc;
  }
  return co;
}

function fanLabels(co, n) {
  const labels = new Int32Array(n).fill(-1);
  let nLab = 0;
  for (let c = 0; c < n; c++) {
    if (labels[c] >= 0) continue;
    const lab = nLab++;
    labels[c] = lab;
    let k = c;
    let closed = false;
    let guard = 0;
    for (;;) {
      const o = co[nx(k)];
      if (o < 0) break;
      k = nx(o);
      if (k === c) { closed = true; break; }
      labels[k] = lab;
      if (++guard > n) throw new InternalError('fan labels');
    }
    if (!closed) {
      k = c;
      for (;;) {
        const o = co[pv(k)];
        if (o < 0) break;
        k = pv(o);
        labels[k] = lab;
        if (++guard > n) throw new InternalError('fan labels');
      }
    }
  }
  return [labels, nLab];
}

/** build_closed_manifold of faces (Int32Array, 3 a face) over vertex ids below their max + 1. */
function closedManifold(faces) {
  const t = faces.length / 3;
  let nV = 1;
  for (let k = 0; k < faces.length; k++) if (faces[k] + 1 > nV) nV = faces[k] + 1;
  const extra = extraFaceMask(faces, t, nV);
  let tm = 0;
  for (let f = 0; f < t; f++) if (!extra[f]) tm++;
  const fm = new Int32Array(3 * tm);
  for (let f = 0, r = 0; f < t; f++) {
    if (extra[f]) continue;
    fm[3 * r] = faces[3 * f]; fm[3 * r + 1] = faces[3 * f + 1]; fm[3 * r + 2] = faces[3 * f + 2];
    r++;
  }
  const [mate, same] = pairEdges(fm, tm, nV);
  const flip = orientBfs(mate, same, tm);
  const co = glue(mate, same, flip, 3 * tm);
  for (let f = 0; f < tm; f++) {
    if (flip[f]) { const s = fm[3 * f + 1]; fm[3 * f + 1] = fm[3 * f + 2]; fm[3 * f + 2] = s; }
  }
  const [split, nSplit] = fanLabels(co, 3 * tm);
  const splitOrig = new Int32Array(nSplit);
  for (let c = 0; c < 3 * tm; c++) splitOrig[split[c]] = fm[c];
  let nb = 0;
  for (let c = 0; c < 3 * tm; c++) if (co[c] < 0) nb++;
  const bc = new Int32Array(nb);
  for (let c = 0, i = 0; c < 3 * tm; c++) if (co[c] < 0) bc[i++] = c;
  const su = new Int32Array(nb); const sw = new Int32Array(nb);
  const outBnd = new Int32Array(nSplit).fill(-1);
  for (let i = 0; i < nb; i++) {
    su[i] = split[nx(bc[i])];
    sw[i] = split[pv(bc[i])];
    if (outBnd[su[i]] >= 0) throw new InternalError('boundary is not a set of loops');
    outBnd[su[i]] = i;
  }
  const succ = new Int32Array(nb);
  const hasPred = new Uint8Array(nb);
  for (let i = 0; i < nb; i++) {
    succ[i] = outBnd[sw[i]];
    if (succ[i] < 0 || hasPred[succ[i]]) throw new InternalError('boundary is not a set of loops');
    hasPred[succ[i]] = 1;
  }
  const loop = new Int32Array(nb).fill(-1);
  let nLoops = 0;
  for (let i = 0; i < nb; i++) {
    if (loop[i] >= 0) continue;
    let j = i;
    while (loop[j] < 0) { loop[j] = nLoops; j = succ[j]; }
    nLoops++;
  }
  const nc = 3 * (tm + nb);
  const cv = new Int32Array(nc);
  cv.set(split.subarray(0, 3 * tm));
  const coAll = new Int32Array(nc);
  coAll.set(co);
  for (let i = 0; i < nb; i++) {
    const d0 = 3 * (tm + i);
    cv[d0] = nSplit + loop[i];
    cv[d0 + 1] = sw[i];
    cv[d0 + 2] = su[i];
  }
  for (let i = 0; i < nb; i++) {
    const d0 = 3 * (tm + i);
    coAll[d0] = bc[i];
    coAll[bc[i]] = d0;
    coAll[d0 + 2] = 3 * (tm + succ[i]) + 1;
    coAll[3 * (tm + succ[i]) + 1] = d0 + 2;
  }
  const vdummy = new Uint8Array(nSplit + nLoops);
  vdummy.fill(1, nSplit);
  return { cv, co: coAll, nReal: tm, vdummy, splitOrig };
}

/** _eb_encode's decoded view: triangle corners in traversal order, decoded vertices, triples. */
function ebEncode(cv, co, nReal, vdummy) {
  const nFaces = cv.length / 3;
  const nVert = vdummy.length;
  const visT = new Uint8Array(nFaces);
  const dec = new Int32Array(nVert).fill(-1);
  const cap = 3 * nFaces + 3;
  const occV = new Int32Array(cap); const occNext = new Int32Array(cap); const occPrev = new Int32Array(cap);
  const occLoop = new Int32Array(cap); const occCorner = new Int32Array(cap);
  const cornerOcc = new Int32Array(3 * nFaces).fill(-1);
  const stG = new Int32Array(nFaces + 1); const stLen = new Int32Array(nFaces + 1);
  const stLoop = new Int32Array(nFaces + 1); const stAlive = new Uint8Array(nFaces + 1);
  const loopPos = new Int32Array(cap);
  const triCorner = new Int32Array(nFaces);
  const decVertex = new Int32Array(nVert);
  const triples = new Int32Array(3 * nVert);
  let nOcc = 0; let nLoops = 0; let nTri = 0; let nDec = 0; let sp = 0;
  const bug = () => new InternalError('the corner table is not a closed oriented manifold');
  for (let f0 = 0; f0 < nReal; f0++) {
    if (visT[f0]) continue;
    const c0 = 3 * f0;
    visT[f0] = 1;
    triCorner[nTri++] = c0;
    for (let j = 0; j < 3; j++) {
      const v = cv[c0 + j];
      if (dec[v] >= 0 || vdummy[v]) throw bug();
      dec[v] = nDec;
      decVertex[nDec] = v;
      triples[3 * nDec] = j >= 1 ? nDec - j : -1;
      triples[3 * nDec + 1] = j === 2 ? nDec - 1 : -1;
      triples[3 * nDec + 2] = -1;
      nDec++;
    }
    const o0 = nOcc; const o1 = nOcc + 1; const o2 = nOcc + 2;
    nOcc += 3;
    occV[o0] = cv[c0]; occV[o1] = cv[c0 + 1]; occV[o2] = cv[c0 + 2];
    occNext[o0] = o2; occNext[o2] = o1; occNext[o1] = o0;
    occPrev[o2] = o0; occPrev[o1] = o2; occPrev[o0] = o1;
    occCorner[o0] = co[c0 + 1]; occCorner[o2] = co[c0]; occCorner[o1] = co[c0 + 2];
    for (let o = o0; o < o0 + 3; o++) { cornerOcc[occCorner[o]] = o; occLoop[o] = nLoops; }
    let curLoop = nLoops++;
    let g = o1;
    let length = 3;
    for (;;) {
      const c = occCorner[g];
      const t = (c / 3) | 0;
      if (visT[t]) throw bug();
      visT[t] = 1;
      const cn = nx(c); const cp = pv(c);
      const rOcc = occNext[g];
      if (cv[cn] !== occV[g] || cv[cp] !== occV[rOcc]) throw bug();
      triCorner[nTri++] = c;
      const tip = cv[c];
      if (dec[tip] < 0) {
        dec[tip] = nDec;
        decVertex[nDec] = tip;
        if (vdummy[tip]) {
          triples[3 * nDec] = -1; triples[3 * nDec + 1] = -1; triples[3 * nDec + 2] = -1;
        } else {
          const a = cv[cn]; const b = cv[cp]; const o = cv[co[c]];
          triples[3 * nDec] = vdummy[a] ? -1 : dec[a];
          triples[3 * nDec + 1] = vdummy[b] ? -1 : dec[b];
          triples[3 * nDec + 2] = vdummy[o] ? -1 : dec[o];
        }
        nDec++;
        const x = nOcc++;
        occV[x] = tip; occLoop[x] = curLoop;
        occNext[g] = x; occPrev[x] = g; occNext[x] = rOcc; occPrev[rOcc] = x;
        occCorner[g] = co[cp]; cornerOcc[co[cp]] = g;
        occCorner[x] = co[cn]; cornerOcc[co[cn]] = x;
        g = x;
        length++;
        continue;
      }
      const rVis = visT[(co[cn] / 3) | 0];
      const lVis = visT[(co[cp] / 3) | 0];
      if (rVis && lVis) {
        if (length !== 3) throw bug();
        let found = false;
        while (sp > 0) {
          sp--;
          if (stAlive[sp]) {
            g = stG[sp]; length = stLen[sp]; curLoop = stLoop[sp];
            found = true;
            break;
          }
        }
        if (!found) break;
        continue;
      }
      if (rVis) {
        const tOcc = occNext[rOcc];
        if (occV[tOcc] !== tip) throw bug();
        occNext[g] = tOcc; occPrev[tOcc] = g;
        occCorner[g] = co[cp]; cornerOcc[co[cp]] = g;
        length--;
        continue;
      }
      if (lVis) {
        const tOcc = occPrev[g];
        if (occV[tOcc] !== tip) throw bug();
        occNext[tOcc] = rOcc; occPrev[rOcc] = tOcc;
        occCorner[tOcc] = co[cn]; cornerOcc[co[cn]] = tOcc;
        g = tOcc;
        length--;
        continue;
      }
      // S or M: find the occurrence of the tip by turning around it through undecoded triangles.
      let k = c;
      let guard = 0;
      for (;;) {
        const oc = co[pv(k)];
        if (visT[(oc / 3) | 0]) break;
        k = pv(oc);
        if (++guard > nFaces) throw bug();
      }
      const tOcc = cornerOcc[pv(k)];
      if (tOcc < 0 || occV[tOcc] !== tip) throw bug();
      const split = occLoop[tOcc] === curLoop;
      let kk = -1; let l2 = -1; let len2 = 0;
      if (split) {
        let fa = rOcc; let bb = g; let steps = 0;
        for (;;) {
          if (fa === tOcc) { kk = steps; break; }
          if (bb === tOcc) { kk = length - 1 - steps; break; }
          fa = occNext[fa]; bb = occPrev[bb];
          if (++steps > length) throw bug();
        }
      } else {
        l2 = occLoop[tOcc];
        const pos = loopPos[l2];
        if (pos < 0 || pos >= sp || !stAlive[pos] || stLoop[pos] !== l2) throw bug();
        len2 = stLen[pos];
        stAlive[pos] = 0;
      }
      const x = nOcc++;
      occV[x] = tip;
      const oldNext = occNext[tOcc]; const oldCorner = occCorner[tOcc];
      occNext[tOcc] = rOcc; occPrev[rOcc] = tOcc;
      occCorner[tOcc] = co[cn]; cornerOcc[co[cn]] = tOcc;
      occNext[g] = x; occPrev[x] = g; occNext[x] = oldNext; occPrev[oldNext] = x;
      occCorner[x] = oldCorner; cornerOcc[oldCorner] = x;
      occCorner[g] = co[cp]; cornerOcc[co[cp]] = g;
      if (split) {
        const len1 = kk + 1;
        const lenB = length - kk;
        const newId = nLoops++;
        let id1; let id2;
        if (len1 <= lenB) {
          let u = tOcc;
          for (let s = 0; s < len1; s++) { occLoop[u] = newId; u = occNext[u]; }
          id1 = newId; id2 = curLoop;
          occLoop[x] = curLoop;
        } else {
          let u = x;
          for (let s = 0; s < lenB; s++) { occLoop[u] = newId; u = occNext[u]; }
          id1 = curLoop; id2 = newId;
        }
        stG[sp] = g; stLen[sp] = lenB; stLoop[sp] = id2; stAlive[sp] = 1;
        loopPos[id2] = sp;
        sp++;
        curLoop = id1;
        g = tOcc;
        length = len1;
      } else {
        if (length >= len2) {
          occLoop[tOcc] = curLoop;
          let u = x;
          for (let s = 0; s < len2; s++) { occLoop[u] = curLoop; u = occNext[u]; }
        } else {
          curLoop = l2;
          occLoop[x] = l2;
          let u = tOcc;
          for (let s = 0; s < length + 1; s++) { occLoop[u] = l2; u = occNext[u]; }
        }
        length = length + len2 + 1;
        g = tOcc;
      }
    }
  }
  for (let t = 0; t < nFaces; t++) if (!visT[t]) throw bug();
  const tri = new Int32Array(3 * nTri);
  for (let i = 0; i < nTri; i++) {
    const c = triCorner[i];
    tri[3 * i] = dec[cv[c]]; tri[3 * i + 1] = dec[cv[nx(c)]]; tri[3 * i + 2] = dec[cv[pv(c)]];
  }
  return { triCorner, tri, decVertex, triples, nDec };
}

/**
 * traverse(faces, nVertices): what the connectivity decoder would rebuild for these faces, as
 * {nDecoded, isDummy, traversalFaces, triples} and decodedToOriginal (Int32Array, -1 at dummies).
 * Throws an Error only on an internal inconsistency (never on any valid mesh).
 */
export function traverse(faces, nVertices) {
  const mf = closedManifold(faces);
  const { tri, triCorner, decVertex, triples, nDec } = ebEncode(mf.cv, mf.co, mf.nReal, mf.vdummy);
  const nVertC = mf.vdummy.length;
  if (nDec !== nVertC) throw new InternalError('traversal missed vertices');
  const nTri = triCorner.length;
  let nRealTri = 0;
  for (let i = 0; i < nTri; i++) if (((triCorner[i] / 3) | 0) < mf.nReal) nRealTri++;
  const traversalFaces = new Int32Array(3 * nRealTri);
  for (let i = 0, r = 0; i < nTri; i++) {
    if (((triCorner[i] / 3) | 0) < mf.nReal) {
      traversalFaces[3 * r] = tri[3 * i]; traversalFaces[3 * r + 1] = tri[3 * i + 1]; traversalFaces[3 * r + 2] = tri[3 * i + 2];
      r++;
    }
  }
  const referenced = new Uint8Array(nVertices);
  for (let i = 0; i < mf.splitOrig.length; i++) referenced[mf.splitOrig[i]] = 1;
  let nIso = 0;
  for (let v = 0; v < nVertices; v++) if (!referenced[v]) nIso++;
  const nAll = nVertC + nIso;
  const d2o = new Int32Array(nAll).fill(-1);
  const isDummy = new Uint8Array(nAll);
  for (let d = 0; d < nVertC; d++) {
    const v = decVertex[d];
    if (mf.vdummy[v]) isDummy[d] = 1;
    else d2o[d] = mf.splitOrig[v];
  }
  for (let v = 0, d = nVertC; v < nVertices; v++) if (!referenced[v]) d2o[d++] = v;
  const allTriples = new Int32Array(3 * nAll).fill(-1);
  allTriples.set(triples.subarray(0, 3 * nVertC));
  return { decoded: { nDecoded: nAll, isDummy, traversalFaces, triples: allTriples }, d2o };
}
