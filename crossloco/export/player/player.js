/* CrossLoco player: plays the rollout embedded in this page (crossloco/export/html_player.py writes the data) with
 * plain WebGL: no library, no network. World: Z up, metres, as in the simulation.
 *
 * The robot is drawn from the asset's primitive colliders (unit box / sphere / cylinder meshes, each with its
 * body-frame matrix), posed per frame by its body's recorded pose; the human as spheres and bone cylinders,
 * shifted by human_offset; s̄_root as a disc on the ground with its path; planar shadows on the ground.
 * window.crossloco is a small hook for tests and scripts (frame count, seek, the drawn base position). */
(function () {
  "use strict";

  const DATA = JSON.parse(document.getElementById("crossloco-data").textContent);
  const $ = (id) => document.getElementById(id);

  // ------------------------------------------------------------------------------------------ data
  function decode(spec) {
    const bin = atob(spec.base64);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    const view = new DataView(bytes.buffer);
    const out = new Float32Array(bin.length / 4);
    for (let i = 0; i < out.length; i++) out[i] = view.getFloat32(4 * i, true); // little-endian, any host
    return out;
  }
  const A = {};
  for (const key of Object.keys(DATA.arrays)) A[key] = decode(DATA.arrays[key]);
  const T = DATA.frames, FPS = DATA.fps, B = DATA.body_names.length, J = DATA.human_names.length;
  const NR = DATA.reward_terms.length;
  const OFF = DATA.human_offset;
  // the human at the robot's scale (clip_scale, what s̄_root and the reward see) or at its own size
  const ROBOT_SCALE = DATA.human_scale > 0 ? DATA.human_scale : 1;
  let humanScale = ROBOT_SCALE;
  const PLANNED = Math.max(T, (DATA.metrics && DATA.metrics.planned_steps) || T);
  const HAS_REF = !!A.root_ref;
  const term = (name) => DATA.reward_terms.indexOf(name);

  function bodyPos(k, b) { const i = (k * B + b) * 3; return [A.body_pos[i], A.body_pos[i + 1], A.body_pos[i + 2]]; }
  function bodyQuat(k, b) {
    const i = (k * B + b) * 4;
    return [A.body_quat[i], A.body_quat[i + 1], A.body_quat[i + 2], A.body_quat[i + 3]];
  }
  function humanPos(k, j) {
    const i = (k * J + j) * 3;
    const s = humanScale;
    return [s * A.human_pos[i] + OFF[0], s * A.human_pos[i + 1] + OFF[1], s * A.human_pos[i + 2] + OFF[2]];
  }
  function series(arr, stride, col) {
    const out = new Float32Array(T);
    for (let k = 0; k < T; k++) out[k] = arr[k * stride + col];
    return out;
  }
  const humanRoot = Math.max(0, DATA.human_parents.indexOf(-1));

  // ------------------------------------------------------------------------------------------ 4x4 matrices (column-major)
  const M4 = {
    mul(a, b) {
      const o = new Float32Array(16);
      for (let c = 0; c < 4; c++) for (let r = 0; r < 4; r++) {
        let s = 0;
        for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
        o[c * 4 + r] = s;
      }
      return o;
    },
    pose(p, q) { // translation p, rotation quaternion q (x, y, z, w)
      const [x, y, z, w] = q;
      return new Float32Array([
        1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w), 0,
        2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w), 0,
        2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y), 0,
        p[0], p[1], p[2], 1]);
    },
    basis(x, y, z, p) { return new Float32Array([...x, 0, ...y, 0, ...z, 0, ...p, 1]); },
    perspective(fovy, aspect, near, far) {
      const f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
      return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0]);
    },
    lookAt(eye, target, up) {
      const z = norm(sub(eye, target)), x = norm(cross(up, z)), y = cross(z, x);
      return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
        -dot(x, eye), -dot(y, eye), -dot(z, eye), 1]);
    },
  };
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function norm(a) { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; }
  function scale(a, s) { return [a[0] * s, a[1] * s, a[2] * s]; }
  function rgba(hex, alpha) {
    const v = parseInt(hex.slice(1), 16);
    return [((v >> 16) & 255) / 255, ((v >> 8) & 255) / 255, (v & 255) / 255, alpha === undefined ? 1 : alpha];
  }

  // ------------------------------------------------------------------------------------------ unit meshes
  function boxMesh() {
    const v = [], idx = [];
    const faces = [[[1, 0, 0], [0, 1, 0], [0, 0, 1]], [[-1, 0, 0], [0, 0, 1], [0, 1, 0]], [[0, 1, 0], [0, 0, 1], [1, 0, 0]],
      [[0, -1, 0], [1, 0, 0], [0, 0, 1]], [[0, 0, 1], [1, 0, 0], [0, 1, 0]], [[0, 0, -1], [0, 1, 0], [1, 0, 0]]];
    for (const [n, u, w] of faces) {
      const base = v.length / 6;
      for (const [su, sw] of [[-1, -1], [1, -1], [1, 1], [-1, 1]]) {
        for (let i = 0; i < 3; i++) v.push(0.5 * (n[i] + su * u[i] + sw * w[i]));
        v.push(...n);
      }
      idx.push(base, base + 1, base + 2, base, base + 2, base + 3);
    }
    return { v, idx };
  }
  function sphereMesh(rings, segs) {
    const v = [], idx = [];
    for (let i = 0; i <= rings; i++) {
      const th = Math.PI * i / rings;
      for (let j = 0; j <= segs; j++) {
        const ph = 2 * Math.PI * j / segs;
        const n = [Math.sin(th) * Math.cos(ph), Math.sin(th) * Math.sin(ph), Math.cos(th)];
        v.push(...n, ...n);
      }
    }
    for (let i = 0; i < rings; i++) for (let j = 0; j < segs; j++) {
      const a = i * (segs + 1) + j, b = a + segs + 1;
      idx.push(a, b, a + 1, a + 1, b, b + 1);
    }
    return { v, idx };
  }
  function cylinderMesh(segs) {
    const v = [], idx = [];
    for (let j = 0; j <= segs; j++) { // side
      const ph = 2 * Math.PI * j / segs, c = Math.cos(ph), s = Math.sin(ph);
      v.push(c, s, -0.5, c, s, 0, c, s, 0.5, c, s, 0);
    }
    for (let j = 0; j < segs; j++) { const a = 2 * j; idx.push(a, a + 2, a + 1, a + 1, a + 2, a + 3); }
    for (const z of [-0.5, 0.5]) { // caps
      const centre = v.length / 6;
      v.push(0, 0, z, 0, 0, Math.sign(z));
      for (let j = 0; j <= segs; j++) {
        const ph = 2 * Math.PI * j / segs;
        v.push(Math.cos(ph), Math.sin(ph), z, 0, 0, Math.sign(z));
      }
      for (let j = 0; j < segs; j++) idx.push(centre, centre + 1 + j, centre + 2 + j);
    }
    return { v, idx };
  }

  // ------------------------------------------------------------------------------------------ WebGL
  const canvas = $("view");
  const gl = canvas.getContext("webgl", { antialias: true, stencil: true, preserveDrawingBuffer: true }) ||
    canvas.getContext("experimental-webgl", { antialias: true, stencil: true, preserveDrawingBuffer: true });
  let meshes = null, progMesh = null, progLine = null, lineBufs = null;
  const LIGHT = norm([0.55, 0.3, 1.0]);
  const SHADOW = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, -LIGHT[0] / LIGHT[2], -LIGHT[1] / LIGHT[2], 0, 0, 0, 0, 0.002, 1]);

  function program(vs, fs) {
    const p = gl.createProgram();
    for (const [type, src] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
      const s = gl.createShader(type);
      gl.shaderSource(s, src);
      gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      gl.attachShader(p, s);
    }
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    const loc = (n) => gl.getUniformLocation(p, n);
    return { p, aPos: gl.getAttribLocation(p, "aPos"), aNormal: gl.getAttribLocation(p, "aNormal"),
      uModel: loc("uModel"), uViewProj: loc("uViewProj"), uColor: loc("uColor"), uLight: loc("uLight"), uFlat: loc("uFlat") };
  }
  function upload(mesh) {
    const vb = gl.createBuffer(), ib = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, vb);
    gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(mesh.v), gl.STATIC_DRAW);
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ib);
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, new Uint16Array(mesh.idx), gl.STATIC_DRAW);
    return { vb, ib, count: mesh.idx.length };
  }
  function lineBuffer(points) {
    const b = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, b);
    gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(points), gl.STATIC_DRAW);
    return { b, count: points.length / 3 };
  }

  // the extent of everything drawn on the ground, for the grid
  function groundBounds() {
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    const add = (p) => { x0 = Math.min(x0, p[0]); x1 = Math.max(x1, p[0]); y0 = Math.min(y0, p[1]); y1 = Math.max(y1, p[1]); };
    const keep = humanScale;
    for (let k = 0; k < T; k++) {
      add(bodyPos(k, 0));
      for (const s of [1, ROBOT_SCALE]) { humanScale = s; add(humanPos(k, humanRoot)); }
      humanScale = keep;
      if (HAS_REF) add([A.root_ref[4 * k], A.root_ref[4 * k + 1]]);
    }
    const m = 8;
    return [Math.floor(x0 - m), Math.ceil(x1 + m), Math.floor(y0 - m), Math.ceil(y1 + m)];
  }

  function initGL() {
    const vs = "attribute vec3 aPos; attribute vec3 aNormal; uniform mat4 uModel; uniform mat4 uViewProj;" +
      "varying vec3 vNormal; void main() { vec4 w = uModel * vec4(aPos, 1.0);" +
      "vNormal = (uModel * vec4(aNormal, 0.0)).xyz; gl_Position = uViewProj * w; }";
    const fs = "precision mediump float; uniform vec4 uColor; uniform vec3 uLight; uniform float uFlat; varying vec3 vNormal;" +
      "void main() { if (uFlat > 0.5) { gl_FragColor = uColor; return; }" +
      "vec3 n = normalize(vNormal); float d = max(dot(n, uLight), 0.0); float sky = 0.5 + 0.5 * n.z;" +
      "gl_FragColor = vec4(uColor.rgb * (0.28 + 0.17 * sky + 0.6 * d), uColor.a); }";
    const lvs = "attribute vec3 aPos; uniform mat4 uViewProj; void main() { gl_Position = uViewProj * vec4(aPos, 1.0); }";
    const lfs = "precision mediump float; uniform vec4 uColor; void main() { gl_FragColor = uColor; }";
    progMesh = program(vs, fs);
    progLine = program(lvs, lfs);
    meshes = { box: upload(boxMesh()), sphere: upload(sphereMesh(10, 16)), cylinder: upload(cylinderMesh(20)) };
    const [x0, x1, y0, y1] = groundBounds();
    // grid lines every 0.5 m (darker every metre), cut into 0.5 m pieces: a long line that passes behind the
    // camera is clipped piecewise rather than (by some rasterisers) dropped whole
    const minor = [], major = [];
    const line = (out, ax, ay, bx, by) => {
      const n = Math.max(1, Math.round(Math.hypot(bx - ax, by - ay) / 0.5));
      for (let i = 0; i < n; i++) {
        out.push(ax + (bx - ax) * i / n, ay + (by - ay) * i / n, 0, ax + (bx - ax) * (i + 1) / n, ay + (by - ay) * (i + 1) / n, 0);
      }
    };
    for (let x = x0; x <= x1 + 1e-9; x += 0.5) line(Math.abs(x - Math.round(x)) < 1e-9 ? major : minor, x, y0, x, y1);
    for (let y = y0; y <= y1 + 1e-9; y += 0.5) line(Math.abs(y - Math.round(y)) < 1e-9 ? major : minor, x0, y, x1, y);
    const refPath = [];
    if (HAS_REF) for (let k = 0; k < T; k++) refPath.push(A.root_ref[4 * k], A.root_ref[4 * k + 1], 0.003);
    const trail = [];
    for (let k = 0; k < T; k++) { const p = bodyPos(k, 0); trail.push(p[0], p[1], 0.004); }
    lineBufs = { minor: lineBuffer(minor), major: lineBuffer(major), refPath: lineBuffer(refPath), trail: lineBuffer(trail),
      ground: [x0, x1, y0, y1] };
    gl.enable(gl.DEPTH_TEST);
  }

  function drawMesh(mesh, model, color, flat) {
    const P = progMesh;
    gl.bindBuffer(gl.ARRAY_BUFFER, mesh.vb);
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, mesh.ib);
    gl.enableVertexAttribArray(P.aPos);
    gl.vertexAttribPointer(P.aPos, 3, gl.FLOAT, false, 24, 0);
    gl.enableVertexAttribArray(P.aNormal);
    gl.vertexAttribPointer(P.aNormal, 3, gl.FLOAT, false, 24, 12);
    gl.uniformMatrix4fv(P.uModel, false, model);
    gl.uniform4fv(P.uColor, color);
    gl.uniform1f(P.uFlat, flat ? 1 : 0);
    gl.drawElements(gl.TRIANGLES, mesh.count, gl.UNSIGNED_SHORT, 0);
  }
  function drawLines(buf, mode, color, first, count) {
    if (!buf.count) return;
    gl.bindBuffer(gl.ARRAY_BUFFER, buf.b);
    gl.enableVertexAttribArray(progLine.aPos);
    gl.vertexAttribPointer(progLine.aPos, 3, gl.FLOAT, false, 12, 0);
    gl.uniform4fv(progLine.uColor, color);
    gl.drawArrays(mode, first || 0, count === undefined ? buf.count : count);
  }

  // what is drawn at frame k: [mesh, model matrix, colour] (shadows are drawn from the same list)
  const shapeColors = DATA.shapes.map((s) => rgba(s.color));
  const shapeMatrices = DATA.shapes.map((s) => new Float32Array(s.matrix));
  const HUMAN = rgba(DATA.human_color), REF = rgba("#455a64");
  function sceneItems(k) {
    const items = [];
    const poses = [];
    for (let b = 0; b < B; b++) poses.push(M4.pose(bodyPos(k, b), bodyQuat(k, b)));
    DATA.shapes.forEach((s, i) => items.push([meshes[s.shape], M4.mul(poses[s.body], shapeMatrices[i]), shapeColors[i]]));
    for (let j = 0; j < J; j++) {
      const p = humanPos(k, j);
      const rj = 0.03 * Math.sqrt(humanScale), rb = 0.6 * rj;
      items.push([meshes.sphere, M4.basis([rj, 0, 0], [0, rj, 0], [0, 0, rj], p), HUMAN]);
      const par = DATA.human_parents[j];
      if (par < 0) continue;
      const q = humanPos(k, par), d = sub(p, q), len = Math.hypot(d[0], d[1], d[2]);
      if (len < 1e-6) continue;
      const z = scale(d, 1 / len), x = norm(cross(Math.abs(z[2]) < 0.9 ? [0, 0, 1] : [1, 0, 0], z)), y = cross(z, x);
      items.push([meshes.cylinder, M4.basis(scale(x, rb), scale(y, rb), scale(z, len), scale([p[0] + q[0], p[1] + q[1], p[2] + q[2]], 0.5)), HUMAN]);
    }
    return items;
  }

  // ------------------------------------------------------------------------------------------ camera
  const DEFAULT_VIEW = { yaw: -0.62, pitch: 0.33, dist: 3.0 };
  const cam = { ...DEFAULT_VIEW, pan: [0, 0, 0], fixed: null };
  // the follow target: the middle of robot and human, smoothed over +- 0.5 s so the camera does not sway
  let follow = null;
  function followTargets() {
    const raw = [];
    for (let k = 0; k < T; k++) {
      const a = bodyPos(k, 0), h = humanPos(k, humanRoot);
      raw.push([(a[0] + h[0]) / 2, (a[1] + h[1]) / 2, Math.hypot(a[0] - h[0], a[1] - h[1])]);
    }
    const w = Math.round(0.5 * FPS), out = [];
    for (let k = 0; k < T; k++) {
      let sx = 0, sy = 0, sd = 0, n = 0;
      for (let i = Math.max(0, k - w); i <= Math.min(T - 1, k + w); i++) { sx += raw[i][0]; sy += raw[i][1]; sd += raw[i][2]; n++; }
      out.push([sx / n, sy / n, 0.45, sd / n]);
    }
    return out;
  }
  follow = followTargets();
  function cameraTarget() {
    const base = cam.fixed || follow[state.frame];
    return [base[0] + cam.pan[0], base[1] + cam.pan[1], base[2] + cam.pan[2]];
  }
  // following, the camera backs off as robot and human draw apart, so both stay in view
  const cameraDistance = () => cam.dist * (cam.fixed ? 1 : Math.max(1, follow[state.frame][3] / 1.4));
  function viewProj(aspect) {
    const t = cameraTarget(), cp = Math.cos(cam.pitch), d = cameraDistance();
    const eye = [t[0] + d * cp * Math.cos(cam.yaw), t[1] + d * cp * Math.sin(cam.yaw), t[2] + d * Math.sin(cam.pitch)];
    return M4.mul(M4.perspective(0.8, aspect, 0.1, 200), M4.lookAt(eye, t, [0, 0, 1]));
  }

  // ------------------------------------------------------------------------------------------ drawing
  let rendered = -1, drawnBase = null, dirty = true;
  function resizeCanvas(c) {
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(c.clientWidth * dpr)), h = Math.max(1, Math.round(c.clientHeight * dpr));
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
  }
  function render() {
    const k = state.frame;
    drawnBase = bodyPos(k, 0);
    if (gl) {
      resizeCanvas(canvas);
      gl.viewport(0, 0, canvas.width, canvas.height);
      gl.clearColor(0.925, 0.937, 0.953, 1);
      gl.clearStencil(0);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT | gl.STENCIL_BUFFER_BIT);
      const VP = viewProj(canvas.width / canvas.height);
      const items = sceneItems(k);
      // the ground layer (ground, grid, paths, s̄_root, shadows), all at z ~ 0: painted in order without depth
      // writes, so nothing z-fights at any depth-buffer precision; the bodies come after it with depth
      gl.depthMask(false);
      gl.useProgram(progMesh.p);
      gl.uniformMatrix4fv(progMesh.uViewProj, false, VP);
      gl.uniform3fv(progMesh.uLight, LIGHT);
      const [x0, x1, y0, y1] = lineBufs.ground;
      drawMesh(meshes.box, M4.basis([x1 - x0, 0, 0], [0, y1 - y0, 0], [0, 0, 0.01], [(x0 + x1) / 2, (y0 + y1) / 2, -0.005]), [0.86, 0.88, 0.9, 1], true);
      gl.useProgram(progLine.p);
      gl.uniformMatrix4fv(progLine.uViewProj, false, VP);
      drawLines(lineBufs.minor, gl.LINES, [0.78, 0.8, 0.83, 1]);
      drawLines(lineBufs.major, gl.LINES, [0.66, 0.69, 0.73, 1]);
      drawLines(lineBufs.refPath, gl.LINE_STRIP, [0.27, 0.35, 0.39, 0.9]);
      drawLines(lineBufs.trail, gl.LINE_STRIP, [0.9, 0.32, 0.0, 1], 0, k + 1);
      gl.useProgram(progMesh.p);
      if (HAS_REF) {
        const r = [A.root_ref[4 * k], A.root_ref[4 * k + 1], 0.004];
        drawMesh(meshes.cylinder, M4.basis([0.09, 0, 0], [0, 0.09, 0], [0, 0, 0.006], r), REF, false);
      }
      // shadows: the scene flattened onto z = 0, each pixel darkened once (stencil)
      gl.enable(gl.BLEND);
      gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA);
      gl.enable(gl.STENCIL_TEST);
      gl.stencilFunc(gl.EQUAL, 0, 0xff);
      gl.stencilOp(gl.KEEP, gl.KEEP, gl.INCR);
      for (const [mesh, model] of items) drawMesh(mesh, M4.mul(SHADOW, model), [0.1, 0.12, 0.15, 0.35], true);
      gl.disable(gl.STENCIL_TEST);
      gl.depthMask(true);
      gl.disable(gl.BLEND);
      for (const [mesh, model, color] of items) drawMesh(mesh, model, color, false);
    }
    rendered = k;
    dirty = false;
  }

  // ------------------------------------------------------------------------------------------ plots
  const R_CPD = series(A.rewards, NR, term("r_cpd")), R_ROOT = series(A.rewards, NR, term("r_root"));
  const ENDS_BADLY = ["fall", "nonfinite", "overflow", "root_distance"].indexOf(DATA.termination) >= 0;
  const plots = [
    { canvas: $("plot-cpd"), series: [{ v: R_CPD, color: "#1f77b4" }], lo: 0, hi: 1, unit: "" },
    { canvas: $("plot-root"), series: [{ v: R_ROOT, color: "#1f77b4" }], lo: 0, hi: 1, unit: "" },
    { canvas: $("plot-speed"), series: [{ v: A.speed, color: "#e65100" }].concat(HAS_REF ? [{ v: A.ref_speed, color: "#455a64", dash: [4, 3] }] : []),
      lo: 0, hi: null, unit: " m/s" },
  ];
  for (const p of plots) {
    p.readout = p.canvas.parentElement.querySelector(".readout");
    let lo = p.lo, hi = p.hi === null ? -Infinity : p.hi;
    for (const s of p.series) for (const x of s.v) { if (x < lo) lo = x; if (x > hi) hi = x; }
    p.lo = lo; p.hi = hi > lo ? hi : lo + 1;
  }
  function drawPlot(p, k) {
    const c = p.canvas, dpr = window.devicePixelRatio || 1;
    resizeCanvas(c);
    const ctx = c.getContext("2d"), W = c.width, H = c.height, pad = 4 * dpr, left = 30 * dpr;
    ctx.clearRect(0, 0, W, H);
    const X = (i) => left + (W - left - pad) * (PLANNED > 1 ? i / (PLANNED - 1) : 0);
    const Y = (v) => H - pad - (H - 2 * pad) * (v - p.lo) / (p.hi - p.lo);
    ctx.fillStyle = "#f7f8fa";
    ctx.fillRect(left, pad, W - left - pad, H - 2 * pad);
    if (PLANNED > T) { // planned steps the robot did not play
      ctx.fillStyle = "rgba(198, 40, 40, 0.08)";
      ctx.fillRect(X(T - 1), pad, X(PLANNED - 1) - X(T - 1), H - 2 * pad);
    }
    ctx.font = `${10 * dpr}px system-ui, sans-serif`;
    ctx.fillStyle = "#69717c";
    ctx.textBaseline = "top"; ctx.fillText(fmt(p.hi, 2), 2 * dpr, pad);
    ctx.textBaseline = "bottom"; ctx.fillText(fmt(p.lo, 2), 2 * dpr, H - pad);
    for (const s of p.series) {
      ctx.strokeStyle = s.color; ctx.lineWidth = 1.5 * dpr; ctx.setLineDash((s.dash || []).map((d) => d * dpr));
      ctx.beginPath();
      for (let i = 0; i < T; i++) { if (i) ctx.lineTo(X(i), Y(s.v[i])); else ctx.moveTo(X(i), Y(s.v[i])); }
      ctx.stroke();
    }
    ctx.setLineDash([]);
    if (DATA.termination !== "seconds") { // the episode's end
      ctx.strokeStyle = ENDS_BADLY ? "#c62828" : "#2e7d32"; ctx.lineWidth = 2 * dpr;
      ctx.beginPath(); ctx.moveTo(X(T - 1), pad); ctx.lineTo(X(T - 1), H - pad); ctx.stroke();
    }
    ctx.strokeStyle = "#22262b"; ctx.lineWidth = 1 * dpr; // the cursor
    ctx.beginPath(); ctx.moveTo(X(k), pad); ctx.lineTo(X(k), H - pad); ctx.stroke();
    if (p.readout) p.readout.textContent = p.series.map((s) => fmt(s.v[k], 3)).join(" / ") + p.unit;
  }
  function plotFrame(p, clientX) {
    const r = p.canvas.getBoundingClientRect(), left = 30;
    const u = (clientX - r.left - left) / Math.max(1, r.width - left - 4);
    return Math.max(0, Math.min(T - 1, Math.round(u * (PLANNED - 1))));
  }
  for (const p of plots) {
    p.canvas.addEventListener("pointerdown", (e) => {
      p.canvas.setPointerCapture(e.pointerId);
      pause();
      setFrame(plotFrame(p, e.clientX), true);
    });
    p.canvas.addEventListener("pointermove", (e) => {
      if (p.canvas.hasPointerCapture(e.pointerId)) setFrame(plotFrame(p, e.clientX), true);
    });
  }

  // ------------------------------------------------------------------------------------------ side panel
  function fmt(x, digits) { return x === null || x === undefined || !isFinite(x) ? "–" : Number(x).toFixed(digits); }
  function pct(x) { return x === null || x === undefined ? "–" : `${Math.round(100 * x)}%`; }
  function el(tag, text, cls) { const e = document.createElement(tag); if (text !== undefined) e.textContent = text; if (cls) e.className = cls; return e; }
  const END_TEXT = {
    fall: (t) => `Fell at ${t}: episode ended`,
    nonfinite: (t) => `Simulation diverged (non-finite state) at ${t}: episode ended`,
    overflow: (t) => `Solver overflow at ${t}: episode ended`,
    root_distance: (t) => `Left s̄_root's trajectory at ${t}: episode ended`,
    clip_end: () => "Clip ended: episode complete",
    seconds: () => "End of the recording (--seconds)",
  };
  // frame k is the state after policy step k + 1; the step that ended the episode is step T + 1
  const endTime = (T + (DATA.termination === "seconds" ? 0 : 1)) / FPS;
  const endText = (END_TEXT[DATA.termination] || ((t) => `Episode ended (${DATA.termination}) at ${t}`))(
    `t = ${endTime.toFixed(2)} s`);
  const endClass = ENDS_BADLY ? "bad" : DATA.termination === "clip_end" ? "good" : "";

  const CLIP_SCALE_HELP = "The human clip's size on the robot: the robot's standing base height over the human's " +
    "standing hip height. s̄_root (the root reference) and the human features the policy sees are scaled by it; " +
    "the human is drawn at this scale unless \"life-size human\" is on.";

  function humanLabel() { return humanScale === 1 ? "human (life size)" : `human (× ${ROBOT_SCALE.toFixed(2)})`; }
  function fillSide() {
    const m = DATA.metrics || {};
    $("clip-name").textContent = DATA.clip;
    document.title = document.title || DATA.clip;
    if (DATA.index_href) { $("back").hidden = false; $("back-link").href = DATA.index_href; }
    const policy = DATA.policy || "–";
    const info = [["policy", policy.split(/[\\/]/).pop() || policy, policy], ["frames", `${T} at ${FPS} Hz (${(T / FPS).toFixed(2)} s)`],
      ["ended by", DATA.termination]];
    if (DATA.meta && DATA.meta.clip_scale) info.push(["clip scale", fmt(DATA.meta.clip_scale, 3), CLIP_SCALE_HELP, true]);
    if (DATA.meta && DATA.meta.source) info.push(["source", String(DATA.meta.source).split(/[\\/]/).pop(), DATA.meta.source]);
    for (const [k, v, title, explained] of info) {
      const dt = el("dt", k);
      if (explained) { dt.title = title; dt.className = "explained"; }  // the term's meaning on hover, like the metrics'
      $("info").append(dt);
      const dd = el("dd", v);
      if (title) dd.title = title;
      $("info").append(dd);
    }
    const legend = Object.entries(DATA.leg_colors).map(([k, c]) => [k, c]).concat([["trunk", DATA.trunk_color], ["human", DATA.human_color]]);
    if (HAS_REF) legend.push(["s̄_root", "#455a64"]);
    for (const [name, color] of legend) {
      const s = el("span"); const sw = el("span", undefined, "swatch"); sw.style.background = color;
      const label = el("span", name === "human" ? humanLabel() : name);
      if (name === "human") label.id = "human-label";
      s.append(sw, label); $("legend").append(s);
    }
    const rows = [
      ["ended by", m.termination || DATA.termination, "", ENDS_BADLY],
      ["played / planned steps", `${m.played_steps ?? "–"} / ${m.planned_steps ?? "–"}`, "planned: to the clip's end or the episode length, had it not fallen"],
      ["completion", pct(m.completion), "played / planned steps"],
      ["upright", m.upright === undefined ? "–" : m.upright ? "yes" : "no", "not ended by a fall", m.upright === false],
      ["ACR", fmt(m.ACR, 3), "mean r_cpd over the planned steps (after a fall: 0)"],
      ["RTR", fmt(m.RTR, 3), "mean r_root over the planned steps (after a fall: 0)"],
      ["ACR, played steps", fmt(m.ACR_played, 3), "mean r_cpd over the played steps"],
      ["RTR, played steps", fmt(m.RTR_played, 3), "mean r_root over the played steps"],
      ["mean reward", fmt(m.mean_reward, 3), "total reward per played step"],
      ["robot speed", `${fmt(m.speed_mps, 2)} m/s`, "mean planar speed of the base (from the trunk's positions)"],
      ["s̄_root speed", `${fmt(m.ref_speed_mps, 2)} m/s`, "mean planar speed of the reference the robot tracks"],
    ];
    for (const [k, v, title, bad] of rows) {
      const tr = el("tr", undefined, bad ? "bad" : "");
      tr.title = title || "";
      tr.append(el("td", k), el("td", v));
      $("metrics").append(tr);
    }
    if (DATA.termination !== "seconds") {
      const mark = el("div", undefined, `scrub-mark ${endClass}`);
      mark.style.left = T > 1 ? "100%" : "0%";
      mark.title = endText;
      mark.id = "end-mark";
      $("scrub-marks").append(mark);
    }
    $("hud-frames").textContent = String(T - 1);
  }

  // ------------------------------------------------------------------------------------------ playback
  const state = { frame: 0, time: 0, playing: false, speed: 1 };
  const scrubber = $("scrubber"), playBtn = $("play"), banner = $("banner");
  function setFrame(k, fromUser) {
    k = Math.max(0, Math.min(T - 1, Math.round(Number(k)) || 0));
    state.frame = k;
    if (fromUser) state.time = k / FPS;
    if (Number(scrubber.value) !== k) scrubber.value = String(k);
    $("hud-time").textContent = `t = ${((k + 1) / FPS).toFixed(2)} s`;
    $("hud-frame").textContent = String(k);
    const atEnd = k === T - 1 && T > 0;
    banner.hidden = !atEnd;
    if (atEnd) { banner.textContent = endText; banner.className = endClass; }
    for (const p of plots) drawPlot(p, k);
    dirty = true;
  }
  function play() {
    if (state.frame >= T - 1) setFrame(0, true);
    state.playing = true;
    playBtn.textContent = "❚❚";
  }
  function pause() {
    state.playing = false;
    playBtn.textContent = "▶";
  }
  let last = null;
  function tick(now) {
    if (state.playing) {
      if (last !== null) {
        state.time += (now - last) / 1000 * state.speed;
        let k = Math.floor(state.time * FPS + 1e-6);
        if (k >= T - 1) { k = T - 1; pause(); }
        if (k !== state.frame) setFrame(k, false);
      }
      last = now;
    } else last = null;
    if (dirty) render();
    requestAnimationFrame(tick);
  }

  // ------------------------------------------------------------------------------------------ controls
  scrubber.max = String(T - 1);
  scrubber.addEventListener("input", () => setFrame(scrubber.value, true));
  playBtn.addEventListener("click", () => (state.playing ? pause() : play()));
  $("speed").addEventListener("change", (e) => { state.speed = Number(e.target.value) || 1; });
  $("follow").addEventListener("change", (e) => {
    if (e.target.checked) { cam.fixed = null; cam.pan = [0, 0, 0]; } else { cam.fixed = cameraTarget(); cam.pan = [0, 0, 0]; }
    dirty = true;
  });
  $("life-size").addEventListener("change", (e) => {
    humanScale = e.target.checked ? 1 : ROBOT_SCALE;
    follow = followTargets();
    $("human-label").textContent = humanLabel();
    dirty = true;
  });
  function resetView() { Object.assign(cam, DEFAULT_VIEW, { pan: [0, 0, 0] }); if (cam.fixed) cam.fixed = follow[state.frame].slice(); dirty = true; }
  $("reset-view").addEventListener("click", resetView);
  canvas.addEventListener("dblclick", resetView);
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => {
    canvas.setPointerCapture(e.pointerId);
    drag = { x: e.clientX, y: e.clientY, pan: e.button === 2 || e.shiftKey };
    canvas.focus();
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX; drag.y = e.clientY;
    if (drag.pan) {
      const s = cam.dist * 0.0015, right = [-Math.sin(cam.yaw), Math.cos(cam.yaw)], fwd = [-Math.cos(cam.yaw), -Math.sin(cam.yaw)];
      cam.pan[0] += s * (-dx * right[0] + dy * fwd[0]);
      cam.pan[1] += s * (-dx * right[1] + dy * fwd[1]);
    } else {
      cam.yaw -= dx * 0.008;
      cam.pitch = Math.max(-0.05, Math.min(1.5, cam.pitch + dy * 0.008));
    }
    dirty = true;
  });
  const endDrag = () => { drag = null; };
  canvas.addEventListener("pointerup", endDrag);
  canvas.addEventListener("pointercancel", endDrag);
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    cam.dist = Math.max(0.6, Math.min(40, cam.dist * Math.exp(e.deltaY * 0.001)));
    dirty = true;
  }, { passive: false });
  document.addEventListener("keydown", (e) => {
    if (e.target && (e.target.tagName === "SELECT" || e.target.tagName === "INPUT" && e.target.type !== "range")) return;
    if (e.key === " ") { e.preventDefault(); state.playing ? pause() : play(); }
    else if (e.key === "ArrowRight" || e.key === "ArrowLeft") {
      if (e.target === scrubber) return; // the range input steps by itself and fires "input"
      e.preventDefault(); pause(); setFrame(state.frame + (e.key === "ArrowRight" ? 1 : -1), true);
    } else if (e.key === "Home") { pause(); setFrame(0, true); }
    else if (e.key === "End") { pause(); setFrame(T - 1, true); }
  });
  window.addEventListener("resize", () => { for (const p of plots) drawPlot(p, state.frame); dirty = true; });

  // ------------------------------------------------------------------------------------------ start
  if (gl) initGL(); else $("nogl").hidden = false;
  fillSide();
  setFrame(0, true);
  render();
  const autoplay = !/[?#&]paused\b/.test(location.search + location.hash);
  if (autoplay && T > 1) play();
  requestAnimationFrame(tick);

  window.crossloco = Object.freeze({
    ready: true,
    schema: DATA.schema,
    frameCount: () => T,
    frame: () => state.frame,
    renderedFrame: () => rendered,
    playing: () => state.playing,
    webgl: () => !!gl,
    play, pause,
    seek(k) { pause(); setFrame(k, true); render(); return state.frame; },
    // the trunk position of the frame last drawn (metres, env frame): [x, y, z]
    basePosition: () => (drawnBase ? drawnBase.slice() : null),
    banner: () => (banner.hidden ? null : banner.textContent),
  });
})();
