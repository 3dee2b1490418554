#!/usr/bin/env node
// Decode speed of the JS decoder in node:
//
//   node bench/decode.js ARCHIVE [--repeats R] [--json]
//
// prints the time to the first frame (openArchive + frame(0): header, connectivity, the first
// segment's patches and bases), the time to decode every frame from a fresh open, and the
// reconstruction alone (segments decoded; frames rebuilt one at a time, and in runs of 64), in
// M vertex-frames/s
// (vertices x frames / seconds). Each timing is the median of R runs (default 3).
import { performance } from 'node:perf_hooks';
import { openArchive } from '../src/index.js';

const args = process.argv.slice(2);
const json = args.includes('--json');
const r = args.indexOf('--repeats');
const repeats = r >= 0 ? Number(args[r + 1]) : 3;
const source = args.find((a, i) => !a.startsWith('--') && (i === 0 || args[i - 1] !== '--repeats'));
if (!source) {
  console.error('usage: node bench/decode.js ARCHIVE [--repeats R] [--json]');
  process.exit(2);
}

const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];

async function firstFrame() {
  const t0 = performance.now();
  const archive = await openArchive(source);
  const t1 = performance.now();
  await archive.frame(0);
  const t2 = performance.now();
  return { open: (t1 - t0) / 1000, first: (t2 - t0) / 1000, archive };
}

async function everyFrame() {
  const t0 = performance.now();
  const archive = await openArchive(source);
  for (let f = 0; f < archive.frameCount; f++) await archive.frame(f);
  return (performance.now() - t0) / 1000;
}

async function reconstruction(archive) {
  await archive.prefetch(0, archive.frameCount);
  const t0 = performance.now();
  for (let f = 0; f < archive.frameCount; f++) await archive.frame(f);
  return (performance.now() - t0) / 1000;
}

async function rangeReconstruction(archive) {
  await archive.prefetch(0, archive.frameCount);
  const t0 = performance.now();
  // In runs of at most 64 frames, as a player filling a buffer would ask.
  for (let f = 0; f < archive.frameCount; f += 64) await archive.frames(f, Math.min(archive.frameCount, f + 64));
  return (performance.now() - t0) / 1000;
}

const opens = []; const firsts = []; const wholes = []; const rebuilds = []; const ranges = [];
let archive;
for (let i = 0; i < repeats; i++) {
  const first = await firstFrame();
  opens.push(first.open);
  firsts.push(first.first);
  archive = first.archive;
  wholes.push(await everyFrame());
  rebuilds.push(await reconstruction(archive));
  ranges.push(await rangeReconstruction(archive));
}
const vf = archive.vertexCount * archive.frameCount;
const result = {
  archive: source,
  format_version: archive.header.format_version,
  vertices: archive.vertexCount,
  frames: archive.frameCount,
  segments: archive.segments.length,
  patches: archive.header.patches,
  basis_size: archive.header.basis_size,
  node: process.version,
  open_s: median(opens),
  first_frame_s: median(firsts),
  all_frames_s: median(wholes),
  all_frames_mvf_s: vf / median(wholes) / 1e6,
  reconstruction_s: median(rebuilds),
  reconstruction_mvf_s: vf / median(rebuilds) / 1e6,
  range_reconstruction_s: median(ranges),
  range_reconstruction_mvf_s: vf / median(ranges) / 1e6,
  repeats,
};
if (json) {
  console.log(JSON.stringify(result));
} else {
  console.log(`${source}: format ${result.format_version}, ${result.vertices} vertices x ${result.frames} frames, ` +
    `${result.segments} segment(s), ${result.patches} patches, N <= ${result.basis_size} (node ${process.version}, median of ${repeats})`);
  console.log(`  open (header, connectivity, polygons)   ${result.open_s.toFixed(3)} s`);
  console.log(`  time to first frame                      ${result.first_frame_s.toFixed(3)} s`);
  console.log(`  every frame from a fresh open            ${result.all_frames_s.toFixed(3)} s  ${result.all_frames_mvf_s.toFixed(2)} M vertex-frames/s`);
  console.log(`  reconstruction, frame(i) one at a time   ${result.reconstruction_s.toFixed(3)} s  ${result.reconstruction_mvf_s.toFixed(2)} M vertex-frames/s`);
  console.log(`  reconstruction, frames(a, a + 64)        ${result.range_reconstruction_s.toFixed(3)} s  ${result.range_reconstruction_mvf_s.toFixed(2)} M vertex-frames/s`);
}
