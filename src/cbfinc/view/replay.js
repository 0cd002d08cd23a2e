// cbfinc replay: a minimal WebGL 1 renderer for one plan (no libraries, no network).
// Written for cbfinc (MIT). Data: the JSON in <script id="cbfinc-data">, built by
// cbfinc/view/replay.py. Z is up; lengths in metres, times in seconds.
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("cbfinc-data").textContent);
  const b64 = (s, Type) => {
    const bin = atob(s), buf = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) buf[i] = bin.charCodeAt(i);
    return new Type(buf.buffer);
  };
  const times = b64(D.times, Float32Array), T = times.length, L = D.meshes.length;
  const poses = b64(D.poses, Float32Array);          // (T, L, 16) column-major
  const tip = b64(D.tip, Float32Array);              // (T, 3)
  const tree = D.tree ? b64(D.tree, Float32Array) : new Float32Array(0);  // (E, 2, 3)

  // ------------------------------------------------------------------ matrices (column-major)
  const mul = (a, b) => {
    const o = new Float32Array(16);
    for (let c = 0; c < 4; c++) for (let r = 0; r < 4; r++) {
      let s = 0;
      for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
      o[c * 4 + r] = s;
    }
    return o;
  };
  const perspective = (fovy, aspect, near, far) => {
    const f = 1 / Math.tan(fovy / 2), o = new Float32Array(16);
    o[0] = f / aspect; o[5] = f; o[10] = (far + near) / (near - far); o[11] = -1;
    o[14] = 2 * far * near / (near - far);
    return o;
  };
  const lookAt = (e, c, u) => {
    let z = [e[0] - c[0], e[1] - c[1], e[2] - c[2]];
    let n = Math.hypot(...z); z = z.map(v => v / n);
    let x = [u[1] * z[2] - u[2] * z[1], u[2] * z[0] - u[0] * z[2], u[0] * z[1] - u[1] * z[0]];
    n = Math.hypot(...x); x = x.map(v => v / n);
    const y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]];
    const d = (a) => -(a[0] * e[0] + a[1] * e[1] + a[2] * e[2]);
    return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
                             d(x), d(y), d(z), 1]);
  };
  const I4 = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);

  // ------------------------------------------------------------------ GL set-up
  const canvas = document.getElementById("cbfinc-canvas");
  const gl = canvas.getContext("webgl", {antialias: true, preserveDrawingBuffer: true});
  if (!gl) { document.getElementById("cbfinc-info").textContent = "WebGL is not available"; return; }
  const big = gl.getExtension("OES_element_index_uint");
  const shader = (type, src) => {
    const s = gl.createShader(type);
    gl.shaderSource(s, src); gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  };
  const prog = gl.createProgram();
  gl.attachShader(prog, shader(gl.VERTEX_SHADER,
    "attribute vec3 aPos; attribute vec3 aNrm; uniform mat4 uVP; uniform mat4 uM;" +
    "varying vec3 vN; void main(){ vN = mat3(uM) * aNrm; gl_Position = uVP * uM * vec4(aPos, 1.0); }"));
  gl.attachShader(prog, shader(gl.FRAGMENT_SHADER,
    "precision mediump float; varying vec3 vN; uniform vec4 uColor; uniform float uLit;" +
    "void main(){ vec3 n = normalize(vN); float d = max(dot(n, normalize(vec3(0.4, 0.3, 1.0))), 0.0);" +
    " float e = abs(dot(n, normalize(vec3(-0.6, -0.8, 0.3))));" +
    " vec3 c = uColor.rgb * (0.35 + 0.5 * d + 0.25 * e);" +
    " gl_FragColor = vec4(mix(uColor.rgb, c, uLit), uColor.a); }"));
  gl.linkProgram(prog);
  gl.useProgram(prog);
  const aPos = gl.getAttribLocation(prog, "aPos"), aNrm = gl.getAttribLocation(prog, "aNrm");
  const uVP = gl.getUniformLocation(prog, "uVP"), uM = gl.getUniformLocation(prog, "uM");
  const uColor = gl.getUniformLocation(prog, "uColor"), uLit = gl.getUniformLocation(prog, "uLit");

  // a triangle soup with flat normals from an indexed mesh
  const soup = (v, f) => {
    const out = new Float32Array(f.length * 6);
    for (let i = 0; i < f.length; i += 3) {
      const a = f[i] * 3, b = f[i + 1] * 3, c = f[i + 2] * 3;
      const ux = v[b] - v[a], uy = v[b + 1] - v[a + 1], uz = v[b + 2] - v[a + 2];
      const wx = v[c] - v[a], wy = v[c + 1] - v[a + 1], wz = v[c + 2] - v[a + 2];
      let nx = uy * wz - uz * wy, ny = uz * wx - ux * wz, nz = ux * wy - uy * wx;
      const n = Math.hypot(nx, ny, nz) || 1; nx /= n; ny /= n; nz /= n;
      for (let k = 0; k < 3; k++) {
        const p = f[i + k] * 3, o = (i + k) * 6;
        out[o] = v[p]; out[o + 1] = v[p + 1]; out[o + 2] = v[p + 2];
        out[o + 3] = nx; out[o + 4] = ny; out[o + 5] = nz;
      }
    }
    const buf = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.bufferData(gl.ARRAY_BUFFER, out, gl.STATIC_DRAW);
    return {buf, count: f.length};
  };
  const lineBuf = (pts) => {  // (2K, 3) segment end points; normals unused
    const out = new Float32Array(pts.length * 2);
    for (let i = 0; i < pts.length / 3; i++) {
      out.set(pts.subarray(i * 3, i * 3 + 3), i * 6); out[i * 6 + 5] = 1;
    }
    const buf = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.bufferData(gl.ARRAY_BUFFER, out, gl.STATIC_DRAW);
    return {buf, count: pts.length / 3};
  };
  const draw = (obj, mode, M, color, lit) => {
    gl.bindBuffer(gl.ARRAY_BUFFER, obj.buf);
    gl.enableVertexAttribArray(aPos); gl.enableVertexAttribArray(aNrm);
    gl.vertexAttribPointer(aPos, 3, gl.FLOAT, false, 24, 0);
    gl.vertexAttribPointer(aNrm, 3, gl.FLOAT, false, 24, 12);
    gl.uniformMatrix4fv(uM, false, M);
    gl.uniform4fv(uColor, color); gl.uniform1f(uLit, lit ? 1 : 0);
    gl.drawArrays(mode, 0, obj.count);
  };

  const meshes = D.meshes.map(m => {
    const v = b64(m.v, Float32Array), f = b64(m.f, m.u32 ? Uint32Array : Uint16Array);
    return Object.assign(soup(v, f), {color: new Float32Array([...m.color, 1])});
  });
  // the unit cube [-1, 1]^3 and its edges, scaled and placed per box
  const cv = new Float32Array([-1, -1, -1, 1, -1, -1, -1, 1, -1, 1, 1, -1, -1, -1, 1, 1, -1, 1, -1, 1, 1, 1, 1, 1]);
  const cf = new Uint16Array([0, 2, 3, 0, 3, 1, 4, 5, 7, 4, 7, 6, 0, 1, 5, 0, 5, 4, 2, 6, 7, 2, 7, 3, 0, 4, 6, 0, 6, 2, 1, 3, 7, 1, 7, 5]);
  const cube = soup(cv, cf);
  const ce = [0, 1, 2, 3, 4, 5, 6, 7, 0, 2, 1, 3, 4, 6, 5, 7, 0, 4, 1, 5, 2, 6, 3, 7];
  const cubeEdges = lineBuf(new Float32Array(ce.flatMap(i => [cv[i * 3], cv[i * 3 + 1], cv[i * 3 + 2]])));
  const grid = [];
  for (let i = -10; i <= 10; i++) {
    const s = i * 0.1;
    grid.push(s, -1, 0, s, 1, 0, -1, s, 0, 1, s, 0);
  }
  const gridLines = lineBuf(new Float32Array(grid));
  const tracePts = [];
  for (let i = 0; i + 1 < T; i++) tracePts.push(...tip.subarray(i * 3, i * 3 + 6));
  const trace = lineBuf(new Float32Array(tracePts));
  const treeLines = tree.length ? lineBuf(tree) : null;
  const boxes = D.boxes.map(b => ({half: b.half, rot: b.rot, center: b.center, vel: b.vel}));
  const boxM = (b, t) => {
    const c = [0, 1, 2].map(i => b.center[i] + b.vel[i] * t), R = b.rot, h = b.half, M = new Float32Array(16);
    for (let col = 0; col < 3; col++) for (let r = 0; r < 3; r++) M[col * 4 + r] = R[r * 3 + col] * h[col];
    M[12] = c[0]; M[13] = c[1]; M[14] = c[2]; M[15] = 1;
    return M;
  };
  // cylinders, spheres, capsules: their own surface meshes, placed (and moved) as boxes are
  const shapes = (D.shapes || []).map(s => Object.assign(
    soup(b64(s.v, Float32Array), b64(s.f, Uint16Array)), {half: [1, 1, 1], rot: s.rot, center: s.center, vel: s.vel}));

  // ------------------------------------------------------------------ camera and UI
  const cam = {az: D.camera.azimuth, el: D.camera.elevation, dist: D.camera.distance, target: D.camera.target};
  let drag = null;
  canvas.addEventListener("mousedown", e => { drag = [e.clientX, e.clientY]; });
  window.addEventListener("mouseup", () => { drag = null; });
  window.addEventListener("mousemove", e => {
    if (!drag) return;
    cam.az -= (e.clientX - drag[0]) * 0.01;
    cam.el = Math.max(-1.5, Math.min(1.5, cam.el + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY];
  });
  canvas.addEventListener("wheel", e => { e.preventDefault(); cam.dist *= Math.exp(e.deltaY * 0.001); }, {passive: false});

  const $ = id => document.getElementById(id);
  const slider = $("cbfinc-slider"), playBtn = $("cbfinc-play");
  const t0 = times[0], duration = times[T - 1] - times[0];
  let t = t0, playing = T > 1, last = null, frames = 0;
  slider.max = String(Math.max(duration, 1e-6));
  playBtn.onclick = () => { playing = !playing; last = null; };
  slider.oninput = () => { t = t0 + parseFloat(slider.value); playing = false; };
  const fmt = (x, scale, digits, unit) => (x === null || x === undefined) ? "–" : (x * scale).toFixed(digits) + unit;
  const frameAt = (time) => {  // last frame at or before ``time``
    let lo = 0, hi = T - 1;
    while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (times[mid] <= time) lo = mid; else hi = mid - 1; }
    return lo;
  };

  function render(now) {
    if (playing && last !== null) {
      t += (now - last) / 1000;
      if (t > t0 + duration) t = t0;  // loop
    }
    last = now;
    const w = canvas.clientWidth, hgt = canvas.clientHeight, dpr = window.devicePixelRatio || 1;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(hgt * dpr)) {
      canvas.width = Math.round(w * dpr); canvas.height = Math.round(hgt * dpr);
    }
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clearColor(0.97, 0.97, 0.98, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    const eye = [cam.target[0] + cam.dist * Math.cos(cam.el) * Math.cos(cam.az),
                 cam.target[1] + cam.dist * Math.cos(cam.el) * Math.sin(cam.az),
                 cam.target[2] + cam.dist * Math.sin(cam.el)];
    gl.uniformMatrix4fv(uVP, false, mul(perspective(0.8, canvas.width / canvas.height, 0.02, 50),
                                        lookAt(eye, cam.target, [0, 0, 1])));
    const k = frameAt(t), time = times[k];
    draw(gridLines, gl.LINES, I4, [0.8, 0.8, 0.82, 1], false);
    for (let l = 0; l < L; l++) {
      draw(meshes[l], gl.TRIANGLES, poses.subarray((k * L + l) * 16, (k * L + l + 1) * 16), meshes[l].color, true);
    }
    if ($("cbfinc-trace").checked) draw(trace, gl.LINES, I4, [0.1, 0.35, 0.85, 1], false);
    if (treeLines && $("cbfinc-tree").checked) draw(treeLines, gl.LINES, I4, [0.2, 0.65, 0.3, 0.8], false);
    for (const b of boxes) draw(cubeEdges, gl.LINES, boxM(b, time), [0.3, 0.3, 0.35, 1], false);
    gl.enable(gl.BLEND); gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA); gl.depthMask(false);
    for (const b of boxes) draw(cube, gl.TRIANGLES, boxM(b, time), [0.85, 0.35, 0.25, 0.35], true);
    for (const s of shapes) draw(s, gl.TRIANGLES, boxM(s, time), [0.85, 0.35, 0.25, 0.35], true);
    gl.depthMask(true); gl.disable(gl.BLEND);
    if (!playing || frames % 3 === 0) {
      slider.value = String(t - t0);
      $("cbfinc-time").textContent = `t = ${(t - t0).toFixed(2)} / ${duration.toFixed(2)} s`;
      $("cbfinc-readout").textContent =
        `clearance ${fmt(D.clearance[k], 1000, 1, " mm")}   h ${fmt(D.h[k], 1, 3, "")}   ` +
        `|u − u_nom| ${fmt(D.correction[k], 1, 3, " rad/s")}`;
      playBtn.textContent = playing ? "pause" : "play";
    }
    frames++;
    window.__replay.frames = frames; window.__replay.t = t - t0; window.__replay.frame = k;
    requestAnimationFrame(render);
  }
  window.__replay = {
    ready: true, frames: 0, duration, t: 0, frame: 0, shapes: shapes.length,
    setTime: (s) => { t = t0 + Math.max(0, Math.min(duration, s)); playing = false; },
    play: () => { playing = true; last = null; }, pause: () => { playing = false; },
  };
  $("cbfinc-title").textContent = D.title;
  requestAnimationFrame(render);
})();
