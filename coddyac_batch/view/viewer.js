/* coddyac view: plays an archive in the page, decoded by the JavaScript decoder (coddyac-web/)
   in a Web Worker, segment by segment as playback reaches them. Plain WebGL (2, else 1 with
   32-bit indices), no library. `window.coddyacViewer` is what a test reads: `ready` and
   `readyAt` (when the first frame was drawn, ms since the navigation started), `shown` (the
   frame on the canvas), `frameCount`, `positions(i)` (frame i as decoded, an Array) and
   `decodeAll()` (seconds to decode every frame in the worker and bring it here). */
// The worker client only: the decoder's own modules load in the worker, not here as well.
import { openArchiveInWorker } from './coddyac-web/src/client.js';

const FALLBACK_FPS = 25;
const FIELD_OF_VIEW = (40 * Math.PI) / 180;
const LIGHT = normalised([-0.4, 0.5, 0.77]);

const state = { ready: false, shown: -1, frameCount: 0, positions: null, error: null };
window.coddyacViewer = state;

const byId = (id) => document.getElementById(id);

function normalised(v) {
  const size = Math.hypot(v[0], v[1], v[2]) || 1;
  return [v[0] / size, v[1] / size, v[2] / size];
}

function fail(message) {
  state.error = message;
  byId('status').textContent = message;
}

const VERTEX_SHADER = `
  attribute vec3 a_position;
  attribute vec3 a_normal;
  uniform mat4 u_matrix;
  uniform mat4 u_rotation;
  varying vec3 v_normal;
  void main() {
    v_normal = (u_rotation * vec4(a_normal, 0.0)).xyz;
    gl_Position = u_matrix * vec4(a_position, 1.0);
  }`;
// Both sides lit: open meshes show their backs.
const FRAGMENT_SHADER = `
  precision mediump float;
  uniform vec3 u_light;
  uniform vec3 u_colour;
  uniform float u_lit;
  varying vec3 v_normal;
  void main() {
    float size = length(v_normal);
    vec3 normal = size > 0.0 ? v_normal / size : vec3(0.0, 0.0, 1.0);
    float shade = mix(1.0, 0.25 + 0.75 * abs(dot(normal, u_light)), u_lit);
    gl_FragColor = vec4(u_colour * shade, 1.0);
  }`;

function context(canvas) {
  const options = { antialias: true, preserveDrawingBuffer: true };
  const gl2 = canvas.getContext('webgl2', options);
  if (gl2) return gl2;
  const gl = canvas.getContext('webgl', options);
  if (gl && !gl.getExtension('OES_element_index_uint')) return null;
  return gl;
}

function program(gl) {
  const compile = (kind, source) => {
    const shader = gl.createShader(kind);
    gl.shaderSource(shader, source);
    gl.compileShader(shader);
    if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(shader));
    return shader;
  };
  const p = gl.createProgram();
  gl.attachShader(p, compile(gl.VERTEX_SHADER, VERTEX_SHADER));
  gl.attachShader(p, compile(gl.FRAGMENT_SHADER, FRAGMENT_SHADER));
  gl.linkProgram(p);
  if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
  return p;
}

/** Area-weighted vertex normals of one frame (the cross products summed at each corner). */
function normals(positions, faces, out) {
  out.fill(0);
  for (let t = 0; t < faces.length; t += 3) {
    const a = 3 * faces[t], b = 3 * faces[t + 1], c = 3 * faces[t + 2];
    const ux = positions[b] - positions[a], uy = positions[b + 1] - positions[a + 1], uz = positions[b + 2] - positions[a + 2];
    const vx = positions[c] - positions[a], vy = positions[c + 1] - positions[a + 1], vz = positions[c + 2] - positions[a + 2];
    const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
    out[a] += nx; out[a + 1] += ny; out[a + 2] += nz;
    out[b] += nx; out[b + 1] += ny; out[b + 2] += nz;
    out[c] += nx; out[c + 1] += ny; out[c + 2] += nz;
  }
  return out;
}

/** Each undirected edge of the triangles once, as pairs of vertex ids (the wireframe). */
function edges(faces) {
  const seen = new Set();
  const out = [];
  for (let t = 0; t < faces.length; t += 3) {
    for (let i = 0; i < 3; i++) {
      const a = faces[t + i], b = faces[t + (i + 1) % 3];
      const key = a < b ? a * 4294967296 + b : b * 4294967296 + a;
      if (!seen.has(key)) { seen.add(key); out.push(a, b); }
    }
  }
  return new Uint32Array(out);
}

