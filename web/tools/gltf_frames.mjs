#!/usr/bin/env node
// The frames of an animated .glb as a viewer shows them, for `coddyac evaluate`'s gltfpack peer:
//
//   node tools/gltf_frames.mjs IN.glb OUT.bin
//
// IN.glb: one mesh with one primitive, its frames morph targets driven by a weights animation
// (what `coddyac decompress X.glb` writes, after gltfpack: EXT_meshopt_compression decoded by
// meshoptimizer's own decoder, KHR_mesh_quantization's integer attributes read as the glTF spec
// says, the node transforms applied). Frame k is the base positions plus the targets weighed by
// the animation's k-th key. OUT.bin: int32 frames, int32 vertices, then float32 x, y, z of every
// vertex of every frame (little-endian).
import { readFileSync, writeFileSync } from 'node:fs';
import { MeshoptDecoder } from 'meshoptimizer/decoder';

const [input, output] = process.argv.slice(2);
if (!input || !output) {
  console.error('usage: node tools/gltf_frames.mjs IN.glb OUT.bin');
  process.exit(2);
}

function chunks(bytes) {
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  if (view.getUint32(0, true) !== 0x46546c67) throw new Error(`${input}: not a binary glTF file`);
  let offset = 12;
  let json = null;
  let bin = null;
  while (offset + 8 <= bytes.length) {
    const length = view.getUint32(offset, true);
    const kind = view.getUint32(offset + 4, true);
    const body = bytes.subarray(offset + 8, offset + 8 + length);
    if (kind === 0x4e4f534a) json = JSON.parse(new TextDecoder().decode(body));
    else if (kind === 0x004e4942) bin = body;
    offset += 8 + length;
  }
  return { json, bin };
}

const { json: gltf, bin } = chunks(new Uint8Array(readFileSync(input)));
await MeshoptDecoder.ready;
const views = new Map();

/** The bytes of bufferView i, decoded where EXT_meshopt_compression coded them. */
function viewBytes(i) {
  if (views.has(i)) return views.get(i);
  const view = gltf.bufferViews[i];
  const meshopt = view.extensions && view.extensions.EXT_meshopt_compression;
  let bytes;
  if (meshopt) {
    const source = bin.subarray(meshopt.byteOffset || 0, (meshopt.byteOffset || 0) + meshopt.byteLength);
    bytes = new Uint8Array(meshopt.count * meshopt.byteStride);
    MeshoptDecoder.decodeGltfBuffer(bytes, meshopt.count, meshopt.byteStride, source, meshopt.mode, meshopt.filter || 'NONE');
  } else {
    bytes = bin.subarray(view.byteOffset || 0, (view.byteOffset || 0) + view.byteLength);
  }
  views.set(i, bytes);
  return bytes;
}

const COMPONENTS = { SCALAR: 1, VEC2: 2, VEC3: 3, VEC4: 4 };
const TYPES = {
  5120: [Int8Array, 127], 5121: [Uint8Array, 255], 5122: [Int16Array, 32767], 5123: [Uint16Array, 65535],
  5125: [Uint32Array, 4294967295], 5126: [Float32Array, 1],
};

/** Accessor i as a Float64Array (count x components), integers normalized where it says so. */
function accessor(i) {
  const a = gltf.accessors[i];
  const n = COMPONENTS[a.type];
  const [Kind, scale] = TYPES[a.componentType];
  const out = new Float64Array(a.count * n);
  if (a.bufferView === undefined) return out;  // all zeros (sparse accessors are not written here)
  const bytes = viewBytes(a.bufferView);
  const stride = gltf.bufferViews[a.bufferView].byteStride || n * Kind.BYTES_PER_ELEMENT;
  const base = a.byteOffset || 0;
  const data = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const read = {
    5120: (o) => data.getInt8(o), 5121: (o) => data.getUint8(o), 5122: (o) => data.getInt16(o, true),
    5123: (o) => data.getUint16(o, true), 5125: (o) => data.getUint32(o, true), 5126: (o) => data.getFloat32(o, true),
  }[a.componentType];
  for (let k = 0; k < a.count; k++) {
    for (let c = 0; c < n; c++) {
      const v = read(base + k * stride + c * Kind.BYTES_PER_ELEMENT);
      out[k * n + c] = a.normalized ? (Kind === Int8Array || Kind === Int16Array ? Math.max(v / scale, -1) : v / scale) : v;
    }
  }
  return out;
}

function localMatrix(node) {
  if (node.matrix) return node.matrix.slice();
  const [tx, ty, tz] = node.translation || [0, 0, 0];
  const [qx, qy, qz, qw] = node.rotation || [0, 0, 0, 1];
  const [sx, sy, sz] = node.scale || [1, 1, 1];
  return [
    (1 - 2 * (qy * qy + qz * qz)) * sx, 2 * (qx * qy + qz * qw) * sx, 2 * (qx * qz - qy * qw) * sx, 0,
    2 * (qx * qy - qz * qw) * sy, (1 - 2 * (qx * qx + qz * qz)) * sy, 2 * (qy * qz + qx * qw) * sy, 0,
    2 * (qx * qz + qy * qw) * sz, 2 * (qy * qz - qx * qw) * sz, (1 - 2 * (qx * qx + qy * qy)) * sz, 0,
    tx, ty, tz, 1,
  ];
}

function multiply(a, b) {
  const out = new Array(16).fill(0);
  for (let i = 0; i < 4; i++) for (let j = 0; j < 4; j++) for (let k = 0; k < 4; k++) out[i * 4 + j] += a[k * 4 + j] * b[i * 4 + k];
  return out;
}

/** The node drawing the mesh, and its world matrix (column-major). */
function meshNode() {
  const parent = new Map();
  gltf.nodes.forEach((node, i) => (node.children || []).forEach((c) => parent.set(c, i)));
  const index = gltf.nodes.findIndex((node) => node.mesh === 0);
  if (index < 0) throw new Error(`${input}: no node draws the mesh`);
  let matrix = localMatrix(gltf.nodes[index]);
  for (let p = parent.get(index); p !== undefined; p = parent.get(p)) matrix = multiply(localMatrix(gltf.nodes[p]), matrix);
  return { index, matrix };
}

const primitive = gltf.meshes[0].primitives[0];
const base = accessor(primitive.attributes.POSITION);
const targets = (primitive.targets || []).map((t) => accessor(t.POSITION));
const vertices = base.length / 3;
const { index: node, matrix } = meshNode();
const channel = gltf.animations[0].channels.find((c) => c.target.node === node && c.target.path === 'weights');
const sampler = gltf.animations[0].samplers[channel.sampler];
const weights = accessor(sampler.output);
const frames = weights.length / targets.length;

const out = new Float32Array(frames * vertices * 3);
const local = new Float64Array(vertices * 3);
for (let f = 0; f < frames; f++) {
  local.set(base);
  targets.forEach((t, k) => {
    const w = weights[f * targets.length + k];
    if (w !== 0) for (let i = 0; i < local.length; i++) local[i] += w * t[i];
  });
  for (let v = 0; v < vertices; v++) {
    const x = local[3 * v], y = local[3 * v + 1], z = local[3 * v + 2];
    for (let c = 0; c < 3; c++) {
      out[(f * vertices + v) * 3 + c] = matrix[c] * x + matrix[4 + c] * y + matrix[8 + c] * z + matrix[12 + c];
    }
  }
}
const head = new Int32Array([frames, vertices]);
writeFileSync(output, Buffer.concat([Buffer.from(head.buffer), Buffer.from(out.buffer)]));
