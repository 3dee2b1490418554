// openArchiveInWorker: the Archive API with every decode in a worker (a module Web Worker in a
// browser, a worker_threads Worker in node), so that a page stays responsive while a segment
// decodes. Frames arrive as transferred Float32Arrays (no copy).
import { CorruptArchiveError, FormatError, IncompleteArchiveError, UnsupportedVersionError } from './errors.js';

const ERRORS = { FormatError, CorruptArchiveError, IncompleteArchiveError, UnsupportedVersionError, RangeError, TypeError };
const isNode = typeof process !== 'undefined' && !!(process.versions && process.versions.node);

function revive(error) {
  const Kind = ERRORS[error.name] || Error;
  const err = new Kind(error.message);
  if (!(error.name in ERRORS)) err.name = error.name || 'Error';
  return err;
}

/** The Archive API over a worker; close() ends the worker. */
export class WorkerArchive {
  constructor(worker, send) {
    this._worker = worker;
    this._send = send;
  }

  frames(a, b) {
    return this._send({ op: 'frames', a, b });
  }

  frame(i) {
    if (!Number.isInteger(i) || i < 0 || i >= this.frameCount) {
      return Promise.reject(new RangeError(`frame ${i} outside the archive's 0:${this.frameCount}`));
    }
    return this.frames(i, i + 1);
  }

  prefetch(a, b = a + 1) {
    return this._send({ op: 'prefetch', a, b });
  }

  close() {
    return this._worker.terminate();
  }
}

/**
 * Open an archive in a worker: resolves to an object with the members of openArchive's
 * (vertexCount, frameCount, fps, faces, polygons, header, frame, frames, prefetch) and close().
 * Options: workerUrl (default: ./worker.js beside this module), zstdUrl (browser: the URL of
 * fzstd's ES module, since a module worker sees no import map; default: the package's
 * node_modules/fzstd/esm/index.mjs).
 */
export async function openArchiveInWorker(source, options = {}) {
  const workerUrl = options.workerUrl || new URL('./worker.js', import.meta.url);
  let worker;
  let listen;
  let src = source instanceof URL ? source.href : String(source);
  let zstdUrl = options.zstdUrl || null;
  if (isNode) {
    const { Worker } = await import('node:worker_threads');
    worker = new Worker(workerUrl);
    listen = (fn) => worker.on('message', fn);
  } else {
    worker = new Worker(workerUrl, { type: 'module' });
    listen = (fn) => { worker.onmessage = (event) => fn(event.data); };
    // Relative archive URLs are the page's, not the worker's.
    src = new URL(src, globalThis.location.href).href;
    if (!zstdUrl) zstdUrl = new URL('../node_modules/fzstd/esm/index.mjs', import.meta.url).href;
  }
  let next = 0;
  const pending = new Map();
  listen((m) => {
    const p = pending.get(m.id);
    if (!p) return;
    pending.delete(m.id);
    if (m.error) p.reject(revive(m.error));
    else p.resolve(m.result);
  });
  const fail = (err) => {
    for (const p of pending.values()) p.reject(err);
    pending.clear();
  };
  if (isNode) worker.on('error', fail);
  else worker.onerror = (event) => fail(new Error(`the decoder's worker failed: ${event.message || event}`));
  const send = (message) => new Promise((resolve, reject) => {
    const id = next++;
    pending.set(id, { resolve, reject });
    worker.postMessage({ ...message, id });
  });
  const archive = new WorkerArchive(worker, send);
  try {
    Object.assign(archive, await send({ op: 'open', source: src, zstdUrl, keepSegments: options.keepSegments }));
  } catch (err) {
    await worker.terminate();
    throw err;
  }
  return archive;
}
