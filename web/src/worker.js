// The decoder's side of openArchiveInWorker (client.js): runs in a module Web Worker (browser)
// or a worker_threads Worker (node), opens one archive and answers requests for frames, so that
// decoding never blocks the page. Messages: {id, op: 'open', source, zstdUrl?},
// {id, op: 'frames', a, b}, {id, op: 'prefetch', a, b}; answers {id, result} or {id, error}.
import { openArchive } from './archive.js';
import { setZstd } from './zarr.js';

const inBrowser = typeof self !== 'undefined' && typeof self.postMessage === 'function' && typeof window === 'undefined';
const port = inBrowser ? self : (await import('node:worker_threads')).parentPort;

let archive = null;

function reply(message, transfer = []) {
  port.postMessage(message, transfer);
}

async function handle(m) {
  if (m.op === 'open') {
    if (m.zstdUrl) setZstd((await import(m.zstdUrl)).decompress);
    archive = await openArchive(m.source, { keepSegments: m.keepSegments });
    const faces = archive.faces.slice();
    const polygons = archive.polygons && { sizes: archive.polygons.sizes.slice(), corners: archive.polygons.corners.slice() };
    const info = {
      vertexCount: archive.vertexCount, frameCount: archive.frameCount, triangleCount: archive.triangleCount,
      fps: archive.fps, header: archive.header, description: archive.description, faces, polygons,
      segmentRanges: archive.segmentRanges,
    };
    const transfer = [faces.buffer];
    if (polygons) transfer.push(polygons.sizes.buffer, polygons.corners.buffer);
    return [info, transfer];
  }
  if (!archive) throw new Error('no archive open in this worker');
  if (m.op === 'frames') {
    const frames = await archive.frames(m.a, m.b);
    return [frames, [frames.buffer]];
  }
  if (m.op === 'prefetch') {
    await archive.prefetch(m.a, m.b);
    return [null, []];
  }
  throw new Error(`unknown request ${m.op}`);
}

const onMessage = async (event) => {
  const m = inBrowser ? event.data : event;
  try {
    const [result, transfer] = await handle(m);
    reply({ id: m.id, result }, transfer);
  } catch (err) {
    reply({ id: m.id, error: { name: err && err.name, message: String(err && err.message) } });
  }
};

if (inBrowser) self.onmessage = onMessage;
else port.on('message', onMessage);
