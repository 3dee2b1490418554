// JSON read the way Python's json module reads it, so that the header's checksum (CRC-32C of
// json.dumps(header, sort_keys=True, separators=(",", ":"))) can be recomputed: numbers keep
// whether they were ints or floats, and floats print as Python's repr prints them.
import { CorruptArchiveError } from './errors.js';

const WS = new Set([0x20, 0x09, 0x0a, 0x0d]);

/**
 * Parse JSON text into a tree: {t: 'o', entries: [[key, node]]}, {t: 'a', items}, {t: 'i', raw}
 * (an int), {t: 'f', value} (a float), {t: 's', value}, {t: 'b', value}, {t: 'z'} (null).
 */
export function parseTree(text, what) {
  let i = 0;
  const n = text.length;
  const bad = (msg) => { throw new CorruptArchiveError(`${what}: malformed JSON (${msg} at character ${i})`); };
  const skip = () => { while (i < n && WS.has(text.charCodeAt(i))) i++; };
  // Explicit stack rather than recursion: nesting depth is bounded by the text, not the JS stack.
  function value(depth) {
    if (depth > 512) bad('nested too deeply');
    skip();
    if (i >= n) bad('unexpected end');
    const ch = text[i];
    if (ch === '{') {
      i++;
      const entries = [];
      skip();
      if (text[i] === '}') { i++; return { t: 'o', entries }; }
      for (;;) {
        skip();
        if (text[i] !== '"') bad('expected a key');
        const key = string();
        skip();
        if (text[i] !== ':') bad("expected ':'");
        i++;
        entries.push([key, value(depth + 1)]);
        skip();
        if (text[i] === ',') { i++; continue; }
        if (text[i] === '}') { i++; return { t: 'o', entries }; }
        bad("expected ',' or '}'");
      }
    }
    if (ch === '[') {
      i++;
      const items = [];
      skip();
      if (text[i] === ']') { i++; return { t: 'a', items }; }
      for (;;) {
        items.push(value(depth + 1));
        skip();
        if (text[i] === ',') { i++; continue; }
        if (text[i] === ']') { i++; return { t: 'a', items }; }
        bad("expected ',' or ']'");
      }
    }
    if (ch === '"') return { t: 's', value: string() };
    if (text.startsWith('true', i)) { i += 4; return { t: 'b', value: true }; }
    if (text.startsWith('false', i)) { i += 5; return { t: 'b', value: false }; }
    if (text.startsWith('null', i)) { i += 4; return { t: 'z' }; }
    const m = /^-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?/.exec(text.slice(i, i + 400));
    if (!m || !m[0]) bad('unexpected character');
    i += m[0].length;
    if (m[2] === undefined && m[3] === undefined) return { t: 'i', raw: m[0] };
    const v = Number(m[0]);
    if (!Number.isFinite(v)) bad('number out of range');
    return { t: 'f', value: v };
  }
  function string() {
    i++; // opening quote
    let out = '';
    for (;;) {
      if (i >= n) bad('unterminated string');
      const c = text.charCodeAt(i);
      if (c === 0x22) { i++; return out; }
      if (c < 0x20) bad('control character in a string');
      if (c === 0x5c) {
        const e = text[i + 1];
        i += 2;
        if (e === 'u') {
          const hex = text.slice(i, i + 4);
          if (!/^[0-9a-fA-F]{4}$/.test(hex)) bad('bad \\u escape');
          out += String.fromCharCode(parseInt(hex, 16));
          i += 4;
        } else {
          const map = { '"': '"', '\\': '\\', '/': '/', b: '\b', f: '\f', n: '\n', r: '\r', t: '\t' };
          if (!(e in map)) bad('bad escape');
          out += map[e];
        }
      } else {
        out += text[i];
        i++;
      }
    }
  }
  const tree = value(0);
  skip();
  if (i !== n) bad('trailing characters');
  return tree;
}

/** The plain JS value of a tree (ints as Numbers; objects keep the last of repeated keys). */
export function plain(node) {
  switch (node.t) {
    case 'o': {
      const o = {};
      for (const [k, v] of node.entries) o[k] = plain(v);
      return o;
    }
    case 'a': return node.items.map(plain);
    case 'i': return Number(node.raw);
    case 'f': return node.value;
    case 's': case 'b': return node.value;
    default: return null;
  }
}

/** Python's repr of a float. */
export function pyFloat(x) {
  if (x === 0) return Object.is(x, -0) ? '-0.0' : '0.0';
  const sign = x < 0 ? '-' : '';
  const [mant, expText] = Math.abs(x).toExponential().split('e');
  const digits = mant.replace('.', '');
  const e = Number(expText);
  if (e >= -4 && e < 16) {
    if (e < 0) return `${sign}0.${'0'.repeat(-e - 1)}${digits}`;
    if (digits.length <= e + 1) return `${sign}${digits}${'0'.repeat(e + 1 - digits.length)}.0`;
    return `${sign}${digits.slice(0, e + 1)}.${digits.slice(e + 1)}`;
  }
  const m = digits.length > 1 ? `${digits[0]}.${digits.slice(1)}` : digits;
  const ae = Math.abs(e);
  return `${sign}${m}e${e < 0 ? '-' : '+'}${ae < 10 ? '0' : ''}${ae}`;
}

function pyString(s) {
  let out = '"';
  for (let k = 0; k < s.length; k++) {
    const c = s.charCodeAt(k);
    if (c === 0x22) out += '\\"';
    else if (c === 0x5c) out += '\\\\';
    else if (c === 0x0a) out += '\\n';
    else if (c === 0x0d) out += '\\r';
    else if (c === 0x09) out += '\\t';
    else if (c === 0x08) out += '\\b';
    else if (c === 0x0c) out += '\\f';
    else if (c < 0x20 || c > 0x7f) out += `\\u${c.toString(16).padStart(4, '0')}`;
    else out += s[k];
  }
  return `${out}"`;
}

/** json.dumps(value, sort_keys=True, separators=(",", ":")) of a tree, without `skipKey` at the top. */
export function canonical(node, skipKey = null) {
  switch (node.t) {
    case 'o': {
      const last = new Map();
      for (const [k, v] of node.entries) if (k !== skipKey) last.set(k, v);
      const keys = [...last.keys()].sort((a, b) => (a < b ? -1 : a > b ? 1 : 0));
      return `{${keys.map((k) => `${pyString(k)}:${canonical(last.get(k))}`).join(',')}}`;
    }
    case 'a': return `[${node.items.map((v) => canonical(v)).join(',')}]`;
    case 'i': return BigInt(node.raw).toString();
    case 'f': return pyFloat(node.value);
    case 's': return pyString(node.value);
    case 'b': return node.value ? 'true' : 'false';
    default: return 'null';
  }
}

/** The node of key `key` of an object node (the last one), or undefined. */
export function member(node, key) {
  if (!node || node.t !== 'o') return undefined;
  let found;
  for (const [k, v] of node.entries) if (k === key) found = v;
  return found;
}
