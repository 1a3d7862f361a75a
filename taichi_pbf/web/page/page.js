"use strict";
// taichi-pbf web: the firmware's C (compiled to WebAssembly, inlined below) driven by the
// phone's accelerometer, or by drag, arrow keys and a shake button. No second solver here:
// this script only feeds accelerations in and draws the bytes and positions that come out.
(() => {
  const D = {{DATA}};
  const $ = (id) => document.getElementById(id);
  const status = $("input"), stats = $("stats"), tiltButton = $("tilt");
  const ledCanvas = $("leds"), fluidCanvas = $("fluid");
  const page = { ready: false, raf: 0, frames: 0, source: "", reason: "", error: "", simMs: 0,
                 drawMs: 0 };
  window.pbfPage = page;

  // --- input: one acceleration (in g, along the patch's x right and y up) --------------------
  // The manual tilt starts as the config's "down", which the firmware also uses before its
  // first IMU reading.
  let manual = { x: D.down[0], y: D.down[1] };
  let motion = null;            // the latest DeviceMotion reading, in g
  let shakeUntil = 0, shakeFrom = 0;
  const SHAKE_S = 0.6, SHAKE_G = 2.5, SHAKE_HZ = 4;

  function say(source, reason) {
    page.source = source;
    if (reason !== undefined) page.reason = reason;
    status.textContent = "Input: " + source + (page.reason ? " (" + page.reason + ")" : "");
  }

  function fallback(reason) {
    motion = null;
    say("drag, arrow keys, Shake", reason);
  }

  // DeviceMotion: accelerationIncludingGravity is the reading of an accelerometer at rest
  // (+9.81 m/s^2 up the screen when the phone is held upright), the same sense as the MPU-6050's
  // reading that the firmware turns into gravity.
  function onMotion(e) {
    const a = e.accelerationIncludingGravity;
    if (!a || a.x === null || a.y === null || !isFinite(a.x) || !isFinite(a.y)) return;
    motion = { x: a.x / 9.80665, y: a.y / 9.80665 };
    if (page.source !== "phone tilt") say("phone tilt", "DeviceMotion");
  }

  function listen() {
    say("waiting for the motion sensor", "");
    window.addEventListener("devicemotion", onMotion);
    // A browser with the API but no sensor sends nothing (or readings without values).
    setTimeout(() => { if (!motion) fallback("no motion sensor: no DeviceMotion readings"); },
               1500);
  }

  function startInput() {
    if (!window.isSecureContext) {
      fallback("not a secure context: the motion sensor needs https or localhost");
    } else if (typeof DeviceMotionEvent === "undefined") {
      fallback("no motion sensor: this browser has no DeviceMotion");
    } else if (typeof DeviceMotionEvent.requestPermission === "function") {
      // iOS: the permission can only be asked for from a tap.
      tiltButton.hidden = false;
      fallback("tap \u201cUse the phone's tilt\u201d to allow the motion sensor");
    } else {
      listen();
    }
  }

  tiltButton.addEventListener("click", () => {
    let asked;
    try {
      asked = DeviceMotionEvent.requestPermission();
    } catch (err) {
      fallback("motion permission refused: " + err.message);
      return;
    }
    Promise.resolve(asked).then((state) => {
      if (state === "granted") {
        tiltButton.hidden = true;
        listen();
      } else {
        fallback("motion permission refused");
      }
    }, (err) => fallback("motion permission refused: " + (err && err.message || err)));
  });

  function useManual(how) {
    if (motion) return; // the phone's own tilt wins while it reports
    say(how, page.reason);
  }

  // Drag: the fluid falls the way the pointer moves from where it went down.
  let dragFrom = null;
  for (const c of [ledCanvas, fluidCanvas]) {
    c.addEventListener("pointerdown", (e) => {
      dragFrom = { x: e.clientX, y: e.clientY };
      c.setPointerCapture(e.pointerId);
    });
    c.addEventListener("pointermove", (e) => {
      if (!dragFrom) return;
      const dx = e.clientX - dragFrom.x, dy = dragFrom.y - e.clientY, len = Math.hypot(dx, dy);
      if (len < 8) return;
      // gravity = -scale * reading: the reading points away from where the fluid goes.
      manual = { x: -dx / len, y: -dy / len };
      useManual("drag");
    });
    c.addEventListener("pointerup", () => { dragFrom = null; });
    c.addEventListener("pointercancel", () => { dragFrom = null; });
  }

  const KEYS = { ArrowLeft: [1, 0], ArrowRight: [-1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] };
  window.addEventListener("keydown", (e) => {
    const k = KEYS[e.key];
    if (!k) return;
    e.preventDefault();
    manual = { x: k[0], y: k[1] };
    useManual("arrow keys");
  });

  $("shake").addEventListener("click", () => {
    shakeFrom = performance.now() / 1000;
    shakeUntil = shakeFrom + SHAKE_S;
  });

  function reading(t) {
    const a = motion || manual;
    let x = a.x, y = a.y;
    if (t < shakeUntil) x += SHAKE_G * Math.sin(2 * Math.PI * SHAKE_HZ * (t - shakeFrom));
    return [x, y];
  }

  // --- the module ---------------------------------------------------------------------------
  const bin = atob(D.wasm), bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);

  let X = null, wire = null, xy = null;

  function views() {
    // Views onto the module's memory (they go stale if the memory ever grows; it does not:
    // the C allocates nothing).
    const buf = X.memory.buffer;
    wire = new Uint8Array(buf, X.web_wire(), D.count * 3);
    xy = new Float32Array(buf, X.web_positions(), D.n * 2);
  }

  // --- drawing: pixels written into ImageData (a canvas path of a few hundred discs costs
  // more to rasterise, on a phone or in software, than the whole simulation) ----------------
  const where = new Int32Array(D.count).fill(-1); // wire index -> cell (row * width + col)
  D.index.forEach((k, cell) => { if (k >= 0) where[k] = cell; });

  // A disc's coverage of each pixel of an s x s tile (4 x 4 samples a pixel).
  function disc(s, radius) {
    const cov = new Float32Array(s * s), c = s / 2;
    for (let y = 0; y < s; y++)
      for (let x = 0; x < s; x++) {
        let n = 0;
        for (let v = 0; v < 4; v++)
          for (let u = 0; u < 4; u++)
            n += Math.hypot(x + (u + 0.5) / 4 - c, y + (v + 0.5) / 4 - c) <= radius;
        cov[y * s + x] = n / 16;
      }
    return cov;
  }

  // Pixels are written as 32-bit words (RGBA in memory on every little-endian machine).
  const pack = (r, g, b) => ((255 << 24) | (b << 16) | (g << 8) | r) >>> 0;

  const P = Math.max(6, Math.floor(128 / Math.max(D.width, D.height))); // pixels an LED
  ledCanvas.width = D.width * P;
  ledCanvas.height = D.height * P;
  const lctx = ledCanvas.getContext("2d");
  const ledImage = lctx.createImageData(D.width * P, D.height * P);
  const ledPx = new Uint32Array(ledImage.data.buffer);
  // Each LED's pixels and their coverage: the dot is 0.7 of the pitch, as the run draws it.
  const ledDot = disc(P, 0.35 * P), ledPixels = [];
  for (let k = 0; k < D.count; k++) {
    const cell = where[k], offs = [], cov = [];
    if (cell >= 0) {
      const x0 = (cell % D.width) * P, y0 = Math.floor(cell / D.width) * P;
      for (let y = 0; y < P; y++)
        for (let x = 0; x < P; x++)
          if (ledDot[y * P + x] > 0) {
            offs.push((y0 + y) * D.width * P + x0 + x);
            cov.push(ledDot[y * P + x]);
          }
    }
    ledPixels.push([Int32Array.from(offs), Float32Array.from(cov)]);
  }

  function drawLeds() {
    ledPx.fill(pack(0, 0, 0));
    const rgb = [0, 0, 0];
    for (let k = 0; k < D.count; k++) {
      const [offs, cov] = ledPixels[k];
      for (let j = 0; j < 3; j++) rgb[D.order[j]] = wire[3 * k + j]; // wire byte j = channel
      // PWM duty is linear light: sRGB-encode it, the unlit package showing through.
      const r = D.srgb[rgb[0]], g = D.srgb[rgb[1]], b = D.srgb[rgb[2]];
      const m = 1 - Math.max(r, g, b) / 255;
      const cr = r + D.unlit[0] * m, cg = g + D.unlit[1] * m, cb = b + D.unlit[2] * m;
      for (let i = 0; i < offs.length; i++) {
        const a = cov[i];
        ledPx[offs[i]] = pack(cr * a | 0, cg * a | 0, cb * a | 0);
      }
    }
    lctx.putImageData(ledImage, 0, 0);
  }

  const FW = 128, FH = Math.max(16, Math.round(FW * D.box[1] / D.box[0])), S = FW / D.box[0];
  fluidCanvas.width = FW;
  fluidCanvas.height = FH;
  const fctx = fluidCanvas.getContext("2d"), fluidImage = fctx.createImageData(FW, FH);
  const fluidPx = new Uint32Array(fluidImage.data.buffer);
  const R = Math.max(1.2, 0.7 * D.radius * S), T = 2 * Math.ceil(R) + 2;
  const dot = Uint8Array.from(disc(T, R), (a) => Math.round(255 * a));
  const cover = new Uint8Array(FW * FH), solid = new Uint8Array(FW * FH);
  for (const o of D.obstacles)
    for (let y = Math.max(0, Math.floor(FH - o[3] * S)); y < Math.min(FH, FH - o[1] * S); y++)
      for (let x = Math.max(0, Math.floor(o[0] * S)); x < Math.min(FW, o[2] * S); x++)
        solid[y * FW + x] = 1;
  // Colour by coverage (the low byte of the index) over the background or an obstacle (256 up).
  const lut = new Uint32Array(512);
  [[5, 7, 12], [42, 42, 52]].forEach((base, k) => {
    for (let a = 0; a < 256; a++)
      lut[256 * k + a] = pack(...base.map((v, j) => Math.round(v + ([70, 180, 240][j] - v) * a / 255)));
  });
  const ground = Uint16Array.from(solid, (v) => v << 8);

  function drawFluid() {
    cover.fill(0);
    for (let i = 0; i < D.n; i++) {
      const x0 = Math.round(xy[2 * i] * S - T / 2), y0 = Math.round(FH - xy[2 * i + 1] * S - T / 2);
      for (let y = 0; y < T; y++) {
        const yy = y0 + y;
        if (yy < 0 || yy >= FH) continue;
        for (let x = 0; x < T; x++) {
          const xx = x0 + x, a = dot[y * T + x];
          if (xx < 0 || xx >= FW) continue;
          const o = yy * FW + xx;
          if (a > cover[o]) cover[o] = a;
        }
      }
    }
    for (let o = 0; o < cover.length; o++) fluidPx[o] = lut[ground[o] | cover[o]];
    fctx.putImageData(fluidImage, 0, 0);
  }

  // --- the frame clock: render.fps frames a second of real time ---------------------------
  let t0 = 0, done = 0, last = 0, lastCount = 0, rate = 0;

  function simulate(t) {
    const before = done;
    const due = Math.floor((t - t0) * D.fps);
    if (due - done > 4) done = due - 1; // fell behind (a background tab): drop, do not race
    while (done < due) {
      const a = reading(t);
      X.web_set_accel(a[0], a[1]);
      X.web_frame();
      done++;
      page.frames++;
    }
    return done !== before;
  }

  function tick(ms) {
    const t = ms / 1000;
    page.raf++;
    const a = performance.now();
    const moved = simulate(t);
    const b = performance.now();
    if (moved) {
      drawLeds();
      drawFluid();
    }
    page.simMs += b - a;
    page.drawMs += performance.now() - b;
    if (t - last >= 1) {
      rate = (page.raf - lastCount) / (t - last);
      last = t;
      lastCount = page.raf;
      const g = [X.web_gravity_x(), X.web_gravity_y()].map((v) => Math.round(v) || 0);
      stats.textContent = rate.toFixed(0) + " fps, frame " + page.frames + ", " +
        X.web_current_ma().toFixed(0) + " mA, gravity (" + g[0] + ", " + g[1] + ")";
    }
    requestAnimationFrame(tick);
  }

  function restart() {
    X.web_init();
    t0 = performance.now() / 1000;
    done = 0;
  }

  // For the tests: the page's own module from a fresh start under a scripted reading per
  // frame ([ax, ay] in g, or null for none); the wire bytes of every frame as hex. The live
  // view restarts afterwards.
  page.replay = (script) => {
    X.web_init();
    const out = [];
    for (const a of script) {
      if (a) X.web_set_accel(a[0], a[1]);
      X.web_frame();
      let hex = "";
      for (const b of wire) hex += (b < 16 ? "0" : "") + b.toString(16);
      out.push(hex);
    }
    restart();
    return out;
  };

  // The gravity of the last frame (sim units/s^2), as the firmware's filter left it.
  page.gravity = () => [X.web_gravity_x(), X.web_gravity_y()];

  $("restart").addEventListener("click", () => restart());

  WebAssembly.instantiate(bytes, {}).then(({ instance }) => {
    X = instance.exports;
    views();
    restart();
    startInput();
    page.ready = true;
    requestAnimationFrame(tick);
  }, (err) => {
    page.error = String(err);
    status.textContent = "WebAssembly could not start: " + err;
  });
})();
