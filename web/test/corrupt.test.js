// Truncated and corrupted archives give a FormatError naming what is wrong, never a hang and
// never wrong frames: (1) damage the checksums catch (flipped and cut chunk files, missing
// chunks, a cut zarr.json); (2) damage under repaired checksums (web/tools/mutate.py), where
// the JS decoder must refuse what the Python decoder refuses and give its frames where it
// decodes; (3) the versions it does not decode, refused with the Python command to use.
import assert from 'node:assert/strict';
import { cpSync, readdirSync, readFileSync, rmSync, statSync, writeFileSync } from 'node:fs';
import path from 'node:path';
import { after, before, describe, test } from 'node:test';
import {
  CorruptArchiveError, DECODED_VERSIONS, FormatError, IncompleteArchiveError, openArchive, UnsupportedVersionError,
} from '../src/index.js';
import {
  compareFloats, decodeInWorker, equalArrays, FIXTURES, loadReference, removeDir, runMutations, runReference,
  tempDir,
} from '../testing/helpers.js';

const DECODED = DECODED_VERSIONS;
const fixtures = DECODED.flatMap((v) => readdirSync(path.join(FIXTURES, `v${v}`)).filter((n) => n.endsWith('.zarr')).sort()
  .map((n) => ({ version: v, name: `v${v}/${n.slice(0, -5)}`, path: path.join(FIXTURES, `v${v}`, n) })));
const PER_FIXTURE = Number(process.env.CODDYAC_WEB_MUTATIONS || 24);

async function decodeAll(p) {
  const archive = await openArchive(p);
  return archive.frames(0, archive.frameCount);
}

async function rejects(p, Kind, pattern) {
  await assert.rejects(decodeAll(p), (err) => {
    assert.ok(err instanceof Kind, `expected a ${Kind.name}, got ${err && err.name}: ${err && err.message}`);
    if (pattern) assert.match(err.message, pattern);
    return true;
  });
}

function patchChunks(p) {
  const base = path.join(p, 'patches', 'c');
  return readdirSync(base).flatMap((row) => readdirSync(path.join(base, row)).map((j) => path.join(base, row, j)));
}

let rng = 12345;
function random(n) {
  rng = (rng * 1103515245 + 12345) % 2147483648;
  return rng % n;
}

describe('damage the checksums catch', () => {
  let dir;
  before(() => { dir = tempDir(); });
  after(() => removeDir(dir));

  fixtures.forEach((f, i) => {
    test(f.name, async () => {
      const copy = (label) => {
        const target = path.join(dir, `${i}-${label}.zarr`);
        rmSync(target, { recursive: true, force: true });
        cpSync(f.path, target, { recursive: true });
        return target;
      };
      let p = copy('no-root');
      rmSync(path.join(p, 'zarr.json'));
      await rejects(p, IncompleteArchiveError, /zarr\.json/);

      p = copy('cut-root');
      const root = readFileSync(path.join(p, 'zarr.json'));
      for (const keep of [0, 1, Math.floor(root.length / 3), root.length - 1]) {
        writeFileSync(path.join(p, 'zarr.json'), root.subarray(0, keep));
        await rejects(p, CorruptArchiveError, /malformed JSON|not UTF-8/);
      }
      writeFileSync(path.join(p, 'zarr.json'), Buffer.from(root.toString().replace('"vertices": ', '"vertices": 1')));
      await rejects(p, CorruptArchiveError, /checksum/);

      const streams = path.join('streams', 'c', '0');
      p = copy('streams');
      const chunk = readFileSync(path.join(p, streams));
      for (const at of [0, Math.floor(chunk.length / 2), chunk.length - 1]) {
        const bad = Buffer.from(chunk);
        bad[at] ^= 0x10;
        writeFileSync(path.join(p, streams), bad);
        await rejects(p, CorruptArchiveError, /checksum/);
      }
      writeFileSync(path.join(p, streams), chunk.subarray(0, chunk.length - 5));
      await rejects(p, CorruptArchiveError, /checksum/);
      writeFileSync(path.join(p, streams), chunk.subarray(0, 2));
      await rejects(p, CorruptArchiveError, /checksum/);
      rmSync(path.join(p, streams));
      await rejects(p, IncompleteArchiveError, /missing/);

      p = copy('patches');
      for (const file of patchChunks(p)) {
        const original = readFileSync(file);
        const bad = Buffer.from(original);
        bad[Math.floor(bad.length / 2)] ^= 0x01;
        writeFileSync(file, bad);
        await rejects(p, CorruptArchiveError, /checksum/);
        writeFileSync(file, original.subarray(0, original.length - 3));
        await rejects(p, CorruptArchiveError, /checksum/);
        rmSync(file);
        await rejects(p, IncompleteArchiveError, /missing/);
        writeFileSync(file, original);
      }
      assert.ok((await decodeAll(p)).length > 0);
      rmSync(path.join(p, 'patches', 'zarr.json'));
      await rejects(p, IncompleteArchiveError, /patches/);
    });
  });
});

