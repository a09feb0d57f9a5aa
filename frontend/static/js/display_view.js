// The participant's screen, drawn: the road from the driver's eye with WebGL2, nothing else.
//
// startDisplay(canvas, options, report) runs the screen on a canvas: it opens the viewer's
// display socket, gets the yaw offset and field of view of the page's screen (or screens:
// ?screens=left,centre,right draws them side by side on one canvas), then the car's newest
// world pose twice per display frame. Every animation frame extrapolates that pose along
// the car's current arc (speed, yaw rate) to the frame's time, so motion stays smooth when
// an update is late; the static scene is fetched once per road, lane width and light. The
// page (display.js) runs it in a worker on the canvas's OffscreenCanvas, or on its own main
// thread where a browser has no OffscreenCanvas; the code is the same.
//
// Drawing is frugal so that software rendering (no GPU) keeps the display's rate: the road
// comes in chunks of about 100 m and a frame draws only those within the screen's view and
// its fog; the flat layers (ground, road, markings) are painted in order without depth, so
// only the posts use the depth buffer; the sky is a strip of coloured rows, not a shader
// per pixel; and multisampling is left off when WebGL runs on a software renderer
// (SwiftShader, llvmpipe), where it doubled a frame's CPU time (measured at 640×360).
//
// After every frame `report` gets what changed of the screen's record (display.js keeps it
// as window.steerlabDisplay for tests and the latency benchmark): `received` [seq, arrival
// ms, when the viewer took the state and when it sent the pose, ms on its monotonic clock],
// `applied` [seq, ms the draw calls were issued, ms the frame's callback began, the frame's
// own time stamp, ms the thread was done with the frame] for the first frame drawn with
// each pose, `frameLog` [ms, seq] of every frame (new rows only; times are
// performance.timeOrigin + now(), ms since the epoch at the page's start and monotonic
// since: a worker of the page counts on the page's clock), `views`, per screen the eye and
// view of the last frame and the indices of the road chunks it drew (of `chunks` in all),
// `camera` and `drawn`, those of its first screen, and `renderer` and `antialias`, what
// WebGL runs on.

const MAX_EXTRAPOLATION = 0.1; // s: beyond this a missing update freezes the view
const CLOCK_RELAX = 0.05; // ms per pose: lets the clock offset follow a sim that runs slow
const LOOK_DISTANCE = 50.0; // m, as scene.driver_camera
const NEAR = 0.5; // m: nothing of the car is drawn, so nothing is nearer than the road
const FAR = 6000.0; // m
// Ours: how long before its next frame is due a page asks the viewer for the newest state
// ("fresh"). A pose takes 1-2 ms from the viewer to the page here (benchmarks/bench_display.py,
// its socket hop), so at 4 ms it arrives before the frame; the pump's own sends still come.
const FRESH_LEAD_MS = 4.0;

const SOFTWARE_RENDERER = /swiftshader|llvmpipe|softpipe|software/i;
const SKY_ROWS = 24; // rows of the sky strip, evenly spaced in colour

// What WebGL draws with here, from a throwaway context: multisampling costs little on a GPU
// and much of the frame on a software renderer.
function rendererName() {
  const spare = typeof OffscreenCanvas === "function" ? new OffscreenCanvas(1, 1) : document.createElement("canvas");
  const probe = spare.getContext("webgl2");
  if (!probe) return null;
  const info = probe.getExtension("WEBGL_debug_renderer_info");
  const name = String(probe.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : probe.RENDERER));
  probe.getExtension("WEBGL_lose_context")?.loseContext();
  return name;
}

let gl = null;
let canvas = null;
let options = null; // token, screen, screens: the page's address
let report = null;
let wantedSize = [1, 1]; // px of the canvas's drawing buffer, set by the page
// What changed since the last report: the logs' new rows and the latest views.
const record = { received: [], applied: [], frameLog: [] };

const now = () => performance.timeOrigin + performance.now();
let screens = null; // the screens this page draws, left to right
let eyeLocal = [-1.85, 0.37, 1.2];
let show = "road";
let sceneVersion = -1;
let loadingVersion = -1;
let scene = null;
let sample = null;
let clockOffset = null; // ms: arrival − trial time of the least-delayed pose
let appliedSeq = -1;

// ------------------------------------------------------------------------ WebGL programs

function compile(type, source) {
  const shader = gl.createShader(type);
  gl.shaderSource(shader, source);
  gl.compileShader(shader);
  if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(shader));
  return shader;
}

