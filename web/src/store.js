// Where an archive's files come from: a directory in node (a path or a file: URL), or an
// http(s) URL fetched key by key (zarr v3 keys: 'zarr.json', 'streams/c/0', 'patches/c/3/0').
// A store's get(key) resolves to the file's bytes, or null where the file does not exist.
import { FormatError } from './errors.js';

const isNode = typeof process !== 'undefined' && !!(process.versions && process.versions.node);

function joinUrl(base, key) {
  return base.endsWith('/') ? base + key : `${base}/${key}`;
}

/** A store reading files under a directory with node's fs. */
export class FileStore {
  constructor(root) {
    this.root = root;
    this.label = root;
    this.bytesRead = 0;
  }

  async get(key) {
    const [{ readFile }, path] = await Promise.all([import('node:fs/promises'), import('node:path')]);
    try {
      const buf = await readFile(path.join(this.root, ...key.split('/')));
      this.bytesRead += buf.length;
      return new Uint8Array(buf.buffer, buf.byteOffset, buf.length);
    } catch (err) {
      if (err && (err.code === 'ENOENT' || err.code === 'ENOTDIR')) return null;
      throw new FormatError(`${this.label}: reading '${key}' failed (${err && err.message})`);
    }
  }
}

/** A store fetching keys under a base URL (HTTP 404/403 or a missing file: null). */
export class FetchStore {
  constructor(base, fetchFn = globalThis.fetch) {
    if (typeof fetchFn !== 'function') throw new FormatError('no fetch() to read an archive URL with');
    this.base = base;
    this.label = base;
    // Bound: a browser's fetch called as another object's method throws 'Illegal invocation'.
    this.fetch = (url) => fetchFn.call(globalThis, url);
    this.bytesRead = 0;
  }

  async get(key) {
    let response;
    try {
      response = await this.fetch(joinUrl(this.base, key));
    } catch (err) {
      throw new FormatError(`${this.label}: fetching '${key}' failed (${err && err.message})`);
    }
    if (response.status === 404 || response.status === 403 || response.status === 410) return null;
    if (!response.ok) throw new FormatError(`${this.label}: fetching '${key}' failed (HTTP ${response.status})`);
    const bytes = new Uint8Array(await response.arrayBuffer());
    this.bytesRead += bytes.length;
    return bytes;
  }
}

/** A store for `source`: a store object (anything with get(key)), a URL, or a path in node. */
export async function storeFor(source) {
  if (source && typeof source === 'object' && typeof source.get === 'function') return source;
  let text = source instanceof URL ? source.href : String(source);
  if (/^https?:\/\//i.test(text) || (!isNode && !/^file:/i.test(text))) {
    const base = isNode ? text : new URL(text, globalThis.location ? globalThis.location.href : undefined).href;
    return new FetchStore(base.replace(/\/+$/, ''));
  }
  if (!isNode) throw new FormatError(`${text}: a file path opens in node only; in a browser give a URL`);
  if (/^file:/i.test(text)) {
    const { fileURLToPath } = await import('node:url');
    text = fileURLToPath(text);
  }
  return new FileStore(text.replace(/[\\/]+$/, '') || '/');
}
