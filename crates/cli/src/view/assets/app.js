// The view's page: draws the scene the `lighthouse view` server pushes over its WebSocket
// (stations as frusta green/red by whether a mote sees them, motes with their 95% ellipsoids
// and fading trails, the floor grid and world axes) and fills the side table, the why-lines
// and the x/y/z plot of a chosen mote.
import * as T from '/three.bundle.js';

const MAX_MOTES = 4096;     // the server's scene::MAX_MOTES
const TRAIL = 60;           // trail points per mote (2 s at 30 updates/s)
const PLOT_S = 10;          // seconds in the plot
const STATE_COLOR = {
  tracking: new T.Color(0x3fb950), coasting: new T.Color(0xd29922),
  lost: new T.Color(0xe5534b), expired: new T.Color(0x6e7681), evicted: new T.Color(0x6e7681),
};
const BG = new T.Color(0x15181d);

const canvas = document.getElementById('canvas');
const hud = document.getElementById('hud');
const statusEl = document.getElementById('status');
const renderer = new T.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
renderer.setClearColor(BG);
const scene = new T.Scene();
const camera = new T.PerspectiveCamera(50, 1, 0.01, 200);
camera.position.set(3.5, 2.8, 3.5);
const controls = new T.OrbitControls(camera, canvas);
controls.target.set(0, 0.5, 0);
controls.update();
scene.add(new T.AmbientLight(0xffffff, 0.6));
const sun = new T.DirectionalLight(0xffffff, 1.2);
sun.position.set(3, 6, 2);
scene.add(sun);
scene.add(new T.GridHelper(10, 20, 0x3a4150, 0x262b34));   // floor: 0.5 m squares

// Everything in the world frame lives in `world`, turned so the chosen up axis points up.
const world = new T.Group();
scene.add(world);
world.add(new T.AxesHelper(1.0));                            // x red, y green, z blue
function setUp(up) {
  world.rotation.set(0, 0, 0);
  if (up === 'z') world.rotation.x = -Math.PI / 2;
  else if (up === 'x') world.rotation.z = Math.PI / 2;
}

// Motes: one instanced sphere mesh, one instanced ellipsoid mesh, one trail geometry: three
// draw calls however many motes there are.
const dot = new T.InstancedMesh(new T.SphereGeometry(0.02, 12, 8),
  new T.MeshLambertMaterial({ color: 0xffffff }), MAX_MOTES);
const ellipsoids = new T.InstancedMesh(new T.SphereGeometry(1, 16, 10),
  new T.MeshBasicMaterial({ color: 0x58a6ff, transparent: true, opacity: 0.18, depthWrite: false }),
  MAX_MOTES);
for (const mesh of [dot, ellipsoids]) {
  mesh.count = 0;
  mesh.frustumCulled = false;
  mesh.instanceMatrix.setUsage(T.DynamicDrawUsage);
  world.add(mesh);
}
const trailPos = new Float32Array(MAX_MOTES * (TRAIL - 1) * 2 * 3);
const trailCol = new Float32Array(trailPos.length);
const trailGeom = new T.BufferGeometry();
trailGeom.setAttribute('position', new T.BufferAttribute(trailPos, 3).setUsage(T.DynamicDrawUsage));
trailGeom.setAttribute('color', new T.BufferAttribute(trailCol, 3).setUsage(T.DynamicDrawUsage));
trailGeom.setDrawRange(0, 0);
const trails = new T.LineSegments(trailGeom, new T.LineBasicMaterial({ vertexColors: true }));
trails.frustumCulled = false;
world.add(trails);

const stations = new Map();   // index -> { group, material, seen }
const motes = new Map();      // id -> { trail: [[x,y,z]...], history: [[t,x,y,z]...], state }
const view = { updates: 0, frames: 0, skipped: 0, lastSeq: 0, stations: 0, stationsSeen: 0,
  motes: 0, positions: {}, selected: null, connected: false, up: null, calls: 0,
  received: 0, superseded: 0 };
