// Shared by the tests (kept out of test/, where node --test runs every file): the Python
// reference decoder (web/tools/reference.py) run on archives, and the comparison of frames.
import { execFileSync } from 'node:child_process';
import { existsSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

export const WEB = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');
export const REPO = path.resolve(WEB, '..');
export const FIXTURES = path.join(REPO, 'tests', 'fixtures');

/**
 * The difference the JS decoder's frames may have from the Python decoder's (docs/web.md):
 * both compute each coordinate in float64 and round it to float32 once, but numpy's matrix
 * product (BLAS) may sum the N basis terms in another order than the JS loop (measured on
 * x86-64 with numpy's OpenBLAS: no difference at all). A float64 sum's error is far below a
 * float32 unit in the last place, so the rounding can differ by at most 1 ulp, except where the
 * sum nearly cancels (a coordinate near 0): there the bound is absolute, 2^-36 of the largest
 * coordinate of the sequence.
 */
export const ULP_BOUND = 1;
export const ABSOLUTE_BOUND = 2 ** -36;

/** The Python interpreter with coddyac_batch installed. */
export function python() {
  if (process.env.CODDYAC_PYTHON) return process.env.CODDYAC_PYTHON;
  const venv = path.join(REPO, '.venv', 'bin', 'python');
  return existsSync(venv) ? venv : 'python3';
}

export function coddyac() {
  if (process.env.CODDYAC_CLI) return process.env.CODDYAC_CLI;
  const venv = path.join(REPO, '.venv', 'bin', 'coddyac');
  return existsSync(venv) ? venv : 'coddyac';
}

export function tempDir(name = 'coddyac-web-') {
  return mkdtempSync(path.join(tmpdir(), name));
}

export function removeDir(dir) {
  // Retried: a browser's helper processes may still be writing into its profile for a moment.
  rmSync(dir, { recursive: true, force: true, maxRetries: 10, retryDelay: 200 });
}

/** Run the reference decoder on [archive, prefix, expectedNpz?] items (one Python process). */
export function runReference(items, dir) {
  const list = path.join(dir, 'reference-batch.json');
  writeFileSync(list, JSON.stringify(items));
  execFileSync(python(), [path.join(WEB, 'tools', 'reference.py'), '--batch', list], {
    stdio: ['ignore', 'inherit', 'inherit'], env: { ...process.env, PYTHONPATH: REPO },
  });
}

function typed(file, Type) {
  const buf = readFileSync(file);
  const copy = new Uint8Array(buf.length);
  copy.set(buf);
  return new Type(copy.buffer, 0, buf.length / Type.BYTES_PER_ELEMENT);
}

/** What reference.py wrote at `prefix`. */
export function loadReference(prefix) {
  const info = JSON.parse(readFileSync(`${prefix}.json`, 'utf8'));
  if (info.error) return info;
  info.frameData = typed(`${prefix}.frames.f32`, Float32Array);
  info.faces = typed(`${prefix}.faces.u32`, Uint32Array);
  if (info.polygons) {
    info.polygonSizes = typed(`${prefix}.polygon_sizes.u32`, Uint32Array);
    info.polygonCorners = typed(`${prefix}.polygon_corners.u32`, Uint32Array);
  }
  if (info.expected) info.expectedData = typed(`${prefix}.expected.f32`, Float32Array);
  return info;
}

const f32 = new Float32Array(1);
const i32 = new Int32Array(f32.buffer);
function ordered(x) {
  f32[0] = x;
  const b = i32[0];
  return b < 0 ? -2147483648 - b : b;
}

/**
 * {maxUlp, maxAbs, differing, count, worst, ok} of two float32 arrays of one length: ok when
 * every value is within ULP_BOUND ulp, or within ABSOLUTE_BOUND of the largest |value|.
 */
export function compareFloats(a, b) {
  if (a.length !== b.length) throw new Error(`lengths differ: ${a.length} and ${b.length}`);
  let largest = 0;
  for (let i = 0; i < b.length; i++) largest = Math.max(largest, Math.abs(b[i]));
  const absolute = ABSOLUTE_BOUND * largest;
  let maxUlp = 0; let maxAbs = 0; let differing = 0; let worst = -1; let ok = true;
  for (let i = 0; i < a.length; i++) {
    if (a[i] === b[i]) continue;
    if (Number.isNaN(a[i]) || Number.isNaN(b[i])) {
      return { maxUlp: Infinity, maxAbs: Infinity, differing: a.length, count: a.length, worst: i, ok: false };
    }
    differing++;
    const u = Math.abs(ordered(a[i]) - ordered(b[i]));
    const d = Math.abs(a[i] - b[i]);
    if (u > ULP_BOUND && d > absolute) ok = false;
    if (u > maxUlp) { maxUlp = u; worst = i; }
    maxAbs = Math.max(maxAbs, d);
  }
  return { maxUlp, maxAbs, differing, count: a.length, worst, ok };
}

export function equalArrays(a, b) {
  if (a.length !== b.length) return false;
  for (let i = 0; i < a.length; i++) if (a[i] !== b[i]) return false;
  return true;
}

/** Decode `archive` in a worker thread, giving up after `ms`: {error} or {faces, frames, polygons}. */
export async function decodeInWorker(archive, ms = 20000) {
  const { Worker } = await import('node:worker_threads');
  const worker = new Worker(new URL('./decode-worker.js', import.meta.url), { workerData: { path: archive } });
  try {
    return await new Promise((resolve, reject) => {
      const timer = setTimeout(() => reject(new Error(`decoding ${archive} did not finish in ${ms} ms (a hang)`)), ms);
      worker.once('message', (m) => { clearTimeout(timer); resolve(m); });
      worker.once('error', (e) => { clearTimeout(timer); reject(e); });
    });
  } finally {
    await worker.terminate();
  }
}

/** Run web/tools/mutate.py on [source, target, mutation] items (one Python process). */
export function runMutations(items, dir) {
  const list = path.join(dir, 'mutate-batch.json');
  writeFileSync(list, JSON.stringify(items));
  execFileSync(python(), [path.join(WEB, 'tools', 'mutate.py'), '--batch', list], {
    stdio: ['ignore', 'inherit', 'inherit'], env: { ...process.env, PYTHONPATH: REPO },
  });
}
