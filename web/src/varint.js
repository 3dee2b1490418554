// LEB128 varints of the stream headers (coddyac_batch/common/varint.py).
import { CorruptArchiveError } from './errors.js';

export const MAX_VARINT = 2 ** 40 - 1;

/** Read a canonical varint of buf at pos: [value, next position]. */
export function getVarint(buf, pos, what) {
  let v = 0;
  let scale = 1;
  let shift = 0;
  let b;
  for (;;) {
    if (pos >= buf.length) throw new CorruptArchiveError(`${what}: header truncated`);
    b = buf[pos++];
    v += (b & 0x7f) * scale;
    if (!(b & 0x80)) break;
    shift += 7;
    scale *= 128;
    if (shift > 42) throw new CorruptArchiveError(`${what}: header varint too long`);
  }
  if (v > MAX_VARINT || (shift && b === 0)) {
    throw new CorruptArchiveError(`${what}: header value ${v} out of range or not canonical`);
  }
  return [v, pos];
}