function program(vertex, fragment) {
  const p = gl.createProgram();
  gl.attachShader(p, compile(gl.VERTEX_SHADER, vertex));
  gl.attachShader(p, compile(gl.FRAGMENT_SHADER, fragment));
  gl.linkProgram(p);
  if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
  return p;
}

let meshProgram, skyProgram, meshUniforms, skyUniforms, skyVao;

function setUpPrograms() {
  meshProgram = program(`#version 300 es
in vec3 position;
uniform mat4 view;
uniform mat4 projection;
out vec3 eyeSpace;
void main() {
  vec4 relative = view * vec4(position, 1.0);
  eyeSpace = relative.xyz;
  gl_Position = projection * relative;
}`, `#version 300 es
precision highp float;
in vec3 eyeSpace;
uniform vec3 colour;
uniform vec3 fogColour;
uniform vec2 fogRange;
out vec4 fragment;
void main() {
  float distance = length(eyeSpace); // per pixel: the ground is two triangles
  float fog = clamp((distance - fogRange.x) / (fogRange.y - fogRange.x), 0.0, 1.0);
  fragment = vec4(mix(colour, fogColour, fog), 1.0);
}`);

  // The sky: a strip of SKY_ROWS + 1 rows from the horizon up, each row at the elevation
  // where the gradient reaches its share of the way from the horizon's colour to the top's
  // (the colour rises with the elevation to the power 0.6, up to 0.8 rad), and a last row
  // above the screen; colours are interpolated between rows, so each pixel costs no more
  // than a copy. The ground covers what is below the horizon.
  skyProgram = program(`#version 300 es
uniform float pitch;
uniform float tanHalfFov;
uniform vec3 top;
uniform vec3 horizon;
out vec3 skyColour;
void main() {
  int row = gl_VertexID / 2;
  float share = min(float(row) / float(${SKY_ROWS}), 1.0);
  float elevation = 0.8 * pow(share, 1.0 / 0.6);
  float ndcY = row > ${SKY_ROWS} ? 3.0 : tan(elevation - pitch) / tanHalfFov;
  skyColour = mix(horizon, top, share);
  gl_Position = vec4(gl_VertexID % 2 == 0 ? -1.0 : 1.0, ndcY, 0.0, 1.0);
}`, `#version 300 es
precision highp float;
in vec3 skyColour;
out vec4 fragment;
void main() {
  fragment = vec4(skyColour, 1.0);
}`);

  meshUniforms = Object.fromEntries(
    ["view", "projection", "colour", "fogColour", "fogRange"].map((n) => [n, gl.getUniformLocation(meshProgram, n)]));
  skyUniforms = Object.fromEntries(
    ["pitch", "tanHalfFov", "top", "horizon"].map((n) => [n, gl.getUniformLocation(skyProgram, n)]));
  skyVao = gl.createVertexArray();
}

const rgb = (c) => c.map((v) => v / 255);

function meshBuffers(vertices, indices, IndexArray) {
  const positionSlot = gl.getAttribLocation(meshProgram, "position");
  const vao = gl.createVertexArray();
  gl.bindVertexArray(vao);
  const vertexBuffer = gl.createBuffer();
  gl.bindBuffer(gl.ARRAY_BUFFER, vertexBuffer);
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(vertices), gl.STATIC_DRAW);
  gl.enableVertexAttribArray(positionSlot);
  gl.vertexAttribPointer(positionSlot, 3, gl.FLOAT, false, 0, 0);
  const indexBuffer = gl.createBuffer();
  gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, indexBuffer);
  gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, new IndexArray(indices), gl.STATIC_DRAW);
  gl.bindVertexArray(null);
  return { vao, buffers: [vertexBuffer, indexBuffer] };
}

// One vertex and one index buffer per chunk; its layers are ranges of the index buffer.
function buildChunk(chunk) {
  const indices = chunk.layers.flat();
  const IndexArray = chunk.vertices.length / 3 <= 65536 ? Uint16Array : Uint32Array;
  const ranges = [];
  let start = 0;
  for (const layer of chunk.layers) {
    ranges.push([start * IndexArray.BYTES_PER_ELEMENT, layer.length]);
    start += layer.length;
  }
  const type = IndexArray === Uint16Array ? gl.UNSIGNED_SHORT : gl.UNSIGNED_INT;
  return { ...meshBuffers(chunk.vertices, indices, IndexArray), ranges, type,
    x: chunk.centre[0], y: chunk.centre[1], radius: chunk.radius };
}

