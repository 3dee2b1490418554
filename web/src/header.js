// The archive header (group attribute 'coddyac', docs/FORMAT.md section 2): checksum, version
// and fields checked as coddyac_batch/archive/header.py checks them.
import { crc32c } from './crc32c.js';
import { FormatError, CorruptArchiveError, UnsupportedVersionError } from './errors.js';
import { canonical, member, plain } from './json.js';

/**
 * What each decoded version has beyond version 7 (archive/format.py LAYOUTS): temporal segments,
 * polygons, and (12 to 15, --any-order) the vertices numbered in the traversal's order.
 */
export const LAYOUTS = {
  7: {}, 8: { segments: true }, 9: { polygons: true }, 10: { segments: true, polygons: true },
  12: { traversalOrder: true }, 13: { segments: true, traversalOrder: true },
  14: { polygons: true, traversalOrder: true }, 15: { segments: true, polygons: true, traversalOrder: true },
};
/** Versions this decoder reads: those written today (archive/format.py writer_version). */
export const DECODED_VERSIONS = Object.keys(LAYOUTS).map(Number);
const KNOWN_VERSIONS = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15];
const VERTEX_ORDERS = ['traversal'];

const V7 = {
  format_version: 'int', profile: 'str', frames: 'int', vertices: 'int', triangles: 'int', basis_size: 'int',
  basis_codec: 'str', predictor: 'str', mean: 'bool', streams: 'dict', error: 'dict', chunk_vertices: 'int',
  patches: 'int', cells: 'list',
};
const V8 = { ...V7, segments: 'list' };
delete V8.cells; delete V8.predictor; delete V8.chunk_vertices;
const FIELDS = { 7: V7, 8: V8, 9: { ...V7, polygons: 'int' }, 10: { ...V8, polygons: 'int' } };
for (const v of [12, 13, 14, 15]) FIELDS[v] = { ...FIELDS[v - 5], vertex_order: 'str' };
const SEGMENT_FIELDS = { first: 'int', frames: 'int', chunk_vertices: 'int', patches: 'int', predictor: 'str', cells: 'list' };
const PREDICTORS = ['parallelogram', 'multi-parallelogram', 'weighted-parallelogram'];

// Largest and smallest without spreading (a crafted header's list may be longer than the stack).
const largest = (xs) => xs.reduce((a, x) => (x > a ? x : a), -Infinity);
const smallest = (xs) => xs.reduce((a, x) => (x < a ? x : a), Infinity);

function is(node, kind) {
  if (!node) return false;
  switch (kind) {
    case 'int': return node.t === 'i';
    case 'float': return node.t === 'i' || node.t === 'f';
    case 'str': return node.t === 's';
    case 'bool': return node.t === 'b';
    case 'dict': return node.t === 'o';
    case 'list': return node.t === 'a';
    default: return false;
  }
}

function cellTriples(where, node, field) {
  const ok = node && node.t === 'a' && node.items.length > 0 && node.items.every((c) => c.t === 'a' &&
    c.items.length === 3 && is(c.items[0], 'int') && is(c.items[1], 'int') && is(c.items[2], 'float'));
  const cells = ok ? plain(node) : null;
  if (!ok || smallest(cells.map((c) => Math.min(c[0], c[1]))) < 1) {
    throw new FormatError(`${where}: header field '${field}' is not a list of [patches, basis_size, step]`);
  }
  return cells;
}

function checkCoding(where, h, label) {
  if (!PREDICTORS.includes(h.predictor)) throw new FormatError(`${where}: ${label} has an unknown predictor`);
  const cells = h.cells;
  if (cells.reduce((a, c) => a + c[0], 0) !== h.patches || largest(cells.map((c) => c[1])) !== h.basis_size) {
    throw new FormatError(`${where}: header field 'cells' covers ${cells.reduce((a, c) => a + c[0], 0)} patches with at most ` +
      `${largest(cells.map((c) => c[1]))} basis vectors, the header says ${h.patches} and ${h.basis_size}`);
  }
  if (h.basis_codec !== 'quantized' && cells.length !== 1) {
    throw new FormatError(`${where}: a ${h.basis_codec} basis is one array: it has one cell, not ${cells.length}`);
  }
  const counts = [h.frames, h.vertices, h.basis_size, h.patches, h.chunk_vertices];
  if (smallest(counts) < 1 || h.basis_size > 3 * h.frames || h.triangles < 0 ||
      !cells.every((c) => c[2] > 0 && Number.isFinite(c[2]))) {
    throw new FormatError(`${where}: ${label} counts or step out of range`);
  }
}

/** The header of a segmented archive's segment k, as the version-7 header of its frames. */
export function segmentHeader(h, k) {
  const e = h.segments[k];
  return {
    profile: h.profile, vertices: h.vertices, triangles: h.triangles, basis_codec: h.basis_codec, mean: h.mean,
    format_version: 7, frames: e.frames, chunk_vertices: e.chunk_vertices, patches: e.patches, predictor: e.predictor,
    cells: e.cells, basis_size: largest(e.cells.map((c) => c[1])),
  };
}

function pythonCommand(version) {
  return `decode it with the Python package (pip install coddyac-batch): ` +
    `\`coddyac decompress ARCHIVE OUT.npz\`, or re-encode it with \`coddyac compress OUT.npz NEW.zarr\` ` +
    `to get a version ${DECODED_VERSIONS.join('/')} archive`;
}

/**
 * The checked header of the group metadata tree `meta`: [header (plain object), version].
 * Throws FormatError (and subclasses) naming the field at fault.
 */
