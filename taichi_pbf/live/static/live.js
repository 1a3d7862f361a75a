// taichi-pbf live page: draws the frames the server sends (taichi_pbf/live/protocol.py) and
// sends back tilts, pushes and parameter changes (taichi_pbf/live/commands.py). No build step,
// no libraries. Every string from the server goes into the page as text (textContent), never as
// HTML, and the server's Content-Security-Policy allows no inline script.
"use strict";

const HEADER_BYTES = 40;
const BACKGROUND = [8, 10, 16];      // the renderer's field background and wall colours
const WALL = [150, 152, 162];
const OBSTACLE = [96, 98, 108];
const UNLIT = [18, 18, 22];
const FIELD_PX = 256;                // field canvas pixels along the longer side
const LED_PITCH = 40;
const LED_CHANGE = 8;                // LED byte change that counts as a changed frame

const live = {                       // state, also read by the browser tests
  hello: null, status: null, frame: null, fresh: false,
  received: 0, drawn: 0, fps: 0, stamps: [], ledChanges: 0, lastLed: null,
  currents: [], tilt: [0, -1], magnitude: 1, errors: [], reverted: [],
  pendingKey: null, latencies: [], inputLatencies: [], lastLedChange: 0,
};
window.live = live;

const $ = (id) => document.getElementById(id);
const fieldCanvas = $("field"), ledCanvas = $("leds"), dial = $("dial");
let ws = null;
// Bound beyond loopback, the server needs its token: the page's URL carries it (?token=...),
// and so do the WebSocket and the Picture link.
const TOKEN = new URLSearchParams(location.search).get("token");
const WITH_TOKEN = TOKEN ? `?token=${encodeURIComponent(TOKEN)}` : "";

function send(obj) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(obj));
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  ws = new WebSocket(`${scheme}//${location.host}/ws${WITH_TOKEN}`);
  ws.binaryType = "arraybuffer";
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") onText(JSON.parse(ev.data));
    else onFrame(ev.data);
  };
  ws.onclose = () => {
    $("stats").textContent = "disconnected: is taichi-pbf live still running? retrying…";
    setTimeout(connect, 1000);
  };
}

// --- messages -----------------------------------------------------------------------------

function onText(msg) {
  if (msg.type === "hello") setup(msg);
  else if (msg.type === "status") onStatus(msg);
  else if (msg.type === "notice") addNotice(msg.text, false);
  else if (msg.type === "error") { live.errors.push(msg.text); addNotice(msg.text, true); }
  else if (msg.type === "reverted") live.reverted.push(msg);  // the notice says it in words
}

function onFrame(buf) {
  const dv = new DataView(buf);
  if (dv.getUint8(0) !== 1) return;
  const w = dv.getUint16(2, true), h = dv.getUint16(4, true);
  const gw = dv.getUint16(6, true), gh = dv.getUint16(8, true);
  const f = {
    flags: dv.getUint8(1), w, h, gw, gh, lit: dv.getUint16(10, true),
    index: dv.getUint32(12, true), t: dv.getFloat32(16, true),
    gx: dv.getFloat32(20, true), gy: dv.getFloat32(24, true),
    ma: dv.getFloat32(28, true), simFps: dv.getFloat32(32, true), cpu: dv.getFloat32(36, true),
  };
  f.rgb = new Uint8Array(buf, HEADER_BYTES, w * h * 3);
  f.density = new Uint8Array(buf, HEADER_BYTES + w * h * 3, gw * gh);
  const key = f.rgb.join(",");
  const now = performance.now();
  if (live.lastLed !== null && key !== live.lastLed) {
    live.ledChanges++;
    live.lastLedChange = now;
  }
  live.lastLed = key;
  // Key press -> the first frame simulated with the new gravity, and the first LED frame that
  // differs from the one shown when the key went down by more than a settled patch flickers
  // (density sampling moves a byte or a few from frame to frame).
  const pk = live.pendingKey;
  if (pk) {
    if (pk.input === null && Math.abs(Math.atan2(f.gy, f.gx) - pk.angle) < 1e-3) {
      pk.input = now - pk.t;
    }
    let diff = 0;
    for (let i = 0; i < f.rgb.length; i++) diff = Math.max(diff, Math.abs(f.rgb[i] - pk.led[i]));
    if (pk.input !== null && diff > LED_CHANGE) {
      live.latencies.push(now - pk.t);
      live.inputLatencies.push(pk.input);
      live.pendingKey = null;
    }
  }
  live.frame = f;
  live.fresh = true;
  live.received++;
  live.stamps.push(now);
  while (live.stamps.length && now - live.stamps[0] > 1000) live.stamps.shift();
  live.fps = live.stamps.length;
  live.currents.push([now, f.ma]);
  while (live.currents.length && now - live.currents[0][0] > 10000) live.currents.shift();
}

