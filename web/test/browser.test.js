// The decoder in a browser: headless Chromium (Debian's `chromium`, or $CODDYAC_CHROMIUM) loads
// a page from a loopback server that imports src/index.js (fzstd through an import map) and
// decodes every golden fixture of the decoded versions (7 to 10, 12 to 15) over HTTP; each frame sequence, face list
// and polygon list must hash as node's decoding of the same archive does. Skipped without
// Chromium. Each is decoded on the page and again in a module Web Worker (openArchiveInWorker).
import assert from 'node:assert/strict';
import { execFileSync, spawn } from 'node:child_process';
import { readdirSync } from 'node:fs';
import { readFile } from 'node:fs/promises';
import http from 'node:http';
import path from 'node:path';
import { after, before, describe, test } from 'node:test';
import { DECODED_VERSIONS, openArchive } from '../src/index.js';
import { FIXTURES, removeDir, tempDir, WEB } from '../testing/helpers.js';

function chromium() {
  if (process.env.CODDYAC_CHROMIUM) return process.env.CODDYAC_CHROMIUM;
  for (const name of ['chromium', 'chromium-browser', 'google-chrome']) {
    try {
      return execFileSync('which', [name]).toString().trim();
    } catch { /* not there */ }
  }
  return null;
}

const browser = chromium();
const archives = DECODED_VERSIONS.flatMap((v) => readdirSync(path.join(FIXTURES, `v${v}`)).filter((n) => n.endsWith('.zarr')).sort()
  .map((n) => `v${v}/${n}`));

// The same digest in the page and here: FNV-style over the 32-bit words of every array.
const DIGEST = `function digest(arrays) {
  let h = 2166136261 >>> 0;
  for (const a of arrays) {
    const u = new Uint32Array(a.buffer, a.byteOffset, a.length);
    for (let i = 0; i < u.length; i++) h = Math.imul(h ^ u[i], 16777619) >>> 0;
    h = Math.imul(h ^ a.length, 16777619) >>> 0;
  }
  return h;
}`;
// eslint-disable-next-line no-new-func
const digest = new Function(`${DIGEST}; return digest;`)();

function page(list) {
  return `<!doctype html><meta charset="utf-8"><title>coddyac-web test</title>
<script type="importmap">{"imports": {"fzstd": "/web/node_modules/fzstd/esm/index.mjs"}}</script>
<script type="module">
import { openArchive, openArchiveInWorker } from '/web/src/index.js';
${DIGEST}
const results = {};
for (const name of ${JSON.stringify(list)}) {
  try {
    const a = await openArchive('/fixtures/' + name);
    const frames = await a.frames(0, a.frameCount);
    const parts = [frames, a.faces];
    if (a.polygons) parts.push(a.polygons.sizes, a.polygons.corners);
    results[name] = digest(parts);
  } catch (e) {
    results[name] = 'error: ' + e;
  }
}
for (const name of ${JSON.stringify(list)}) {
  try {
    const a = await openArchiveInWorker('/fixtures/' + name);
    const frames = await a.frames(0, a.frameCount);
    const parts = [frames, a.faces];
    if (a.polygons) parts.push(a.polygons.sizes, a.polygons.corners);
    results['worker ' + name] = digest(parts);
    a.close();
  } catch (e) {
    results['worker ' + name] = 'error: ' + e;
  }
}
await fetch('/result', { method: 'POST', body: JSON.stringify(results) });
</script>`;
}

describe('in headless Chromium', { skip: browser ? false : 'no chromium (set CODDYAC_CHROMIUM)' }, () => {
  let server;
  let base;
  let posted;
  let resolvePosted;
  before(async () => {
    const roots = { '/web/': WEB, '/fixtures/': FIXTURES };
    server = http.createServer(async (req, res) => {
      const url = decodeURIComponent(new URL(req.url, 'http://x').pathname);
      if (req.method === 'POST' && url === '/result') {
        let body = '';
        req.on('data', (c) => { body += c; });
        req.on('end', () => { res.end(); resolvePosted(body); });
        return;
      }
      if (url === '/') { res.writeHead(200, { 'content-type': 'text/html' }).end(page(archives)); return; }
      for (const [prefix, dir] of Object.entries(roots)) {
        if (!url.startsWith(prefix)) continue;
        const file = path.join(dir, url.slice(prefix.length));
        if (!file.startsWith(dir)) break;
        try {
          const body = await readFile(file);
          const type = /\.m?js$/.test(file) ? 'text/javascript' : 'application/octet-stream';
          res.writeHead(200, { 'content-type': type }).end(body);
        } catch {
          res.writeHead(404).end();
        }
        return;
      }
      res.writeHead(404).end();
    });
    await new Promise((resolve) => server.listen(0, '127.0.0.1', resolve));
    base = `http://127.0.0.1:${server.address().port}/`;
  });
  const profiles = [];
  after(async () => {
    await new Promise((resolve) => server.close(resolve));
    // Chromium's helper processes write into its profile for a moment after it is ended.
    await new Promise((resolve) => setTimeout(resolve, 1500));
    for (const profile of profiles) {
      try {
        removeDir(profile);
      } catch (err) {
        console.log(`# could not remove the browser profile ${profile}: ${err.message}`);
      }
    }
  });

  async function runPage() {
    posted = new Promise((resolve) => { resolvePosted = resolve; });
    const profile = tempDir('coddyac-web-chromium-');
    const child = spawn(browser, ['--headless', '--no-sandbox', '--disable-gpu', '--no-first-run', `--user-data-dir=${profile}`,
      '--remote-debugging-port=0', base], { stdio: 'ignore' });
    let timer;
    try {
      return await Promise.race([posted, new Promise((resolve, reject) => {
        timer = setTimeout(() => reject(new Error('the page posted no results within 120 s')), 120000);
        child.once('exit', (code, signal) => reject(new Error(`chromium exited (${code ?? signal}) before the page posted its results`)));
        child.once('error', reject);
      })]);
    } finally {
      clearTimeout(timer);
      child.kill();
      await new Promise((resolve) => { if (child.exitCode !== null || child.signalCode) resolve(); else child.once('exit', resolve); });
      profiles.push(profile);
    }
  }

  test('every fixture of the decoded versions decodes as in node', { timeout: 180000 }, async () => {
    // The page posts its results (virtual time, which --dump-dom needs, stalls module workers):
    // headless Chromium is kept open by its debugging port until then, then ended. A browser that
    // fails to start (seen once under load) is given one more try.
    let body;
    try {
      body = await runPage();
    } catch (err) {
      console.log(`# chromium, first try: ${err.message}; trying again`);
      body = await runPage();
    }
    const results = JSON.parse(body);
    for (const name of archives) {
      const a = await openArchive(path.join(FIXTURES, name));
      const parts = [await a.frames(0, a.frameCount), a.faces];
      if (a.polygons) parts.push(a.polygons.sizes, a.polygons.corners);
      assert.equal(results[name], digest(parts), `${name} in Chromium`);
      assert.equal(results[`worker ${name}`], digest(parts), `${name} in a Web Worker in Chromium`);
    }
  });
});