function buildScene(data) {
  const ground = { ...meshBuffers(data.ground.vertices, data.ground.faces, Uint32Array),
    count: data.ground.faces.length, colour: rgb(data.ground.colour) };
  return {
    ground, chunks: data.chunks.map(buildChunk), layers: data.layers.map((l) => rgb(l.colour)),
    light: data.light, sky: { top: rgb(data.sky.top), horizon: rgb(data.sky.horizon) },
    fog: { colour: rgb(data.fog.colour), range: [data.fog.near, data.fog.far] },
  };
}

function dropScene(old) {
  for (const mesh of [old.ground, ...old.chunks]) {
    gl.deleteVertexArray(mesh.vao);
    mesh.buffers.forEach((b) => gl.deleteBuffer(b));
  }
}

async function loadScene(version) {
  if (loadingVersion === version) return;
  loadingVersion = version;
  const response = await fetch(`/display/scene?token=${encodeURIComponent(options.token)}`, { cache: "no-store" });
  if (!response.ok) throw new Error(`scene: HTTP ${response.status}`);
  const data = await response.json();
  if (loadingVersion !== version) return; // a newer version was asked for meanwhile
  const old = scene;
  scene = buildScene(data);
  sceneVersion = version;
  record.chunks = scene.chunks.length;
  record.light = data.light;
  if (old) dropScene(old);
}

// ------------------------------------------------------------------------ camera

// The pose `dt` seconds after the sample, driving on the sample's arc (curvature r/v).
function extrapolate(p, dt) {
  const turn = p.yaw_rate * dt;
  const chord = p.speed * dt * (Math.abs(turn) < 1e-9 ? 1.0 : Math.sin(0.5 * turn) / (0.5 * turn));
  const direction = p.yaw + 0.5 * turn;
  return { x: p.x + chord * Math.cos(direction), y: p.y + chord * Math.sin(direction), yaw: p.yaw + turn };
}

function cameraOf(pose, screen) {
  const c = Math.cos(pose.yaw), s = Math.sin(pose.yaw);
  const [ex, ey, ez] = eyeLocal;
  const eye = [pose.x + c * ex - s * ey, pose.y + s * ex + c * ey, ez];
  const yaw = pose.yaw + (screen.yaw_offset_deg * Math.PI) / 180;
  const pitch = -Math.atan2(0.5 * ez, LOOK_DISTANCE);
  return { eye, yaw, pitch };
}