function onStatus(msg) {
  live.status = msg;
  for (const [key, value] of Object.entries(msg.values)) {
    const el = document.querySelector(`[data-key="${key}"]`);
    if (el && document.activeElement !== el) setControl(el, value);
  }
  const rec = $("record");
  rec.textContent = msg.recording ? "Stop recording" : "Record";
  rec.classList.toggle("on", !!msg.recording);
  $("recording").textContent = msg.recording
    ? `recording to ${msg.recording}: a parameter change or reset ends the take` : "";
}

function addNotice(text, isError) {
  const div = document.createElement("div");
  div.textContent = text;
  if (isError) div.className = "error";
  const box = $("notices");
  box.prepend(div);
  while (box.childNodes.length > 30) box.removeChild(box.lastChild);
}

// --- set-up from the hello message --------------------------------------------------------

function setup(hello) {
  live.hello = hello;
  $("config").textContent = hello.config;
  const [bw, bh] = hello.box;
  const fw = bw >= bh ? FIELD_PX : Math.round(FIELD_PX * bw / bh);
  const fh = bw >= bh ? Math.round(FIELD_PX * bh / bw) : FIELD_PX;
  fieldCanvas.width = fw; fieldCanvas.height = fh;
  fieldCanvas.style.width = `${Math.round(320 * fw / fh)}px`;
  const L = hello.leds;
  ledCanvas.width = L.width * LED_PITCH; ledCanvas.height = L.height * LED_PITCH;
  ledCanvas.style.width = `${Math.round(320 * L.width / L.height)}px`;
  live.water = Uint8Array.from(hello.colors.water);
  live.light = hello.colors.light;
  live.image = fieldCanvas.getContext("2d").createImageData(fw, fh);
  live.rho = new Float32Array(fw * fh);
  buildControls(hello.tunables);
}

function buildControls(specs) {
  const box = $("tunables");
  box.textContent = "";
  const groups = {};
  const titles = { solver: "Solver", leds: "LED pipeline", view: "View" };
  for (const spec of specs) {
    if (!groups[spec.group]) {
      const fs = document.createElement("fieldset");
      const lg = document.createElement("legend");
      lg.textContent = titles[spec.group] || spec.group;
      fs.appendChild(lg);
      const grid = document.createElement("div");
      grid.className = "tun";
      fs.appendChild(grid);
      box.appendChild(fs);
      groups[spec.group] = grid;
    }
    const grid = groups[spec.group];
    const label = document.createElement("label");
    label.textContent = spec.key.split(".")[1];
    label.title = `${spec.key}: ${spec.help}${spec.unit ? ` (${spec.unit})` : ""}`;
    const out = document.createElement("output");
    let el;
    if (spec.kind === "choice") {
      el = document.createElement("select");
      for (const c of spec.choices) {
        const o = document.createElement("option");
        o.value = c; o.textContent = c; el.appendChild(o);
      }
    } else if (spec.kind === "bool") {
      el = document.createElement("input"); el.type = "checkbox";
    } else if (spec.kind === "rgb") {
      el = document.createElement("input"); el.type = "color";
    } else {
      el = document.createElement("input"); el.type = "range";
      el.min = spec.lo; el.max = spec.hi; el.step = spec.step;
    }
    el.dataset.key = spec.key;
    el.dataset.kind = spec.kind;
    el.id = `tune-${spec.key.replace(".", "-")}`;
    el.title = label.title;
    el._out = out;
    setControl(el, spec.value);
    el.addEventListener(el.type === "range" ? "input" : "change", () => {
      const value = readControl(el);
      out.textContent = show(value);
      send({ cmd: "set", key: spec.key, value });
    });
    grid.appendChild(label); grid.appendChild(el); grid.appendChild(out);
  }
}

function setControl(el, value) {
  if (el.type === "checkbox") el.checked = !!value;
  else if (el.type === "color") el.value = "#" + value.map((v) => v.toString(16).padStart(2, "0")).join("");
  else el.value = value;
  if (el._out) el._out.textContent = show(value);
}

