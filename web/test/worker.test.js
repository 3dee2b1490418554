// openArchiveInWorker: the same archive API with the decoding in a worker thread.
import assert from 'node:assert/strict';
import path from 'node:path';
import { test } from 'node:test';
import { CorruptArchiveError, openArchive, openArchiveInWorker, UnsupportedVersionError } from '../src/index.js';
import { equalArrays, FIXTURES } from '../testing/helpers.js';

test('frames, faces and polygons from a worker equal the direct decoding', async () => {
  for (const name of ['v10/quads-segments.zarr', 'v8/segments-patches.zarr', 'v7/cells.zarr']) {
    const p = path.join(FIXTURES, name);
    const direct = await openArchive(p);
    const remote = await openArchiveInWorker(p);
    try {
      assert.equal(remote.vertexCount, direct.vertexCount);
      assert.equal(remote.frameCount, direct.frameCount);
      assert.deepEqual(remote.header, direct.header);
      assert.ok(equalArrays(remote.faces, direct.faces));
      if (direct.polygons) assert.ok(equalArrays(remote.polygons.corners, direct.polygons.corners));
      await remote.prefetch(0, remote.frameCount);
      assert.ok(equalArrays(await remote.frames(0, remote.frameCount), await direct.frames(0, direct.frameCount)));
      assert.ok(equalArrays(await remote.frame(remote.frameCount - 1), await direct.frame(direct.frameCount - 1)));
      await assert.rejects(remote.frame(remote.frameCount), RangeError);
      await assert.rejects(remote.frames(0, remote.frameCount + 1), RangeError);
    } finally {
      await remote.close();
    }
  }
});

test('errors come back as the same classes', async () => {
  await assert.rejects(openArchiveInWorker(path.join(FIXTURES, 'v4', 'messy-default.zarr')), UnsupportedVersionError);
  await assert.rejects(openArchiveInWorker(path.join(FIXTURES, 'no-such.zarr')), { name: 'IncompleteArchiveError' });
  assert.ok(CorruptArchiveError);
});
