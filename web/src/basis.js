// The basis and mean of a cell (docs/FORMAT.md section 4; coddyac_batch/pca/storage.py).
import { CorruptArchiveError } from './errors.js';
import { decodeInts, INTS_PER_BYTE } from './entropy.js';

const MAX_CONTEXTS = 32;

/**
 * decode_columns: K quantized columns of R rows, as a Float64Array column-major (column j at
 * [j * R, (j + 1) * R)). ranks: each column's rank in its basis (its context, capped at 31).
 */
export function decodeColumns(stream, rows, k, what, ranks) {
  const size = 5 * k;
  if (stream.length < size) {
    throw new CorruptArchiveError(`stream '${what}': ${stream.length} bytes, shorter than its ${size}-byte header`);
  }
  const view = new DataView(stream.buffer, stream.byteOffset, stream.length);
  const steps = new Float64Array(k);
  const orders = new Uint8Array(k);
  for (let j = 0; j < k; j++) {
    steps[j] = view.getFloat32(5 * j, true);
    orders[j] = stream[5 * j + 4];
    if (orders[j] > 2 || !Number.isFinite(steps[j]) || !(steps[j] > 0)) {
      throw new CorruptArchiveError(`stream '${what}': bad column step or predictor`);
    }
  }
  if (rows * k > INTS_PER_BYTE * (stream.length - size)) {
    throw new CorruptArchiveError(`stream '${what}': ${stream.length - size} bytes cannot hold ${k} columns of ${rows} rows`);
  }
  const contexts = new Int32Array(rows * k);
  for (let j = 0; j < k; j++) contexts.fill(Math.min(ranks[j], MAX_CONTEXTS - 1), j * rows, (j + 1) * rows);
  const values = decodeInts(stream.subarray(size), contexts, MAX_CONTEXTS, `int stream ('${what}')`);
  const out = new Float64Array(rows * k);
  const frames = rows / 3;
  for (let j = 0; j < k; j++) {
    const base = j * rows;
    const order = orders[j];
    // Running sums of the residuals per coordinate (exact integers), then times the step.
    for (let c = 0; c < 3; c++) {
      let q1 = 0; let d1 = 0;
      for (let f = 0; f < frames; f++) {
        const r = values[base + 3 * f + c];
        let q;
        if (order === 0 || (order === 2 && f === 0) || (order === 1 && f === 0)) q = r;
        else if (order === 1) q = q1 + r;
        else {
          // order 2: r[1] is a first difference, r[2:] second differences.
          d1 = f === 1 ? r : d1 + r;
          q = q1 + d1;
        }
        if (!(Math.abs(q) < 2 ** 53)) throw new CorruptArchiveError(`stream '${what}': a value beyond 2^53`);
        out[base + 3 * f + c] = q * steps[j];
        q1 = q;
      }
    }
  }
  return out;
}
