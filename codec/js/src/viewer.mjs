// The .apca viewer: decodes a file with the independent decoder (apca.mjs) and plays it with
// three.js, optionally side by side (left: decoded, right: reference) with the uncompressed .npz it came from (then KG is measured).
//
// Query parameters: ?file=URL (an .apca to load), &ref=URL (an .npz reference), &frame=t.
// Test hook: window.apcaViewer (see the object at the end).

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

import { decode } from './apca.mjs';
import { readNpz } from './npz.mjs';

const $ = (id) => document.getElementById(id);
const view = $('view');
const slider = $('frame');
const playButton = $('play');

const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setClearColor(0x20242b);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(40, 1, 0.001, 1000);
const controls = new OrbitControls(camera, renderer.domElement);
controls.addEventListener('change', () => render());

const state = {
  name: null,
  decoded: null, // decode()'s result
  reference: null, // {frames: Float32Array, F, V, faces}
  t: 0,
  playing: false,
  clock: 0,
  kg: null,
  objects: [],
};

function resize() {
  const w = view.clientWidth || window.innerWidth;
  const h = view.clientHeight || window.innerHeight;
  renderer.setSize(w, h, false);
  renderer.domElement.style.width = '100%';
  renderer.domElement.style.height = '100%';
  render();
}
window.addEventListener('resize', resize);

// Side by side: the decoded mesh on the left half, the reference on the right, one camera.
function render() {
  const [dec, ref] = state.objects;
  const size = renderer.getSize(new THREE.Vector2());
  if (!ref) {
    renderer.setScissorTest(false);
    renderer.setViewport(0, 0, size.x, size.y);
    camera.aspect = size.x / size.y;
    camera.updateProjectionMatrix();
    renderer.render(scene, camera);
    return;
  }
  const half = Math.floor(size.x / 2);
  camera.aspect = half / size.y;
  camera.updateProjectionMatrix();
  renderer.setScissorTest(true);
  for (const [x, w, shown] of [[0, half, dec], [half, size.x - half, ref]]) {
    dec.visible = shown === dec;
    ref.visible = shown === ref;
    renderer.setViewport(x, 0, w, size.y);
    renderer.setScissor(x, 0, w, size.y);
    renderer.render(scene, camera);
  }
  dec.visible = true;
  ref.visible = true;
  renderer.setScissorTest(false);
}

function showError(e) {
  $('error').textContent = e ? String(e.message ?? e) : '';
  if (e) console.error(e);
}

/** A mesh (or a point cloud without faces) whose positions are frame t of `frames`. */
function makeObject(V, faces) {
  const geometry = new THREE.BufferGeometry();
  const position = new THREE.BufferAttribute(new Float32Array(3 * V), 3);
  position.setUsage(THREE.DynamicDrawUsage);
  geometry.setAttribute('position', position);
  let object;
  if (faces && faces.length) {
    geometry.setIndex(new THREE.BufferAttribute(faces instanceof Uint32Array ? faces : Uint32Array.from(faces), 1));
    object = new THREE.Mesh(geometry, new THREE.MeshNormalMaterial({ flatShading: true, side: THREE.DoubleSide }));
  } else {
    object = new THREE.Points(geometry, new THREE.PointsMaterial({ size: 3, sizeAttenuation: false, color: 0x9fd3ff }));
  }
  object.frustumCulled = false;
  scene.add(object);
  return object;
}

function bbox(frames) {
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; i < frames.length; i++) {
    const a = i % 3;
    const x = frames[i];
    if (x < lo[a]) lo[a] = x;
    if (x > hi[a]) hi[a] = x;
  }
  return { lo, hi, diag: Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) };
}

/** KG = 100 · ‖X − X̂‖_F / ‖X − E(X)‖_F, E(X) each frame's centroid (Karni & Gotsman 2004). */
export function kgError(ref, dec, F, V) {
  let num = 0;
  let den = 0;
  for (let t = 0; t < F; t++) {
    const o = t * V * 3;
    const c = [0, 0, 0];
    for (let v = 0; v < V; v++) for (let a = 0; a < 3; a++) c[a] += ref[o + 3 * v + a];
    for (let a = 0; a < 3; a++) c[a] /= V;
    for (let v = 0; v < V; v++) {
      for (let a = 0; a < 3; a++) {
        const x = ref[o + 3 * v + a];
        const d = x - dec[o + 3 * v + a];
        num += d * d;
        den += (x - c[a]) ** 2;
      }
    }
  }
  return den > 0 ? (100 * Math.sqrt(num)) / Math.sqrt(den) : NaN;
}

