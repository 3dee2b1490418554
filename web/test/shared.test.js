// The shared data sets (../shared/data/NAME/NAME.npz beside the repository, or $CODDYAC_SHARED_DATA), each
// compressed at two error targets (coddyac compress --target-kg 1.0 and 0.3) into a temp dir,
// decode to the Python decoder's frames and faces. $CODDYAC_WEB_DATASETS (comma-separated
// names) picks some of them; $CODDYAC_WEB_SEGMENT_FRAMES (default 100) also writes each set of
// more frames than that as temporal segments (format version 8) at KG 0.3.
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { existsSync, readdirSync } from 'node:fs';
import path from 'node:path';
import { after, before, describe, test } from 'node:test';
import { openArchive } from '../src/index.js';
import {
  coddyac, compareFloats, equalArrays, loadReference, python, removeDir, REPO, runReference, tempDir,
} from '../testing/helpers.js';

const ROOT = process.env.CODDYAC_SHARED_DATA || path.join(REPO, '..', 'shared', 'data');
const wanted = process.env.CODDYAC_WEB_DATASETS ? process.env.CODDYAC_WEB_DATASETS.split(',').map((s) => s.trim()).filter(Boolean) : null;
const segmentFrames = Number(process.env.CODDYAC_WEB_SEGMENT_FRAMES || 100);
const present = existsSync(ROOT) ? readdirSync(ROOT).filter((n) => existsSync(path.join(ROOT, n, `${n}.npz`))).sort() : [];
const sets = wanted ? present.filter((n) => wanted.includes(n)) : present;
const skip = sets.length ? false : `no shared data sets under ${ROOT}${wanted ? ` named ${wanted.join(', ')}` : ''} ` +
  '(set CODDYAC_SHARED_DATA to the folder holding NAME/NAME.npz)';

function frameCount(npz) {
  const out = execFileSync(python(), ['-c', 'import numpy as np, sys; print(np.load(sys.argv[1], mmap_mode="r")["vertices"].shape[0])', npz]);
  return Number(String(out).trim());
}

describe('shared data sets', { skip }, () => {
  let dir;
  const cases = [];
  before(() => {
    dir = tempDir();
    for (const name of sets) {
      const npz = path.join(ROOT, name, `${name}.npz`);
      const variants = [['kg1.0', ['--target-kg', '1.0']], ['kg0.3', ['--target-kg', '0.3']]];
      if (segmentFrames > 0 && frameCount(npz) > segmentFrames) {
        variants.push([`kg0.3-seg${segmentFrames}`, ['--target-kg', '0.3', '--segment-frames', String(segmentFrames)]]);
      }
      for (const [label, args] of variants) {
        const archive = path.join(dir, `${name}-${label}.zarr`);
        execFileSync(coddyac(), ['compress', npz, archive, ...args], { stdio: ['ignore', 'ignore', 'pipe'] });
        cases.push({ name: `${name} ${label}`, archive, prefix: path.join(dir, `${name}-${label}`) });
      }
    }
    runReference(cases.map((c) => [c.archive, c.prefix]), dir);
  });
  after(() => removeDir(dir));

  test('every archive decodes to the Python decoder\'s frames and faces', async (t) => {
    for (const c of cases) {
      await t.test(c.name, async () => {
        const ref = loadReference(c.prefix);
        assert.equal(ref.error, undefined, `Python refuses it: ${ref.error}`);
        const archive = await openArchive(c.archive);
        assert.ok(equalArrays(archive.faces, ref.faces), 'faces differ');
        const frames = await archive.frames(0, archive.frameCount);
        const d = compareFloats(frames, ref.frameData);
        assert.ok(d.ok, `frames differ by ${d.maxUlp} ulp (${d.differing} of ${d.count} values)`);
        console.log(`# ${c.name}: format ${archive.header.format_version}, ${archive.segments.length} segment(s), ` +
          `${d.differing} of ${d.count} values differ from Python's (at most ${d.maxUlp} ulp, ${d.maxAbs})`);
      });
    }
  });
});