export function readHeader(where, meta) {
  if (!meta || meta.t !== 'o' || plain(member(meta, 'zarr_format') || { t: 'z' }) !== 3 ||
      plain(member(meta, 'node_type') || { t: 'z' }) !== 'group') {
    throw new FormatError(`${where}: zarr.json is not a zarr v3 group`);
  }
  const attrs = member(meta, 'attributes');
  const node = attrs && member(attrs, 'coddyac');
  if (!node || node.t !== 'o') throw new FormatError(`${where}: not a coddyac archive (no 'coddyac' attribute)`);
  const versionNode = member(node, 'format_version');
  if (!versionNode || versionNode.t !== 'i') throw new FormatError(`${where}: header field 'format_version' is missing or not an int`);
  const version = Number(versionNode.raw);
  if (!KNOWN_VERSIONS.includes(version)) {
    throw new UnsupportedVersionError(`${where}: format version ${version} is not supported (this reader knows ${KNOWN_VERSIONS.join(', ')})`);
  }
  if (!DECODED_VERSIONS.includes(version)) {
    throw new UnsupportedVersionError(`${where}: format version ${version} is not decoded in JavaScript (this decoder reads ` +
      `versions ${DECODED_VERSIONS.join(', ')}, the versions written today); ${pythonCommand(version)}`);
  }
  const stored = member(node, 'checksum');
  const expected = crc32c(new TextEncoder().encode(canonical(node, 'checksum'))).toString(16).padStart(8, '0');
  if (!stored || stored.t !== 's' || stored.value !== expected) throw new CorruptArchiveError(`${where}/zarr.json: header checksum mismatch`);
  const fields = FIELDS[version];
  for (const [key, kind] of Object.entries(fields)) {
    if (!is(member(node, key), kind)) throw new FormatError(`${where}: header field '${key}' is missing or not a ${kind}`);
  }
  const h = plain(node);
  delete h.checksum;
  const target = member(node, 'target');
  if (target && target.t !== 'z' && !(target.t === 'o' && target.entries.every(([, v]) => v.t === 'i' || v.t === 'f'))) {
    throw new FormatError(`${where}: header field 'target' is not an object of numbers`);
  }
  if (!['default', 'paper'].includes(h.profile) || !['float64', 'float32', 'quantized'].includes(h.basis_codec)) {
    throw new FormatError(`${where}: header has an unknown profile or basis_codec`);
  }
  if (LAYOUTS[version].traversalOrder && !VERTEX_ORDERS.includes(h.vertex_order)) {
    throw new FormatError(`${where}: header field 'vertex_order' is ${JSON.stringify(h.vertex_order)}, not one of ` +
      `${JSON.stringify(VERTEX_ORDERS)}`);
  }
  if (fields.segments) {
    const entries = member(node, 'segments').items;
    if (!entries.length || !entries.every((e) => e.t === 'o')) throw new FormatError(`${where}: header field 'segments' is not a list of objects`);
    entries.forEach((e, k) => {
      for (const [key, kind] of Object.entries(SEGMENT_FIELDS)) {
        if (!is(member(e, key), kind)) throw new FormatError(`${where}: header field 'segments[${k}].${key}' is missing or not a ${kind}`);
      }
      h.segments[k].cells = cellTriples(where, member(e, 'cells'), `segments[${k}].cells`);
      checkCoding(where, segmentHeader(h, k), `segment ${k}`);
    });
    if (h.basis_codec !== 'quantized') throw new FormatError(`${where}: a segmented archive codes its bases ('quantized'), not ${h.basis_codec}`);
    const segs = h.segments;
    if (segs[0].first !== 0 || segs[segs.length - 1].first + segs[segs.length - 1].frames !== h.frames) {
      throw new FormatError(`${where}: header field 'segments': they do not cover frames 0..${h.frames - 1}`);
    }
    for (let k = 0; k + 1 < segs.length; k++) {
      const a = segs[k]; const b = segs[k + 1];
      if (!(a.first < b.first && b.first < a.first + a.frames && a.first + a.frames < b.first + b.frames)) {
        throw new FormatError(`${where}: header field 'segments': segment ${k + 1} does not start inside segment ${k} and end after it`);
      }
      if (k && segs[k - 1].first + segs[k - 1].frames > b.first) {
        throw new FormatError(`${where}: header field 'segments': frame ${b.first} lies in three segments`);
      }
    }
    if (segs.reduce((a, e) => a + e.patches, 0) !== h.patches ||
        largest(segs.map((e) => largest(e.cells.map((c) => c[1])))) !== h.basis_size) {
      throw new FormatError(`${where}: header field 'segments' does not cover the header's ${h.patches} patches ` +
        '(or its basis_size is not the largest)');
    }
    if (Math.min(h.frames, h.vertices, h.patches) < 1 || h.triangles < 0) throw new FormatError(`${where}: header counts out of range`);
  } else {
    h.cells = cellTriples(where, member(node, 'cells'), 'cells');
    checkCoding(where, h, 'header');
  }
  if (fields.polygons && !(h.polygons >= 1 && h.polygons <= h.triangles)) {
    throw new FormatError(`${where}: header field 'polygons' is ${h.polygons}, not 1 to the ${h.triangles} triangles they are cut into`);
  }
  return [h, version];
}

/** The stream names a header's archive must list. */
export function expectedStreams(h, version) {
  const names = ['connectivity', 'order', 'patch_index'];
  if (LAYOUTS[version].polygons) names.push('polygons');
  if (h.basis_codec === 'quantized') {
    const basis = h.mean ? ['basis', 'mean'] : ['basis'];
    if (LAYOUTS[version].segments) {
      for (let k = 0; k < h.segments.length; k++) for (const b of basis) names.push(`${b}.${k}`);
    } else basis.forEach((b) => names.push(b));
  }
  return names;
}
