// The zarr v3 layout the writer makes (docs/FORMAT.md section 1), read as files: zarr.json
// metadata, a regular chunk grid with the default key encoding, and the codecs bytes
// (little-endian), optionally zstd, then crc32c. Nothing else is accepted.
import { crc32c } from './crc32c.js';
import { CorruptArchiveError, FormatError, IncompleteArchiveError } from './errors.js';
import { parseTree, plain } from './json.js';

let zstdDecompress = null;

/**
 * The zstd decompressor the 'patches' chunks go through: fzstd's decompress(Uint8Array) by
 * default, imported ('fzstd', resolved by node or a page's import map) when first needed. A
 * module worker (which sees no import map) sets it from fzstd imported by URL.
 */
export function setZstd(decompress) {
  zstdDecompress = decompress;
}

async function zstd() {
  if (!zstdDecompress) zstdDecompress = (await import('fzstd')).decompress;
  return zstdDecompress;
}

const DTYPES = { uint8: 1, float32: 4, float64: 8 };
const CODECS = ['bytes,crc32c', 'bytes,zstd,crc32c'];

/** The text of zarr.json at `prefix` parsed as a tree, or null when the file is absent. */
export async function readMetadata(store, prefix, what) {
  const key = prefix ? `${prefix}/zarr.json` : 'zarr.json';
  const bytes = await store.get(key);
  if (bytes === null) return null;
  let text;
  try {
    text = new TextDecoder('utf-8', { fatal: true }).decode(bytes);
  } catch {
    throw new CorruptArchiveError(`${what}: ${key} is not UTF-8 text`);
  }
  return parseTree(text, `${what}: ${key}`);
}

/** An array's metadata, checked to be of the writer's layout. */
export class ZarrArray {
  constructor(store, name, meta, where) {
    this.store = store;
    this.name = name;
    this.where = where;
    const bad = (why) => new FormatError(`${where}: array '${name}' is not of the coddyac layout (${why})`);
    if (!meta || typeof meta !== 'object' || meta.zarr_format !== 3 || meta.node_type !== 'array') {
      throw bad('not a zarr v3 array');
    }
    const { shape, data_type: dtype, chunk_grid: grid, chunk_key_encoding: keys, codecs } = meta;
    if (!Array.isArray(shape) || !shape.every((s) => Number.isInteger(s) && s >= 0)) throw bad('shape');
    if (!(dtype in DTYPES)) throw bad(`data type ${dtype}`);
    const chunks = grid && grid.name === 'regular' && grid.configuration && grid.configuration.chunk_shape;
    if (!Array.isArray(chunks) || chunks.length !== shape.length || !chunks.every((c) => Number.isInteger(c) && c >= 1)) {
      throw bad('chunk grid');
    }
    if (!keys || keys.name !== 'default') throw bad('chunk key encoding');
    if (!Array.isArray(codecs) || !CODECS.includes(codecs.map((c) => c && c.name).join(','))) throw bad('codecs');
    const endian = (codecs[0].configuration || {}).endian || 'little';
    if (endian !== 'little' || (meta.storage_transformers && meta.storage_transformers.length)) throw bad('endianness');
    this.shape = shape;
    this.dtype = dtype;
    this.itemsize = DTYPES[dtype];
    this.chunks = chunks;
    this.zstd = codecs.length === 3;
    this.separator = (keys.configuration || {}).separator || '/';
  }

  static async open(store, name, where) {
    const tree = await readMetadata(store, name, where);
    if (tree === null) throw new IncompleteArchiveError(`${where}: array '${name}' is missing`);
    return new ZarrArray(store, name, plain(tree), where);
  }

  chunkKey(index) {
    return `${this.name}/${['c', ...index].join(this.separator)}`;
  }

  /** The decoded bytes of chunk `index` (its checksum checked; a missing chunk is an error). */
  async chunk(index, what) {
    const key = this.chunkKey(index);
    const stored = await this.store.get(key);
    const label = what || `${this.where}: array '${this.name}' chunk ${index.join('/')}`;
    if (stored === null) throw new IncompleteArchiveError(`${label} is missing`);
    if (stored.length < 4) throw new CorruptArchiveError(`${label} fails its crc32c checksum (${stored.length} bytes)`);
    const n = stored.length - 4;
    const expected = (stored[n] | (stored[n + 1] << 8) | (stored[n + 2] << 16) | (stored[n + 3] << 24)) >>> 0;
    if (crc32c(stored, 0, n) !== expected) throw new CorruptArchiveError(`${label} fails its crc32c checksum`);
    const payload = stored.subarray(0, n);
    const size = this.chunks.reduce((a, b) => a * b, 1) * this.itemsize;
    if (!this.zstd) {
      if (payload.length !== size) throw new CorruptArchiveError(`${label} holds ${payload.length} bytes, not ${size}`);
      return payload;
    }
    const declared = zstdContentSize(payload);
    if (declared !== size) {
      throw new CorruptArchiveError(`${label} declares ${declared} bytes, not ${size}`);
    }
    const decompress = await zstd();
    let out;
    try {
      // No output buffer given: fzstd 0.1.1 compares a given buffer with 1 (w == 1), which turns
      // the whole buffer into a string (25 ms a 1 MiB chunk); without one it allocates the size
      // the frame declares, checked above.
      out = decompress(payload);
    } catch (err) {
      throw new CorruptArchiveError(`${label} does not decompress (${err && err.message})`);
    }
    if (out.length !== size) throw new CorruptArchiveError(`${label} decompresses to ${out.length} bytes, not ${size}`);
    return out;
  }

  /** A single-chunk array read whole, as a typed array of its dtype. */
  async whole() {
    if (this.chunks.some((c, i) => c !== this.shape[i]) || this.zstd) {
      throw new FormatError(`${this.where}: array '${this.name}' is not one chunk of bytes and crc32c`);
    }
    const bytes = await this.chunk(this.shape.map(() => 0));
    const copy = bytes.slice();
    if (this.dtype === 'uint8') return copy;
    if (this.dtype === 'float32') return new Float32Array(copy.buffer, 0, copy.length / 4);
    return new Float64Array(copy.buffer, 0, copy.length / 8);
  }
}

/** The content size a zstd frame header declares (RFC 8878 3.1.1.1), or null. */
export function zstdContentSize(frame) {
  if (frame.length < 6 || frame[0] !== 0x28 || frame[1] !== 0xb5 || frame[2] !== 0x2f || frame[3] !== 0xfd) return null;
  const d = frame[4];
  const sizeFlag = d >> 6;
  const single = (d >> 5) & 1;
  const dict = d & 3;
  const at = 5 + (single ? 0 : 1) + [0, 1, 2, 4][dict];
  const width = [single ? 1 : 0, 2, 4, 8][sizeFlag];
  if (width === 0 || frame.length < at + width) return null;
  let size = 0;
  for (let k = width - 1; k >= 0; k--) size = size * 256 + frame[at + k];
  return width === 2 ? size + 256 : size;
}