function readControl(el) {
  if (el.type === "checkbox") return el.checked;
  if (el.type === "color") return [1, 3, 5].map((i) => parseInt(el.value.substr(i, 2), 16));
  if (el.dataset.kind === "int") return parseInt(el.value, 10);
  if (el.dataset.kind === "float") return parseFloat(el.value);
  return el.value;
}

function show(v) {
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : v.toPrecision(3);
  if (Array.isArray(v)) return v.join(",");
  return String(v);
}

// --- drawing ------------------------------------------------------------------------------

function linearTaps(nIn, nOut) {
  // Cell-centred bilinear taps, as the renderer's resampling uses.
  const i0 = new Int32Array(nOut), i1 = new Int32Array(nOut), w = new Float32Array(nOut);
  for (let o = 0; o < nOut; o++) {
    const c = Math.min(Math.max((o + 0.5) * nIn / nOut - 0.5, 0), nIn - 1);
    i0[o] = Math.floor(c); i1[o] = Math.min(i0[o] + 1, nIn - 1); w[o] = c - i0[o];
  }
  return { i0, i1, w };
}

function drawField(f) {
  const W = fieldCanvas.width, H = fieldCanvas.height, gw = f.gw, gh = f.gh;
  if (!live.taps || live.taps.key !== `${gw}x${gh}`) {
    live.taps = { key: `${gw}x${gh}`, x: linearTaps(gw, W), y: linearTaps(gh, H),
                  rows: new Float32Array(gh * W) };
  }
  const { x: tx, y: ty, rows } = live.taps;
  const scale = 1 / live.hello.density_scale;
  const thr = live.status ? live.status.values["render.threshold"] : 0.5;
  const deep = live.hello.render.deep_density;
  const rho = live.rho, d = f.density;
  // Rows first, then columns: two taps a pixel instead of four.
  for (let gy = 0; gy < gh; gy++) {
    const base = gy * gw, out = gy * W;
    for (let x = 0; x < W; x++) {
      const wx = tx.w[x];
      rows[out + x] = (d[base + tx.i0[x]] * (1 - wx) + d[base + tx.i1[x]] * wx) * scale;
    }
  }
  for (let y = 0; y < H; y++) {
    const a = ty.i0[y] * W, b = ty.i1[y] * W, wy = ty.w[y], out = y * W;
    for (let x = 0; x < W; x++) rho[out + x] = rows[a + x] * (1 - wy) + rows[b + x] * wy;
  }
  const px = live.image.data, water = live.water, span = 1 / (deep - thr);
  const [br, bg, bb] = BACKGROUND;
  for (let y = 0; y < H; y++) {
    const up = (y > 0 ? y - 1 : 0) * W, down = (y < H - 1 ? y + 1 : H - 1) * W, row = y * W;
    for (let x = 0; x < W; x++) {
      const i = row + x, r = rho[i];
      // Coverage of the free surface over one pixel: distance to the iso-line / gradient.
      const gx = (rho[row + (x < W - 1 ? x + 1 : x)] - rho[row + (x > 0 ? x - 1 : x)]) * 0.5;
      const gy = (rho[down + x] - rho[up + x]) * 0.5;
      const grad = Math.max(Math.sqrt(gx * gx + gy * gy), 1e-4);
      let a = (r - thr) / grad + 0.5;
      a = a < 0 ? 0 : a > 1 ? 1 : a;
      let t = (r - thr) * span;
      t = t < 0 ? 0 : t > 1 ? 1 : t;
      const k = ((t * 255 + 0.5) | 0) * 3, o = i * 4;
      px[o] = br + a * (water[k] - br);
      px[o + 1] = bg + a * (water[k + 1] - bg);
      px[o + 2] = bb + a * (water[k + 2] - bb);
      px[o + 3] = 255;
    }
  }
  const ctx = fieldCanvas.getContext("2d");
  ctx.putImageData(live.image, 0, 0);
  // Solid boxes where the solver has them at this frame's time (lower/upper + amplitude *
  // sin(2 pi frequency t)), in the renderer's obstacle colour.
  const [bw, bh] = live.hello.box;
  ctx.fillStyle = `rgb(${OBSTACLE})`;
  for (const o of live.hello.obstacles) {
    const s = Math.sin(2 * Math.PI * o.frequency * f.t);
    const x0 = o.lower[0] + o.amplitude[0] * s, y0 = o.lower[1] + o.amplitude[1] * s;
    const x1 = o.upper[0] + o.amplitude[0] * s, y1 = o.upper[1] + o.amplitude[1] * s;
    ctx.fillRect(x0 / bw * W, (1 - y1 / bh) * H, (x1 - x0) / bw * W, (y1 - y0) / bh * H);
  }
  ctx.strokeStyle = `rgb(${WALL})`;
  ctx.lineWidth = 2;
  ctx.strokeRect(1, 1, W - 2, H - 2);
  drawArrow(ctx, W - 26, 26, 18, f.gx, f.gy);
}