function rebuild() {
  for (const o of state.objects) {
    scene.remove(o);
    o.geometry.dispose();
    o.material.dispose();
  }
  state.objects = [];
  const d = state.decoded;
  if (!d) return;
  const box = bbox(d.frames);
  state.objects.push(makeObject(d.V, d.faces));
  if (state.reference) state.objects.push(makeObject(state.reference.V, state.reference.faces ?? d.faces));
  const centre = new THREE.Vector3(
    (box.lo[0] + box.hi[0]) / 2,
    (box.lo[1] + box.hi[1]) / 2,
    (box.lo[2] + box.hi[2]) / 2,
  );
  const radius = Math.max(box.diag / 2, 1e-6);
  const dist = radius / Math.sin((camera.fov * Math.PI) / 360);
  camera.position.copy(centre).add(new THREE.Vector3(0.35, 0.45, 1).normalize().multiplyScalar(dist * 1.05));
  camera.near = dist / 100;
  camera.far = dist * 10;
  camera.updateProjectionMatrix();
  controls.target.copy(centre);
  controls.update();
  document.body.classList.toggle('compare', !!state.reference);
  slider.max = String(d.F - 1);
  slider.disabled = false;
  playButton.disabled = d.F < 2;
  setFrame(Math.min(state.t, d.F - 1));
  updateInfo();
}

function updateInfo() {
  const d = state.decoded;
  if (!d) return;
  const m = d.model;
  const target = m.head.encoder.get('target_kg');
  const parts = [
    `${state.name ?? 'file'}  v${d.version}  codec ${m.entropy}`,
    `F ${d.F}  V ${d.V}  T ${d.T}  k ${m.k.join(',')}  ${d.fps} fps`,
    `${d.bpvf.toFixed(3)} bpvf (${m.bytes} bytes)`,
  ];
  if (typeof target === 'number') parts.push(`target KG ≤ ${target} %`);
  if (state.kg !== null) parts.push(`KG vs reference ${state.kg.toFixed(4)} %`);
  else if (state.reference) parts.push('reference: other shape, no KG');
  $('info').textContent = parts.join('   ');
}

/** Shows frame t (clamped to the file's frames); returns the frame shown. */
function setFrame(t) {
  const d = state.decoded;
  if (!d) throw new Error('apcaViewer: no file loaded');
  t = Math.max(0, Math.min(d.F - 1, Math.floor(t)));
  state.t = t;
  const n = d.V * 3;
  const [dec, ref] = state.objects;
  dec.geometry.attributes.position.array.set(d.frames.subarray(t * n, (t + 1) * n));
  dec.geometry.attributes.position.needsUpdate = true;
  if (ref) {
    const r = state.reference;
    const rt = Math.min(t, r.F - 1);
    ref.geometry.attributes.position.array.set(r.frames.subarray(rt * r.V * 3, (rt + 1) * r.V * 3));
    ref.geometry.attributes.position.needsUpdate = true;
  }
  slider.value = String(t);
  $('counter').textContent = `frame ${t + 1} / ${d.F}`;
  render();
  return t;
}

function toBytes(data) {
  return data instanceof Uint8Array ? data : new Uint8Array(data);
}

function load(data, name = 'file.apca') {
  const decoded = decode(toBytes(data));
  state.decoded = decoded;
  state.name = name;
  state.t = 0;
  state.kg = null;
  if (state.reference) measureKg();
  rebuild();
  showError(null);
  return info();
}

function measureKg() {
  const d = state.decoded;
  const r = state.reference;
  state.kg = d && r && d.F === r.F && d.V === r.V ? kgError(r.frames, d.frames, d.F, d.V) : null;
}