// Column-major view matrix of a camera at `eye` looking along (yaw, pitch), z up.
function viewMatrix({ eye, yaw, pitch }) {
  const f = [Math.cos(pitch) * Math.cos(yaw), Math.cos(pitch) * Math.sin(yaw), Math.sin(pitch)];
  const r = [Math.sin(yaw), -Math.cos(yaw), 0.0]; // f × z, normalised
  const u = [r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  return new Float32Array([
    r[0], u[0], -f[0], 0,
    r[1], u[1], -f[1], 0,
    r[2], u[2], -f[2], 0,
    -dot(r, eye), -dot(u, eye), dot(f, eye), 1,
  ]);
}

function projection(screen, aspect) {
  const tanHalfWidth = Math.tan((screen.fov_deg * Math.PI) / 360);
  const tanHalfHeight = tanHalfWidth / aspect;
  const a = (FAR + NEAR) / (NEAR - FAR), b = (2 * FAR * NEAR) / (NEAR - FAR);
  return {
    tanHalfWidth,
    tanHalfHeight,
    matrix: new Float32Array([1 / tanHalfWidth, 0, 0, 0, 0, 1 / tanHalfHeight, 0, 0, 0, 0, a, -1, 0, 0, b, 0]),
  };
}

// ------------------------------------------------------------------------ drawing

function resize() {
  const [width, height] = wantedSize;
  if (canvas.width !== width || canvas.height !== height) {
    canvas.width = width;
    canvas.height = height;
  }
  return [width, height];
}

// The chunks that may show on this screen: those whose bounding circle reaches into the
// screen's horizontal wedge from the eye, no farther than the fog's end (beyond it
// everything has the fog's colour, which the screen is cleared with). The wedge is the
// view frustum's trace on the ground, widened by a metre for its pitch and the posts.
function visibleChunks(camera, tanHalfWidth) {
  const half = Math.atan(tanHalfWidth);
  const [ex, ey] = camera.eye;
  const far = scene.fog.range[1];
  const sides = half < Math.PI / 2
    ? [[Math.sin(camera.yaw + half), -Math.cos(camera.yaw + half)],
       [-Math.sin(camera.yaw - half), Math.cos(camera.yaw - half)]]
    : [];
  const visible = [];
  scene.chunks.forEach((chunk, index) => {
    const dx = chunk.x - ex, dy = chunk.y - ey;
    const reach = chunk.radius + 1.0;
    if (Math.hypot(dx, dy) - reach > far) return;
    if (sides.some(([nx, ny]) => dx * nx + dy * ny < -reach)) return;
    visible.push(index);
  });
  return visible;
}

function drawLayer(chunks, layer) {
  gl.uniform3fv(meshUniforms.colour, scene.layers[layer]);
  for (const index of chunks) {
    const chunk = scene.chunks[index];
    const [offset, count] = chunk.ranges[layer];
    if (count === 0) continue;
    gl.bindVertexArray(chunk.vao);
    gl.drawElements(gl.TRIANGLES, count, chunk.type, offset);
  }
}

// Every screen's view in its own viewport, side by side across the canvas; returns the
// chunks each drew.
function draw(cameras) {
  const [width, height] = resize();
  gl.viewport(0, 0, width, height);
  const clear = show === "road" && scene ? scene.fog.colour : [0, 0, 0];
  gl.clearColor(clear[0], clear[1], clear[2], 1);
  gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  if (show !== "road" || !scene || !cameras) return [];
  // Triangles are clipped to their viewport: no view draws into its neighbour's.
  return cameras.map((camera, index) => {
    const left = Math.round((index * width) / cameras.length);
    const right = Math.round(((index + 1) * width) / cameras.length);
    gl.viewport(left, 0, right - left, height);
    return drawView(camera, projection(screens[index], (right - left) / height));
  });
}

function drawView(camera, lens) {
  gl.disable(gl.DEPTH_TEST);
  gl.enable(gl.CULL_FACE);
  gl.useProgram(skyProgram);
  gl.uniform1f(skyUniforms.pitch, camera.pitch);
  gl.uniform1f(skyUniforms.tanHalfFov, lens.tanHalfHeight);
  gl.uniform3fv(skyUniforms.top, scene.sky.top);
  gl.uniform3fv(skyUniforms.horizon, scene.sky.horizon);
  gl.bindVertexArray(skyVao);
  gl.drawArrays(gl.TRIANGLE_STRIP, 0, 2 * (SKY_ROWS + 2));

  gl.useProgram(meshProgram);
  gl.uniformMatrix4fv(meshUniforms.view, false, viewMatrix(camera));
  gl.uniformMatrix4fv(meshUniforms.projection, false, lens.matrix);
  gl.uniform3fv(meshUniforms.fogColour, scene.fog.colour);
  gl.uniform2fv(meshUniforms.fogRange, scene.fog.range);
  // The flat layers lie in one plane (ground, then road, then paint): each covers the one
  // before, in drawing order, so they need no depth test. Only the posts stand up.
  gl.uniform3fv(meshUniforms.colour, scene.ground.colour);
  gl.bindVertexArray(scene.ground.vao);
  gl.drawElements(gl.TRIANGLES, scene.ground.count, gl.UNSIGNED_INT, 0);
  const chunks = visibleChunks(camera, lens.tanHalfWidth);
  const posts = scene.layers.length - 1;
  for (let layer = 0; layer < posts; layer += 1) drawLayer(chunks, layer);
  gl.enable(gl.DEPTH_TEST);
  gl.depthFunc(gl.LESS);
  drawLayer(chunks, posts);
  gl.bindVertexArray(null);
  return chunks;
}

// A task posted from a frame's callback runs once the thread is done with that frame (its
// commit, and on a software compositor the read-back of the WebGL picture, which waits for
// the renderer to finish drawing it): its time closes the frame's log entry, and the
// frame's record goes to the page.
const frameDone = new MessageChannel();
let afterFrame = null;
frameDone.port1.onmessage = () => {
  if (afterFrame) afterFrame[4] = now();
  afterFrame = null;
  report({ ...record });
  Object.assign(record, { received: [], applied: [], frameLog: [], frames: 0 });
};

let lastStamp = null;
let framePeriod = 1000 / 60; // ms between frames, followed as they come
let askFresh = null; // sends "fresh" on the open socket

function frame(stamp) {
  requestAnimationFrame(frame);
  if (lastStamp !== null && stamp - lastStamp > 3 && stamp - lastStamp < 40) {
    framePeriod += 0.1 * (stamp - lastStamp - framePeriod);
  }
  lastStamp = stamp;
  if (askFresh) {
    // Timed from this callback, not the frame's stamp: callbacks run some ms after their
    // stamp, and it is the next callback that must find the pose.
    setTimeout(askFresh, Math.max(0, framePeriod - FRESH_LEAD_MS));
  }
  if (sample && screens) {
    const at = now();
    const dt = Math.min(Math.max((at - clockOffset) / 1000 - sample.t, 0), MAX_EXTRAPOLATION);
    const pose = extrapolate(sample, dt);
    const cameras = screens.map((screen) => cameraOf(pose, screen));
    const drawn = draw(cameras);
    if (sample.seq !== appliedSeq) {
      appliedSeq = sample.seq;
      afterFrame = [sample.seq, now(), at, performance.timeOrigin + stamp, NaN];
      record.applied.push(afterFrame);
    }
    record.views = cameras.map((camera, index) => (
      { screen: screens[index].name, seq: sample.seq, t: sample.t, dt, pose, ...camera, show,
        drawn: drawn[index] || [] }));
    record.camera = record.views[0];
    record.drawn = drawn[0] || [];
    record.frameLog.push([at, sample.seq]);
  } else {
    record.drawn = [];
    draw(null);
  }
  record.frames += 1;
  if (scene && screens) record.ready = true;
  frameDone.port2.postMessage(null);
}

// ------------------------------------------------------------------------ the feed

function onPose(pose, arrival) {
  const offset = arrival - pose.t * 1000;
  const restarted = sample && pose.t < sample.t;
  if (clockOffset === null || restarted || offset < clockOffset || offset - clockOffset > 500) {
    clockOffset = offset;
  } else {
    clockOffset += CLOCK_RELAX;
  }
  sample = pose;
  record.received.push([pose.seq, arrival, (pose.received ?? NaN) * 1000, (pose.sent ?? NaN) * 1000]);
}

function onSettings(message) {
  show = message.show;
  record.show = show;
  if (message.scene_version !== sceneVersion) {
    loadScene(message.scene_version).catch((err) => { record.error = String(err); loadingVersion = -1; });
  }
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  let query = `token=${encodeURIComponent(options.token)}`;
  if (options.screens) query += `&screens=${encodeURIComponent(options.screens)}`;
  else if (options.screen) query += `&screen=${encodeURIComponent(options.screen)}`;
  const socket = new WebSocket(`${scheme}://${location.host}/display/ws?${query}`);
  socket.onopen = () => {
    askFresh = () => { if (socket.readyState === WebSocket.OPEN) socket.send("fresh"); };
  };
  socket.onmessage = (event) => {
    const arrival = now();
    const message = JSON.parse(event.data);
    if (message.type === "pose") {
      onPose(message, arrival);
      socket.send("ack"); // the server sends the next pose only when this one has arrived
    }
    else if (message.type === "hello") {
      screens = message.screens || [message.screen];
      eyeLocal = message.eye;
      record.screen = screens[0];
      record.screens = screens;
      onSettings(message);
    } else if (message.type === "settings") onSettings(message);
  };
  socket.onclose = () => {
    askFresh = null;
    setTimeout(connect, 1000);
  };
}

// Runs the screen on `canvas` (an HTMLCanvasElement or an OffscreenCanvas) for the page's
// `options` (token, screen, screens), sending what it did to `report` after every frame;
// returns its resize(width, height), the drawing buffer's size in pixels.
export function startDisplay(onCanvas, pageOptions, onReport) {
  canvas = onCanvas;
  options = pageOptions;
  report = onReport;
  const renderer = rendererName();
  const antialias = renderer !== null && !SOFTWARE_RENDERER.test(renderer);
  Object.assign(record, { renderer, antialias, frames: 0 });
  // desynchronized: the browser may show the canvas's frames without waiting for its
  // compositor's frame, where it can (with Chromium's software compositor it made no
  // difference we could measure, on the main thread or in a worker).
  gl = canvas.getContext("webgl2", { antialias, alpha: false, desynchronized: true });
  if (!gl) {
    report({ error: "WebGL2 is not available" });
  } else {
    setUpPrograms();
    connect();
    requestAnimationFrame(frame);
  }
  return (width, height) => { wantedSize = [width, height]; };
}