function drawArrow(ctx, cx, cy, r, gx, gy) {
  ctx.save();
  ctx.fillStyle = "rgba(0,0,0,0.55)";
  ctx.beginPath(); ctx.arc(cx, cy, r, 0, 2 * Math.PI); ctx.fill();
  ctx.strokeStyle = ctx.fillStyle = "rgb(235,235,240)";
  const n = Math.hypot(gx, gy);
  if (n < 1e-9) {
    ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(cx, cy, r * 0.36, 0, 2 * Math.PI); ctx.stroke();
  } else {
    const ux = gx / n, uy = -gy / n;             // sim y-up -> canvas y-down
    const tip = [cx + ux * r * 0.68, cy + uy * r * 0.68];
    const base = [cx - ux * r * 0.68, cy - uy * r * 0.68];
    const neck = [tip[0] - ux * r * 0.44, tip[1] - uy * r * 0.44];
    ctx.lineWidth = Math.max(2, r / 5);
    ctx.beginPath(); ctx.moveTo(...base); ctx.lineTo(...neck); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(...tip);
    ctx.lineTo(neck[0] - uy * r * 0.27, neck[1] + ux * r * 0.27);
    ctx.lineTo(neck[0] + uy * r * 0.27, neck[1] - ux * r * 0.27);
    ctx.closePath(); ctx.fill();
  }
  ctx.restore();
}

function drawLeds(f) {
  const ctx = ledCanvas.getContext("2d");
  const hello = live.hello, mask = hello.leds.mask, light = live.light;
  const p = LED_PITCH, radius = 0.5 * hello.render.led_dot * p, glow = hello.render.led_glow;
  ctx.fillStyle = "#000";
  ctx.fillRect(0, 0, ledCanvas.width, ledCanvas.height);
  const dots = [];
  for (let y = 0; y < f.h; y++) {
    for (let x = 0; x < f.w; x++) {
      if (!mask[y][x]) continue;
      const o = (y * f.w + x) * 3;
      const v = [f.rgb[o], f.rgb[o + 1], f.rgb[o + 2]];
      const lit = v[0] || v[1] || v[2];
      let c = UNLIT;
      if (lit) {
        if (hello.render.led_as_light) {
          // PWM duty is linear light: sRGB-encode it, with the dark package behind a dim LED.
          const s = v.map((u) => light[u]);
          const m = Math.max(...s) / 255;
          c = s.map((u, k) => Math.min(255, Math.round(u + UNLIT[k] * (1 - m))));
        } else c = v;
      }
      dots.push([x * p + p / 2, y * p + p / 2, c, lit]);
    }
  }
  if (glow > 0) {
    // Halos first, dots over them: the glow goes around a lit LED, never over its neighbour.
    // A radial gradient is far cheaper to draw than a shadow blur.
    for (const [cx, cy, c, lit] of dots) {
      if (!lit) continue;
      const g = ctx.createRadialGradient(cx, cy, radius * 0.8, cx, cy, p * 0.75);
      g.addColorStop(0, `rgba(${c},${0.55 * glow})`);
      g.addColorStop(1, `rgba(${c},0)`);
      ctx.fillStyle = g;
      ctx.fillRect(cx - p, cy - p, 2 * p, 2 * p);
    }
  }
  for (const [cx, cy, c] of dots) {
    ctx.fillStyle = `rgb(${c})`;
    ctx.beginPath();
    ctx.arc(cx, cy, radius, 0, 2 * Math.PI);
    ctx.fill();
  }
}