async function loadReference(data) {
  const npz = await readNpz(toBytes(data));
  const arr = npz.vertices ?? npz.frames;
  if (!arr || arr.shape.length !== 3 || arr.shape[2] !== 3) {
    throw new Error('reference .npz: expected an array "vertices" (or "frames") of shape [F, V, 3]');
  }
  const faces = npz.faces ? Uint32Array.from(npz.faces.data) : null;
  state.reference = { frames: Float32Array.from(arr.data), F: arr.shape[0], V: arr.shape[1], faces };
  measureKg();
  rebuild();
  showError(null);
  return info();
}

function info() {
  const d = state.decoded;
  if (!d) return null;
  return {
    name: state.name,
    version: d.version,
    F: d.F,
    V: d.V,
    T: d.T,
    fps: d.fps,
    entropy: d.model.entropy,
    bpvf: d.bpvf,
    targetKg: d.model.head.encoder.get('target_kg') ?? null,
    kg: state.kg,
    frame: state.t,
    playing: state.playing,
    reference: state.reference ? { F: state.reference.F, V: state.reference.V } : null,
  };
}

function play(on = !state.playing) {
  state.playing = on && !!state.decoded && state.decoded.F > 1;
  playButton.textContent = state.playing ? 'pause' : 'play';
  state.clock = performance.now();
}

function tick(now) {
  if (state.playing && state.decoded) {
    const step = 1000 / state.decoded.fps;
    if (now - state.clock >= step) {
      const n = Math.floor((now - state.clock) / step);
      state.clock += n * step;
      setFrame((state.t + n) % state.decoded.F);
    }
  }
  requestAnimationFrame(tick);
}

async function openFile(file) {
  const bytes = new Uint8Array(await file.arrayBuffer());
  if (file.name.toLowerCase().endsWith('.npz')) await loadReference(bytes);
  else load(bytes, file.name);
}

async function openFiles(files) {
  // The .apca first so that a reference dropped with it is compared to it.
  const list = [...files].sort((a, b) => a.name.endsWith('.npz') - b.name.endsWith('.npz'));
  for (const f of list) {
    try {
      await openFile(f);
    } catch (e) {
      showError(e);
    }
  }
}

$('open').addEventListener('change', (e) => openFiles(e.target.files));
$('ref').addEventListener('change', (e) => openFiles(e.target.files));
slider.addEventListener('input', () => {
  play(false);
  setFrame(Number(slider.value));
});
playButton.addEventListener('click', () => play());
window.addEventListener('keydown', (e) => {
  if (!state.decoded) return;
  if (e.key === ' ') play();
  else if (e.key === 'ArrowRight') setFrame(state.t + 1);
  else if (e.key === 'ArrowLeft') setFrame(state.t - 1);
});
document.addEventListener('dragover', (e) => {
  e.preventDefault();
  document.body.classList.add('dragging');
});
document.addEventListener('dragleave', () => document.body.classList.remove('dragging'));
document.addEventListener('drop', (e) => {
  e.preventDefault();
  document.body.classList.remove('dragging');
  openFiles(e.dataTransfer.files);
});

async function fetchBytes(url) {
  const res = await fetch(url);
  if (!res.ok) throw new Error(`${url}: HTTP ${res.status}`);
  return new Uint8Array(await res.arrayBuffer());
}

async function start() {
  resize();
  requestAnimationFrame(tick);
  const params = new URLSearchParams(location.search);
  try {
    if (params.get('file')) load(await fetchBytes(params.get('file')), params.get('file').split('/').pop());
    if (params.get('ref')) await loadReference(await fetchBytes(params.get('ref')));
    if (params.get('frame') && state.decoded) setFrame(Number(params.get('frame')));
  } catch (e) {
    showError(e);
  }
}

/**
 * Test and scripting hook. positions(t) shows frame t and returns the decoded mesh's vertex
 * positions as the GPU buffer holds them (a plain array of V·3 numbers).
 */
window.apcaViewer = {
  load,
  loadReference,
  setFrame,
  play,
  info,
  render,
  positions(t) {
    setFrame(t);
    return Array.from(state.objects[0].geometry.attributes.position.array);
  },
  error: () => $('error').textContent || null,
  ready: start().then(() => true),
};
