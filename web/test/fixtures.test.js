// Every golden archive of the versions written today (tests/fixtures/v7 .. v10, v12 .. v15) decodes to the
// Python decoder's frames (within the documented last-bit bound), faces and polygons.
import assert from 'node:assert/strict';
import { readdirSync } from 'node:fs';
import path from 'node:path';
import { after, before, describe, test } from 'node:test';
import { DECODED_VERSIONS, openArchive } from '../src/index.js';
import {
  compareFloats, equalArrays, FIXTURES, loadReference, removeDir, runReference, tempDir,
} from '../testing/helpers.js';

const VERSIONS = DECODED_VERSIONS;
const archives = VERSIONS.flatMap((v) => {
  const dir = path.join(FIXTURES, `v${v}`);
  return readdirSync(dir).filter((n) => n.endsWith('.zarr')).sort()
    .map((n) => ({ version: v, name: n.slice(0, -5), path: path.join(dir, n), expected: path.join(dir, `${n.slice(0, -5)}.expected.npz`) }));
});

describe('golden fixtures of every decoded version', () => {
  let dir;
  before(() => {
    dir = tempDir();
    runReference(archives.map((a, i) => [a.path, path.join(dir, `ref${i}`), a.expected]), dir);
  });
  after(() => removeDir(dir));

  test('there are fixtures of every version', () => {
    for (const v of VERSIONS) assert.ok(archives.some((a) => a.version === v), `no fixture of version ${v}`);
  });

  archives.forEach((a, i) => {
    test(`v${a.version}/${a.name}`, async () => {
      const ref = loadReference(path.join(dir, `ref${i}`));
      assert.equal(ref.error, undefined, `Python refuses it: ${ref.error}`);
      const archive = await openArchive(a.path);
      assert.equal(archive.vertexCount, ref.vertices);
      assert.equal(archive.frameCount, ref.frames);
      assert.equal(archive.header.format_version, a.version);
      assert.equal(archive.vertexOrder, a.version >= 12 ? 'traversal' : 'input');
      assert.ok(equalArrays(archive.faces, ref.faces), 'faces differ from Python\'s');
      if (ref.polygons) {
        assert.ok(archive.polygons, 'no polygons');
        assert.ok(equalArrays(archive.polygons.sizes, ref.polygonSizes), 'polygon sizes differ');
        assert.ok(equalArrays(archive.polygons.corners, ref.polygonCorners), 'polygon corners differ');
      } else {
        assert.equal(archive.polygons, null);
      }
      const frames = await archive.frames(0, archive.frameCount);
      const d = compareFloats(frames, ref.frameData);
      assert.ok(d.ok, `frames differ from Python's by ${d.maxUlp} ulp (${d.differing} of ${d.count} values)`);
      const e = compareFloats(frames, ref.expectedData);
      assert.ok(e.ok, `frames differ from the golden ones by ${e.maxUlp} ulp`);
      // One frame at a time gives the same values as the whole run.
      for (const f of [0, archive.frameCount - 1, Math.floor(archive.frameCount / 2)]) {
        const one = await archive.frame(f);
        const stride = 3 * archive.vertexCount;
        assert.ok(equalArrays(one, frames.subarray(f * stride, (f + 1) * stride)), `frame ${f} alone differs`);
      }
      if (d.differing) console.log(`# v${a.version}/${a.name}: ${d.differing} of ${d.count} values differ from Python's, by at most ${d.maxUlp} ulp (${d.maxAbs})`);
    });
  });
});