function drawDial() {
  const ctx = dial.getContext("2d"), c = dial.width / 2, R = c - 6;
  ctx.clearRect(0, 0, dial.width, dial.height);
  ctx.strokeStyle = "#343a4a"; ctx.lineWidth = 1;
  for (const k of [0.5, 1]) { ctx.beginPath(); ctx.arc(c, c, R * k, 0, 2 * Math.PI); ctx.stroke(); }
  ctx.fillStyle = "#7f8596"; ctx.font = "10px sans-serif"; ctx.textAlign = "center";
  ctx.fillText("1 g", c, c - R * 0.5 - 3); ctx.fillText("2 g", c, c - R + 11);
  // The gravity the simulation got (any input), in g; before the first frame, the page's own.
  let [gx, gy] = live.tilt;
  const mag = live.status ? live.status.values["gravity.magnitude"] : 0;
  if (live.frame && mag > 0) [gx, gy] = [live.frame.gx / mag, live.frame.gy / mag];
  const m = Math.min(Math.hypot(gx, gy), 2);
  const a = Math.atan2(gy, gx);
  const ex = c + Math.cos(a) * R * m / 2, ey = c - Math.sin(a) * R * m / 2;
  ctx.strokeStyle = "#5fb4ff"; ctx.lineWidth = 3;
  ctx.beginPath(); ctx.moveTo(c, c); ctx.lineTo(ex, ey); ctx.stroke();
  ctx.fillStyle = "#5fb4ff"; ctx.beginPath(); ctx.arc(ex, ey, 5, 0, 2 * Math.PI); ctx.fill();
  const deg = Math.round(a * 180 / Math.PI);
  const from = live.status ? live.status.tilt_source : "";
  const lines = [`gravity ${deg}°`, `${m.toFixed(2)} g`];
  const box = $("dialtext");
  box.textContent = "";
  for (const [i, text] of lines.entries()) {
    if (i) box.appendChild(document.createElement("br"));
    box.appendChild(document.createTextNode(text));
  }
  if (from) {
    const small = document.createElement("small");
    small.textContent = `from ${from}`;
    box.appendChild(document.createElement("br"));
    box.appendChild(small);
  }
}

function drawStats() {
  const f = live.frame, hello = live.hello, st = live.status;
  if (!f || !hello) return;
  $("caption").textContent =
    `t=${f.t.toFixed(2)} s  frame ${f.index}  lit ${f.lit}/${hello.leds.count}  ${Math.round(f.ma)} mA`;
  const mean = live.currents.reduce((s, c) => s + c[1], 0) / Math.max(1, live.currents.length);
  const battery = st ? st.battery_mah : 0;
  const hours = mean > 0 && battery > 0 ? `${(battery / mean).toFixed(1)} h on ${battery} mAh` : "";
  $("stats").textContent =
    `page ${live.fps} fps · simulation ${f.simFps.toFixed(1)} fps (target ${hello.fps}) · ` +
    `CPU ${f.cpu.toFixed(2)} cores · LEDs ${Math.round(f.ma)} mA now, ${Math.round(mean)} mA ` +
    `mean over 10 s${hours ? " · " + hours : ""}${f.flags & 2 ? " · current limited" : ""}` +
    (live.latencies.length ? ` · key → LEDs ${Math.round(live.latencies[live.latencies.length - 1])} ms` : "");
}

function animate() {
  if (live.fresh && live.hello) {
    live.fresh = false;
    const t0 = performance.now();
    drawField(live.frame);
    const t1 = performance.now();
    drawLeds(live.frame);
    const t2 = performance.now();
    live.drawMs = [t1 - t0, t2 - t1];
    drawStats();
    drawDial();
    live.drawn++;
  }
  requestAnimationFrame(animate);
}

// --- input --------------------------------------------------------------------------------

function setTilt(gx, gy, source) {
  live.tilt = [gx, gy];
  send({ cmd: "tilt", gx, gy, source });
  drawDial();
}

const ARROWS = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, 1], ArrowDown: [0, -1] };
const held = new Set();
window.addEventListener("keydown", (ev) => {
  if (!(ev.key in ARROWS) || ev.target.tagName === "INPUT" || ev.target.tagName === "SELECT") return;
  ev.preventDefault();
  held.add(ev.key);
  let x = 0, y = 0;
  for (const k of held) { x += ARROWS[k][0]; y += ARROWS[k][1]; }
  const n = Math.hypot(x, y);
  if (n === 0) return;
  if (!ev.repeat && live.frame) {
    live.pendingKey = { t: ev.timeStamp, led: Uint8Array.from(live.frame.rgb),
                        angle: Math.atan2(y, x), input: null };
  }
  setTilt(live.magnitude * x / n, live.magnitude * y / n, "keys");
});
window.addEventListener("keyup", (ev) => held.delete(ev.key));
window.addEventListener("blur", () => held.clear());