view.webgl2 = typeof WebGL2RenderingContext !== "undefined" && renderer.getContext() instanceof WebGL2RenderingContext;
window.__view = view;   // read by the headless-browser test

function frustum(color) {
  // The lighthouse looks along its +z; the sweeps cover about +-60 degrees.
  const d = 0.3, h = d * Math.tan(Math.PI / 3) * 0.5;
  const c = [[h, h, d], [-h, h, d], [-h, -h, d], [h, -h, d]];
  const pts = [];
  for (const p of c) pts.push(0, 0, 0, ...p);
  for (let i = 0; i < 4; i++) pts.push(...c[i], ...c[(i + 1) % 4]);
  const g = new T.BufferGeometry();
  g.setAttribute('position', new T.BufferAttribute(new Float32Array(pts), 3));
  const material = new T.LineBasicMaterial({ color });
  const group = new T.Group();
  group.add(new T.LineSegments(g, material));
  const body = new T.InstancedMesh(new T.SphereGeometry(0.04, 10, 8), material, 1);
  body.setMatrixAt(0, new T.Matrix4());
  group.add(body);
  return { group, material };
}

const m4 = new T.Matrix4(), q = new T.Quaternion(), v = new T.Vector3(), s = new T.Vector3();
const unitQ = new T.Quaternion();
function onScene(msg) {
  if (msg.up && msg.up !== view.up) { view.up = msg.up; setUp(msg.up); }
  // Gaps in the sequence: skipped by the server (slow reader) or superseded here (slow frames).
  if (view.lastSeq && msg.seq > view.lastSeq + 1) view.skipped += msg.seq - view.lastSeq - 1;
  view.lastSeq = msg.seq;
  view.updates++;
  const now = performance.now() / 1000;
  // Stations.
  let seen = 0, drawn = 0;
  const stationsEl = document.getElementById('stations');
  for (const st of msg.stations) {
    let entry = stations.get(st.index);
    if (!entry && st.center_m) {
      entry = frustum(st.seen ? 0x3fb950 : 0xe5534b);
      stations.set(st.index, entry);
      world.add(entry.group);
    }
    if (entry && st.center_m) {
      entry.group.position.set(...st.center_m);
      entry.group.quaternion.set(...st.q);
      entry.material.color.set(st.seen ? 0x3fb950 : 0xe5534b);
      drawn++;
    }
    if (st.seen) seen++;
    let li = stationsEl.querySelector(`li[data-station="${st.index}"]`);
    if (!li) {
      li = document.createElement('li');
      li.dataset.station = st.index;
      stationsEl.appendChild(li);
    }
    li.dataset.seen = String(st.seen);
    li.dataset.drawn = String(!!st.center_m);
    li.textContent = `${st.name}${st.id ? ' (' + st.id + ')' : ''}: ${st.seen ? 'seen' : 'not seen'}`
      + (st.center_m ? ` at ${st.center_m.map((x) => x.toFixed(2)).join(', ')} m` : ', pose unknown');
  }
  view.stations = drawn;
  view.stationsSeen = seen;
  if (!framed && drawn > 0 && msg.motes.some((m) => m.p)) frameScene(msg);
  // Motes.
  let n = 0, seg = 0;
  const present = new Set();
  for (const m of msg.motes) {
    present.add(m.id);
    let entry = motes.get(m.id);
    if (!entry) { entry = { trail: [], history: [] }; motes.set(m.id, entry); }
    entry.state = m.state;
    if (!m.p || n >= MAX_MOTES) continue;
    const last = entry.trail[entry.trail.length - 1];
    if (!last || last[0] !== m.p[0] || last[1] !== m.p[1] || last[2] !== m.p[2]) {
      entry.trail.push(m.p);
      if (entry.trail.length > TRAIL) entry.trail.shift();
      entry.history.push([now, ...m.p]);
    }
    while (entry.history.length && entry.history[0][0] < now - PLOT_S) entry.history.shift();
    v.set(...m.p);
    m4.compose(v, unitQ, s.set(1, 1, 1));
    dot.setMatrixAt(n, m4);
    dot.setColorAt(n, STATE_COLOR[m.state] || STATE_COLOR.lost);
    if (m.e) {
      q.set(...m.e.q);
      s.set(Math.max(m.e.r[0], 1e-4), Math.max(m.e.r[1], 1e-4), Math.max(m.e.r[2], 1e-4));
      m4.compose(v, q, s);
    } else {
      m4.compose(v, unitQ, s.set(1e-4, 1e-4, 1e-4));
    }
    ellipsoids.setMatrixAt(n, m4);
    // The trail fades into the background with age.
    const color = STATE_COLOR[m.state] || STATE_COLOR.lost;
    const len = entry.trail.length;
    for (let i = 1; i < len; i++) {
      const a = entry.trail[i - 1], b = entry.trail[i];
      const fa = (i - 1) / len, fb = i / len;
      trailPos.set(a, seg * 6); trailPos.set(b, seg * 6 + 3);
      trailCol[seg * 6] = BG.r + (color.r - BG.r) * fa;
      trailCol[seg * 6 + 1] = BG.g + (color.g - BG.g) * fa;
      trailCol[seg * 6 + 2] = BG.b + (color.b - BG.b) * fa;
      trailCol[seg * 6 + 3] = BG.r + (color.r - BG.r) * fb;
      trailCol[seg * 6 + 4] = BG.g + (color.g - BG.g) * fb;
      trailCol[seg * 6 + 5] = BG.b + (color.b - BG.b) * fb;
      seg++;
    }
    view.positions[m.id] = m.p;
    n++;
  }
  for (const id of motes.keys()) if (!present.has(id)) { motes.delete(id); delete view.positions[id]; }
  dot.count = n;
  ellipsoids.count = n;
  dot.instanceMatrix.needsUpdate = true;
  ellipsoids.instanceMatrix.needsUpdate = true;
  if (dot.instanceColor) dot.instanceColor.needsUpdate = true;
  trailGeom.setDrawRange(0, seg * 2);
  trailGeom.attributes.position.needsUpdate = true;
  trailGeom.attributes.color.needsUpdate = true;
  view.motes = msg.motes.length;
  statusEl.dataset.updates = view.updates;
  statusEl.dataset.skipped = view.skipped;
  drawPlot();
}

