// Streaming: an archive served over HTTP is read key by key; opening reads the header, the
// streams and the patches' metadata only, and each temporal segment's patch chunks are fetched
// when a frame in it is first asked for (then kept). Also: file: URLs and store objects.
import assert from 'node:assert/strict';
import { readFile } from 'node:fs/promises';
import http from 'node:http';
import path from 'node:path';
import { pathToFileURL } from 'node:url';
import { after, before, describe, test } from 'node:test';
import { openArchive } from '../src/index.js';
import { equalArrays, FIXTURES } from '../testing/helpers.js';

describe('streaming over HTTP', () => {
  let server;
  let base;
  const requests = [];
  before(async () => {
    server = http.createServer(async (req, res) => {
      const key = decodeURIComponent(new URL(req.url, 'http://x').pathname).replace(/^\/+/, '');
      requests.push(key);
      const file = path.join(FIXTURES, ...key.split('/'));
      if (!file.startsWith(FIXTURES)) { res.writeHead(403).end(); return; }
      try {
        const body = await readFile(file);
        res.writeHead(200, { 'content-type': 'application/octet-stream' }).end(body);
      } catch {
        res.writeHead(404).end();
      }
    });
    await new Promise((resolve) => server.listen(0, '127.0.0.1', resolve));
    base = `http://127.0.0.1:${server.address().port}`;
  });
  after(() => new Promise((resolve) => server.close(resolve)));

  test('a segmented archive: each segment\'s patches fetched when a frame of it is asked for', async () => {
    requests.length = 0;
    const archive = await openArchive(`${base}/v8/segments-patches.zarr`);
    const prefix = 'v8/segments-patches.zarr/';
    const opened = requests.map((k) => k.slice(prefix.length));
    assert.deepEqual(opened.sort(), ['patches/zarr.json', 'streams/c/0', 'streams/zarr.json', 'zarr.json']);
    const segs = archive.header.segments;
    assert.ok(segs.length >= 2);
    const rowsOf = (k) => {
      const first = segs.slice(0, k).reduce((a, s) => a + s.patches, 0);
      return Array.from({ length: segs[k].patches }, (_, i) => `patches/c/${first + i}/0`);
    };
    requests.length = 0;
    const f0 = await archive.frame(0);
    assert.deepEqual(requests.map((k) => k.slice(prefix.length)).sort(), rowsOf(0).sort());
    requests.length = 0;
    await archive.frame(1);
    assert.deepEqual(requests, [], 'segment 0 is kept decoded');
    requests.length = 0;
    const last = archive.frameCount - 1;
    const fl = await archive.frame(last);
    assert.deepEqual(requests.map((k) => k.slice(prefix.length)).sort(), rowsOf(segs.length - 1).sort());
    // The same frames as read from the files.
    const local = await openArchive(path.join(FIXTURES, 'v8', 'segments-patches.zarr'));
    assert.ok(equalArrays(f0, await local.frame(0)));
    assert.ok(equalArrays(fl, await local.frame(last)));
  });

  test('a missing archive over HTTP is an IncompleteArchiveError', async () => {
    await assert.rejects(openArchive(`${base}/v7/no-such.zarr`), { name: 'IncompleteArchiveError' });
  });
});

test('file: URLs and store objects open like paths', async () => {
  const p = path.join(FIXTURES, 'v9', 'quads.zarr');
  const byPath = await openArchive(p);
  const byUrl = await openArchive(pathToFileURL(p));
  const keys = [];
  const byStore = await openArchive({
    label: 'memory',
    async get(key) {
      keys.push(key);
      try { return new Uint8Array(await readFile(path.join(p, ...key.split('/')))); } catch { return null; }
    },
  });
  const f = await byPath.frames(0, byPath.frameCount);
  assert.ok(equalArrays(f, await byUrl.frames(0, byUrl.frameCount)));
  assert.ok(equalArrays(f, await byStore.frames(0, byStore.frameCount)));
  assert.ok(keys.includes('zarr.json'));
  assert.equal(byPath.frameCount * 3 * byPath.vertexCount, f.length);
  assert.ok(byPath.polygons && byPath.polygons.sizes.length === byPath.header.polygons);
});

test('frame ranges are checked', async () => {
  const a = await openArchive(path.join(FIXTURES, 'v7', 'cells.zarr'));
  await assert.rejects(a.frame(-1), RangeError);
  await assert.rejects(a.frame(a.frameCount), RangeError);
  await assert.rejects(a.frames(2, 2), RangeError);
  await assert.rejects(a.frames(0, a.frameCount + 1), RangeError);
  const all = await a.frames(0, a.frameCount);
  const stride = 3 * a.vertexCount;
  assert.ok(equalArrays(await a.frames(1, 3), all.subarray(stride, 3 * stride)));
});
