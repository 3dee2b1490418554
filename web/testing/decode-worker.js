// Decodes one archive in a worker thread (so that a test can give up on a hang): posts
// {error: {name, message}} or {faces, frames} back.
import { parentPort, workerData } from 'node:worker_threads';
import { openArchive } from '../src/index.js';

try {
  const archive = await openArchive(workerData.path);
  const frames = await archive.frames(0, archive.frameCount);
  parentPort.postMessage({ faces: archive.faces, frames, polygons: archive.polygons });
} catch (err) {
  parentPort.postMessage({ error: { name: err && err.name, message: String(err && err.message), stack: err && err.stack } });
}