function bounds(positions) {
  const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; i < positions.length; i += 3) {
    for (let k = 0; k < 3; k++) {
      const v = positions[i + k];
      if (v < lo[k]) lo[k] = v;
      if (v > hi[k]) hi[k] = v;
    }
  }
  const centre = lo.map((v, k) => (v + hi[k]) / 2);
  const radius = Math.max(1e-9, Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 2);
  return { centre, radius };
}

function multiply(a, b) {
  const out = new Float32Array(16);
  for (let i = 0; i < 4; i++) {
    for (let j = 0; j < 4; j++) {
      let s = 0;
      for (let k = 0; k < 4; k++) s += a[k * 4 + j] * b[i * 4 + k];
      out[i * 4 + j] = s;
    }
  }
  return out;
}

function rotation(yaw, pitch) {
  const cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
  // Column-major: yaw about y, then pitch about x.
  return new Float32Array([cy, sp * sy, -cp * sy, 0, 0, cp, sp, 0, sy, -sp * cy, cp * cy, 0, 0, 0, 0, 1]);
}

class Renderer {
  constructor(canvas, faces, vertexCount) {
    const gl = context(canvas);
    if (!gl) throw new Error('this browser has no WebGL (with 32-bit indices): nothing can be drawn');
    this.gl = gl;
    this.canvas = canvas;
    this.program = program(gl);
    this.count = faces.length;
    this.positionBuffer = gl.createBuffer();
    this.normalBuffer = gl.createBuffer();
    this.faceBuffer = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.faceBuffer);
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, faces, gl.STATIC_DRAW);
    this.edgeList = null;  // the wireframe's edges, found when it is first shown
    this.edgeBuffer = gl.createBuffer();
    this.faces = faces;
    this.normals = new Float32Array(3 * vertexCount);
    this.yaw = 0;
    this.pitch = 0;
    this.distance = 1;
    this.wireframe = false;
  }

  fit(positions) {
    const { centre, radius } = bounds(positions);
    this.centre = centre;
    this.radius = radius;
  }

  upload(positions) {
    const gl = this.gl;
    gl.bindBuffer(gl.ARRAY_BUFFER, this.positionBuffer);
    gl.bufferData(gl.ARRAY_BUFFER, positions, gl.DYNAMIC_DRAW);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.normalBuffer);
    gl.bufferData(gl.ARRAY_BUFFER, normals(positions, this.faces, this.normals), gl.DYNAMIC_DRAW);
  }

  draw() {
    const gl = this.gl, canvas = this.canvas;
    const scale = window.devicePixelRatio || 1;
    const width = Math.max(1, Math.round(canvas.clientWidth * scale));
    const height = Math.max(1, Math.round(canvas.clientHeight * scale));
    if (canvas.width !== width || canvas.height !== height) { canvas.width = width; canvas.height = height; }
    gl.viewport(0, 0, width, height);
    gl.clearColor(1, 1, 1, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    const p = this.program;
    gl.useProgram(p);
    const aspect = width / height;
    const f = 1 / Math.tan(FIELD_OF_VIEW / 2);
    const back = this.radius * this.distance / Math.sin(FIELD_OF_VIEW / 2);
    const near = Math.max(back - 2 * this.radius, back * 0.01), far = back + 2 * this.radius;
    const projection = new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) / (near - far), -1,
      0, 0, (2 * far * near) / (near - far), 0]);
    const turn = rotation(this.yaw, this.pitch);
    const c = this.centre;
    const toCentre = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, -c[0], -c[1], -c[2], 1]);
    const away = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, -back, 1]);
    const matrix = multiply(projection, multiply(away, multiply(turn, toCentre)));
    gl.uniformMatrix4fv(gl.getUniformLocation(p, 'u_matrix'), false, matrix);
    gl.uniformMatrix4fv(gl.getUniformLocation(p, 'u_rotation'), false, turn);
    gl.uniform3fv(gl.getUniformLocation(p, 'u_light'), LIGHT);
    const bind = (buffer, name) => {
      const at = gl.getAttribLocation(p, name);
      gl.bindBuffer(gl.ARRAY_BUFFER, buffer);
      gl.enableVertexAttribArray(at);
      gl.vertexAttribPointer(at, 3, gl.FLOAT, false, 0, 0);
    };
    bind(this.positionBuffer, 'a_position');
    bind(this.normalBuffer, 'a_normal');
    if (this.wireframe) {
      if (this.edgeList === null) {
        this.edgeList = edges(this.faces);
        gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.edgeBuffer);
        gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, this.edgeList, gl.STATIC_DRAW);
      }
      gl.uniform3fv(gl.getUniformLocation(p, 'u_colour'), [0.15, 0.25, 0.45]);
      gl.uniform1f(gl.getUniformLocation(p, 'u_lit'), 0);
      gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.edgeBuffer);
      gl.drawElements(gl.LINES, this.edgeList.length, gl.UNSIGNED_INT, 0);
    } else {
      gl.uniform3fv(gl.getUniformLocation(p, 'u_colour'), [0.72, 0.76, 0.82]);
      gl.uniform1f(gl.getUniformLocation(p, 'u_lit'), 1);
      gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.faceBuffer);
      gl.drawElements(gl.TRIANGLES, this.count, gl.UNSIGNED_INT, 0);
    }
  }
}

