// The basis codecs and predictors the two profiles leave out (float32 bases, float64 bases with
// a mean, each predictor), written by web/tools/codec_variants.py from the built-in sample
// animation (coddyac sample), some with several patches, cells or segments: the JS decoder gives the
// Python decoder's frames and faces. Needs no shared data.
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import path from 'node:path';
import { after, before, describe, test } from 'node:test';
import { openArchive } from '../src/index.js';
import {
  coddyac, compareFloats, equalArrays, loadReference, python, REPO, removeDir, runReference, tempDir, WEB,
} from '../testing/helpers.js';

const VARIANTS = [
  ['float32', '1', 'weighted-parallelogram', []],
  ['float32', '0', 'parallelogram', []],
  ['float64', '1', 'multi-parallelogram', ['--patch-vertices', '700']],
  ['quantized', '0', 'parallelogram', ['--patch-vertices', '500', '--segment-frames', '40']],
  ['quantized', '1', 'weighted-parallelogram', ['--patch-vertices', '400', '--max-cells', '8']],
];

describe('basis codecs and predictors', () => {
  let dir;
  const cases = [];
  before(() => {
    dir = tempDir();
    const npz = path.join(dir, 'sample.npz');
    execFileSync(coddyac(), ['sample', npz], { stdio: ['ignore', 'ignore', 'pipe'] });
    VARIANTS.forEach(([codec, mean, predictor, extra], i) => {
      const archive = path.join(dir, `v${i}.zarr`);
      execFileSync(python(), [path.join(WEB, 'tools', 'codec_variants.py'), npz, archive, codec, mean, predictor,
        '--target-kg', '0.5', ...extra], { stdio: ['ignore', 'ignore', 'pipe'], env: { ...process.env, PYTHONPATH: REPO } });
      cases.push({ name: `${codec} mean=${mean} ${predictor} ${extra.join(' ')}`.trim(), archive, prefix: path.join(dir, `v${i}`), codec, predictor });
    });
    runReference(cases.map((c) => [c.archive, c.prefix]), dir);
  });
  after(() => removeDir(dir));

  test('each variant', async (t) => {
    for (const c of cases) {
      await t.test(c.name, async () => {
        const ref = loadReference(c.prefix);
        assert.equal(ref.error, undefined, ref.error);
        const archive = await openArchive(c.archive);
        assert.equal(archive.header.basis_codec, c.codec);
        // (The encoder may write multi-parallelogram where the weighted one codes no smaller.)
        const views = archive.header.segments || [archive.header];
        const predictors = [...new Set(views.map((s) => s.predictor))];
        const cells = views.reduce((a, s) => a + s.cells.length, 0);
        assert.ok(equalArrays(archive.faces, ref.faces), 'faces differ');
        const d = compareFloats(await archive.frames(0, archive.frameCount), ref.frameData);
        assert.ok(d.ok, `frames differ by ${d.maxUlp} ulp (${d.differing} of ${d.count})`);
        console.log(`# ${c.name}: format ${archive.header.format_version}, ${archive.header.patches} patches, ${cells} cells, ` +
          `predictors ${predictors.join(', ')}, ` +
          `${d.differing} of ${d.count} values differ from Python's`);
      });
    }
  });
});