// Points the camera at the stations and motes once, from above and aside, far enough to see all.
let framed = false;
function frameScene(msg) {
  const box = [];
  world.updateMatrixWorld(true);
  for (const st of msg.stations) if (st.center_m) box.push(new T.Vector3(...st.center_m));
  for (const m of msg.motes) if (m.p) box.push(new T.Vector3(...m.p));
  const pts = box.map((p) => p.applyMatrix4(world.matrixWorld));
  const c = pts.reduce((a, p) => a.add(p), new T.Vector3()).multiplyScalar(1 / pts.length);
  const r = Math.max(1.0, ...pts.map((p) => p.distanceTo(c)));
  controls.target.copy(c);
  camera.position.set(c.x + 1.6 * r, c.y + 1.3 * r, c.z + 1.6 * r);
  controls.update();
  framed = true;
}

function fmt(x, digits) { return x === null || x === undefined ? '-' : Number(x).toFixed(digits); }
function esc(text) {
  return String(text).replace(/[&<>"]/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' }[c]));
}

function onTable(msg) {
  const body = document.querySelector('#motes tbody');
  const rows = [];
  for (const r of msg.rows) {
    const sel = r.id === view.selected ? ' selected' : '';
    rows.push(`<tr class="mote${sel}" data-mote="${esc(r.id)}" data-state="${r.state}">`
      + `<td>${esc(r.id)}</td><td class="${r.state}">${r.state}</td><td>${fmt(r.fix_rate_hz, 0)}</td>`
      + `<td>${r.std_mm ? r.std_mm.map((x) => fmt(x, 1)).join('/') : '-'}</td>`
      + `<td class="quality">${esc(r.class || '-')}</td>`
      + `<td>${fmt(r.clock_ppm, 0)}${r.clock_locked ? '' : '?'}</td>`
      + `<td>${esc(r.stations_seen.join(' '))}</td></tr>`);
    if (r.why) rows.push(`<tr class="why-row" data-why="${esc(r.id)}"><td class="why" colspan="7">`
      + `why no position: ${esc(r.why)}</td></tr>`);
  }
  body.innerHTML = rows.join('');
  document.getElementById('mote-count').textContent = `(${msg.rows.length})`;
  document.getElementById('daemons').textContent = msg.daemons.map((d) =>
    `${d.name}: ${d.tracker}, ${d.motes} motes, up ${fmt(d.uptime_s, 0)} s`).join(' | ')
    + (msg.server ? ` | view: ${msg.server.clients} clients, ${msg.server.skipped} skipped` : '');
}

document.querySelector('#motes tbody').addEventListener('click', (ev) => {
  const tr = ev.target.closest('tr.mote');
  if (!tr) return;
  view.selected = tr.dataset.mote;
  document.getElementById('plot-mote').textContent = view.selected;
  for (const row of document.querySelectorAll('tr.mote')) {
    row.classList.toggle('selected', row.dataset.mote === view.selected);
  }
});

const plot = document.getElementById('plot');
function drawPlot() {
  const ctx = plot.getContext('2d');
  ctx.clearRect(0, 0, plot.width, plot.height);
  const entry = view.selected && motes.get(view.selected);
  if (!entry || entry.history.length < 2) return;
  const h = entry.history, t1 = performance.now() / 1000, t0 = t1 - PLOT_S;
  let lo = Infinity, hi = -Infinity;
  for (const p of h) for (let k = 1; k < 4; k++) { lo = Math.min(lo, p[k]); hi = Math.max(hi, p[k]); }
  if (hi - lo < 0.05) { const mid = (hi + lo) / 2; lo = mid - 0.025; hi = mid + 0.025; }
  const X = (t) => ((t - t0) / PLOT_S) * plot.width;
  const Y = (y) => plot.height - 12 - ((y - lo) / (hi - lo)) * (plot.height - 24);
  ['#e5534b', '#3fb950', '#58a6ff'].forEach((color, k) => {
    ctx.strokeStyle = color;
    ctx.beginPath();
    h.forEach((p, i) => (i ? ctx.lineTo(X(p[0]), Y(p[k + 1])) : ctx.moveTo(X(p[0]), Y(p[k + 1]))));
    ctx.stroke();
  });
  ctx.fillStyle = '#8a93a3';
  ctx.fillText(`x red, y green, z blue; ${lo.toFixed(3)} .. ${hi.toFixed(3)} m`, 4, 10);
}

function resize() {
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== Math.floor(w * renderer.getPixelRatio()) || canvas.height !== Math.floor(h * renderer.getPixelRatio())) {
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(h, 1);
    camera.updateProjectionMatrix();
  }
}
let pendingScene = null;
function frame() {
  if (pendingScene) {
    const msg = pendingScene;
    pendingScene = null;
    onScene(msg);
  }
  resize();
  controls.update();
  renderer.render(scene, camera);
  view.frames++;
  view.calls = renderer.info.render.calls;
  statusEl.dataset.frames = view.frames;
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);

function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onopen = () => {
    view.connected = true;
    statusEl.dataset.connected = 'true';
    statusEl.textContent = 'connected';
    hud.textContent = 'drag to orbit, wheel to zoom';
  };
  // Messages are only parsed here; the latest scene is applied at the next frame, so a page
  // that draws slower than the server sends never builds a backlog (it skips, counted).
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    view.received++;
    if (msg.type === 'scene') {
      if (pendingScene) view.superseded++;
      pendingScene = msg;
    } else if (msg.type === 'table') onTable(msg);
  };
  ws.onclose = () => {
    view.connected = false;
    statusEl.dataset.connected = 'false';
    statusEl.textContent = 'disconnected: retrying';
    setTimeout(connect, 1000);
  };
}
connect();