describe('damage under repaired checksums: the Python decoder\'s answer, never a hang', () => {
  let dir;
  const cases = [];
  before(() => {
    dir = tempDir();
    const items = [];
    fixtures.forEach((f, i) => {
      const header = JSON.parse(readFileSync(path.join(f.path, 'zarr.json'), 'utf8')).attributes.coddyac;
      const streamBytes = statSync(path.join(f.path, 'streams', 'c', '0')).size - 4;
      const rows = readdirSync(path.join(f.path, 'patches', 'c')).length;
      const mutations = [];
      for (let k = 0; k < PER_FIXTURE; k++) {
        const xor = 1 << random(8);
        if (k % 3 === 2) mutations.push({ kind: 'patch', row: random(rows), offset: random(400), xor });
        else mutations.push({ kind: 'stream', offset: random(streamBytes), xor });
      }
      // Every stream's first and last bytes (their headers and flushes).
      for (const [offset, length] of Object.values(header.streams)) {
        if (length) {
          mutations.push({ kind: 'stream', offset, xor: 0x01 });
          mutations.push({ kind: 'stream', offset: offset + length - 1, xor: 0x80 });
        }
      }
      for (const length of [0, 1, Math.floor(streamBytes / 2), streamBytes - 1]) mutations.push({ kind: 'truncate_stream', length });
      const { frames, vertices, triangles, basis_size: n, patches } = header;
      for (const [field, value] of [['frames', frames + 1], ['frames', 2 * frames], ['frames', 10 ** 9], ['vertices', vertices + 1],
        ['vertices', 10 ** 9], ['triangles', triangles + 1], ['triangles', 0], ['basis_size', n + 1], ['patches', patches + 1],
        ['format_version', 11], ['format_version', 12], ['format_version', 16], ['vertex_order', 'input'],
        ['mean', !header.mean], ['predictor', 'parallelogram'],
        ['chunk_vertices', (header.chunk_vertices || 64) + 7], ['polygons', (header.polygons || 1) + 1]]) {
        mutations.push({ kind: 'header', field, value });
      }
      mutations.forEach((m, k) => {
        const target = path.join(dir, `m${i}-${k}.zarr`);
        items.push([f.path, target, m]);
        cases.push({ name: `${f.name} ${JSON.stringify(m)}`, path: target, prefix: path.join(dir, `m${i}-${k}`) });
      });
    });
    runMutations(items, dir);
    runReference(cases.map((c) => [c.path, c.prefix]), dir);
  });
  after(() => removeDir(dir));

  test('each damaged archive', { timeout: 600000 }, async (t) => {
    let refused = 0;
    let decoded = 0;
    for (const c of cases) {
      // eslint-disable-next-line no-await-in-loop
      await t.test(c.name, async () => {
        const ref = loadReference(c.prefix);
        const js = await decodeInWorker(c.path);
        if (ref.error) {
          assert.ok(js.error, `Python refuses it (${ref.error}), the JS decoder gives frames`);
          assert.ok(['FormatError', 'CorruptArchiveError', 'IncompleteArchiveError', 'UnsupportedVersionError'].includes(js.error.name),
            `not a FormatError: ${js.error.name}: ${js.error.message}\n${js.error.stack}`);
          refused++;
        } else {
          assert.equal(js.error, undefined, `Python decodes it, the JS decoder refuses it: ${js.error && js.error.message}`);
          assert.ok(equalArrays(js.faces, ref.faces), 'faces differ');
          const d = compareFloats(js.frames, ref.frameData);
          assert.ok(d.ok, `frames differ by ${d.maxUlp} ulp`);
          decoded++;
        }
      });
    }
    console.log(`# ${cases.length} damaged archives: ${refused} refused by both decoders, ${decoded} decoded alike`);
  });
});

describe('versions not decoded in JavaScript', () => {
  for (const v of [1, 2, 3, 4, 5, 6, 11]) {
    const dir = path.join(FIXTURES, `v${v}`);
    const names = readdirSync(dir).filter((n) => n.endsWith('.zarr'));
    test(`v${v}: refused, naming the version and the Python command`, async () => {
      assert.ok(names.length);
      for (const n of names) {
        await assert.rejects(openArchive(path.join(dir, n)), (err) => {
          assert.ok(err instanceof UnsupportedVersionError, `${err.name}: ${err.message}`);
          assert.ok(err instanceof FormatError);
          assert.match(err.message, new RegExp(`format version ${v} is not decoded`));
          assert.match(err.message, /coddyac decompress/);
          return true;
        });
      }
    });
  }
});