function describe(info) {
  const facts = [
    `${info.vertices.toLocaleString()} vertices x ${info.frames} frames`,
    `${(info.bytes / 1024).toFixed(1)} KiB`,
    `${info.bpvf.toPrecision(3)} bpvf`,
    `KG error ${info.kg.toPrecision(3)}`,
    `max error ${info.max_error.toPrecision(3)}`,
  ];
  if (info.vertex_order !== 'input') facts.push('vertices renumbered (--any-order)');
  byId('name').textContent = info.name;
  byId('facts').innerHTML = facts.map((f) => `<span>${f}</span>`).join('');
}

function orbit(canvas, renderer, redraw) {
  let last = null;
  canvas.addEventListener('pointerdown', (e) => { last = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
  canvas.addEventListener('pointerup', () => { last = null; });
  canvas.addEventListener('pointermove', (e) => {
    if (!last) return;
    renderer.yaw += (e.clientX - last[0]) * 0.01;
    renderer.pitch = Math.max(-1.5, Math.min(1.5, renderer.pitch + (e.clientY - last[1]) * 0.01));
    last = [e.clientX, e.clientY];
    redraw();
  });
  canvas.addEventListener('wheel', (e) => {
    e.preventDefault();
    renderer.distance = Math.max(0.2, Math.min(20, renderer.distance * Math.exp(e.deltaY * 0.001)));
    redraw();
  }, { passive: false });
}

async function main() {
  // The facts and the archive at once: the first frame waits for neither's round trip.
  const facts = fetch('info.json').then((r) => r.json()).then(describe);
  const archive = await openArchiveInWorker(new URL('archive/', window.location.href).href);
  const count = archive.frameCount;
  const fps = archive.fps || FALLBACK_FPS;
  state.frameCount = count;
  state.positions = async (i) => Array.from(await archive.frame(i));
  // Every frame decoded in the worker and brought to the page, in runs of 64: seconds (a
  // benchmark's measure of the decoder in this browser).
  state.decodeAll = async () => {
    const start = performance.now();
    for (let f = 0; f < count; f += 64) await archive.frames(f, Math.min(count, f + 64));
    return (performance.now() - start) / 1000;
  };
  const canvas = byId('view');
  const renderer = new Renderer(canvas, archive.faces, archive.vertexCount);
  const slider = byId('slider');
  slider.max = String(count - 1);
  let playing = count > 1;
  let speed = 1;
  let wanted = 0;
  let busy = false;
  let clock = performance.now();
  let position = 0;  // frames played, fractional

  const show = async (i) => {
    if (busy) return;
    busy = true;
    try {
      const positions = await archive.frame(i);
      if (state.shown < 0) renderer.fit(positions);
      renderer.upload(positions);
      renderer.draw();
      state.shown = i;
      slider.value = String(i);
      byId('counter').textContent = `frame ${i + 1} / ${count}`;
      if (!state.ready) state.readyAt = performance.now();  // ms since the navigation started
      state.ready = true;
      // The next segment is decoded while this one plays.
      const ahead = Math.min(count - 1, i + Math.ceil(fps));
      archive.prefetch(ahead).catch((err) => fail(String(err.message || err)));
    } finally {
      busy = false;
    }
  };

  byId('play').addEventListener('click', () => {
    playing = !playing;
    byId('play').textContent = playing ? 'Pause' : 'Play';
    clock = performance.now();
  });
  slider.addEventListener('input', () => { wanted = Number(slider.value); position = wanted; show(wanted); });
  byId('speed').addEventListener('change', () => { speed = Number(byId('speed').value); });
  byId('wireframe').addEventListener('change', () => { renderer.wireframe = byId('wireframe').checked; renderer.draw(); });
  orbit(canvas, renderer, () => renderer.draw());
  byId('play').textContent = playing ? 'Pause' : 'Play';

  await show(0);
  await facts;
  const tick = (now) => {
    if (playing && !busy) {
      position = (position + ((now - clock) / 1000) * fps * speed) % count;
      wanted = Math.floor(position);
      if (wanted !== state.shown) show(wanted).catch((err) => fail(String(err.message || err)));
    }
    clock = now;
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
}

main().catch((err) => fail(`cannot play this archive: ${err.message || err}`));
