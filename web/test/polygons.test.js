// Polygons at scale (no shared data set has any): a generated animation of quads, pentagons,
// hexagons and triangles, half of them starting at a random corner (web/tools/polygon_sample.py),
// compressed as format version 9 and, in temporal segments, 10; the JS decoder gives the Python
// decoder's polygons, faces and frames.
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import path from 'node:path';
import { after, before, describe, test } from 'node:test';
import { openArchive } from '../src/index.js';
import {
  coddyac, compareFloats, equalArrays, loadReference, python, REPO, removeDir, runReference, tempDir, WEB,
} from '../testing/helpers.js';

describe('a generated mesh of polygons', () => {
  let dir;
  const cases = [];
  before(() => {
    dir = tempDir();
    const npz = path.join(dir, 'polygons.npz');
    execFileSync(python(), [path.join(WEB, 'tools', 'polygon_sample.py'), npz, '--cells', '120', '--frames', '60'],
      { stdio: ['ignore', 'ignore', 'inherit'], env: { ...process.env, PYTHONPATH: REPO } });
    for (const [label, args, version] of [['v9', ['--target-kg', '0.3'], 9], ['v10', ['--target-kg', '0.3', '--segment-frames', '25'], 10]]) {
      const archive = path.join(dir, `${label}.zarr`);
      execFileSync(coddyac(), ['compress', npz, archive, ...args, '--quiet'], { stdio: ['ignore', 'ignore', 'pipe'] });
      cases.push({ label, archive, version, prefix: path.join(dir, label) });
    }
    runReference(cases.map((c) => [c.archive, c.prefix]), dir);
  });
  after(() => removeDir(dir));

  test('versions 9 and 10', async (t) => {
    for (const c of cases) {
      await t.test(c.label, async () => {
        const ref = loadReference(c.prefix);
        assert.equal(ref.error, undefined, ref.error);
        const archive = await openArchive(c.archive);
        assert.equal(archive.header.format_version, c.version);
        assert.ok(equalArrays(archive.faces, ref.faces), 'faces differ');
        assert.ok(equalArrays(archive.polygons.sizes, ref.polygonSizes), 'polygon sizes differ');
        assert.ok(equalArrays(archive.polygons.corners, ref.polygonCorners), 'polygon corners differ');
        const d = compareFloats(await archive.frames(0, archive.frameCount), ref.frameData);
        assert.ok(d.ok, `frames differ by ${d.maxUlp} ulp (${d.differing} of ${d.count})`);
      });
    }
  });
});