function dialDrag(ev) {
  const r = dial.getBoundingClientRect(), c = r.width / 2, R = c - 6 * r.width / dial.width;
  const dx = (ev.clientX - r.left - c) / R, dy = -(ev.clientY - r.top - c) / R;
  const m = Math.min(Math.hypot(dx, dy), 1) * 2;
  const a = Math.atan2(dy, dx);
  live.magnitude = m;
  setTilt(m * Math.cos(a), m * Math.sin(a), "dial");
}
dial.addEventListener("pointerdown", (ev) => { dial.setPointerCapture(ev.pointerId); dialDrag(ev); });
dial.addEventListener("pointermove", (ev) => { if (dial.hasPointerCapture(ev.pointerId)) dialDrag(ev); });

// Dragging on the LED view tilts the patch towards the pointer (seen from the view's centre),
// keeping the magnitude the dial set.
function ledDrag(ev) {
  const r = ledCanvas.getBoundingClientRect();
  const dx = ev.clientX - r.left - r.width / 2, dy = -(ev.clientY - r.top - r.height / 2);
  const n = Math.hypot(dx, dy);
  if (n < 4) return;
  setTilt(live.magnitude * dx / n, live.magnitude * dy / n, "drag");
}
ledCanvas.addEventListener("pointerdown", (ev) => { ledCanvas.setPointerCapture(ev.pointerId); ledDrag(ev); });
ledCanvas.addEventListener("pointermove", (ev) => { if (ledCanvas.hasPointerCapture(ev.pointerId)) ledDrag(ev); });

fieldCanvas.addEventListener("pointerdown", (ev) => {
  if (!live.hello) return;
  const r = fieldCanvas.getBoundingClientRect(), [bw, bh] = live.hello.box;
  send({ cmd: "push", x: (ev.clientX - r.left) / r.width * bw,
         y: (1 - (ev.clientY - r.top) / r.height) * bh, pull: ev.shiftKey });
});

// A phone: DeviceOrientation gives the Euler angles of the screen; gravity in the screen's
// plane is (cos(beta) sin(gamma), -sin(beta)) in g (x right, y up the screen), turned by the
// screen's own rotation. Browsers deliver it only in a secure context (HTTPS or localhost).
let lastPhone = 0;
function onOrientation(ev) {
  if (ev.beta === null || ev.gamma === null) return;   // desktops send one empty event
  const now = performance.now();
  if (now - lastPhone < 30) return;
  lastPhone = now;
  const b = ev.beta * Math.PI / 180, g = ev.gamma * Math.PI / 180;
  let x = Math.cos(b) * Math.sin(g), y = -Math.sin(b);
  const turn = ((screen.orientation && screen.orientation.angle) || 0) * Math.PI / 180;
  // Turned by angle counter-clockwise, the device's axes turn with it: its +x is the screen's
  // up at 90 degrees, so a vector's screen components are its device components rotated.
  [x, y] = [x * Math.cos(turn) - y * Math.sin(turn), x * Math.sin(turn) + y * Math.cos(turn)];
  setTilt(x, y, "phone");
}
function enablePhone() {
  if (!window.isSecureContext) {
    addNotice("phone tilt needs HTTPS: start taichi-pbf live with --cert and --key (docs/live.md)", true);
    return;
  }
  if (typeof DeviceOrientationEvent === "undefined") {
    addNotice("this browser has no DeviceOrientation", true);
    return;
  }
  const go = () => { window.addEventListener("deviceorientation", onOrientation); addNotice("phone tilt on", false); };
  if (typeof DeviceOrientationEvent.requestPermission === "function") {
    DeviceOrientationEvent.requestPermission().then((s) => s === "granted" ? go()
      : addNotice("phone tilt: permission refused", true));
  } else go();
}
$("phone").addEventListener("click", enablePhone);
$("snapshot").href = `/snapshot.png${WITH_TOKEN}`;
$("record").addEventListener("click", () => send({ cmd: "record" }));
$("reset").addEventListener("click", () => send({ cmd: "reset" }));

drawDial();
connect();
requestAnimationFrame(animate);
setInterval(() => { if (live.frame) drawStats(); }, 500);
