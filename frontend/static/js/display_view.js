// The participant's screen, drawn: the road from the driver's eye, nothing else.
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
// Two renderers draw the same scene from the same cameras (this file's): WebGL2
// (display_webgl.js) where WebGL runs on a GPU, and a 2D canvas (display_2d.js) where it
// runs in software (SwiftShader, llvmpipe) or not at all: without a GPU, Chromium
// composites in software and reads every WebGL frame back, and the thread that drew waits
// for it (~13 ms a frame here), while a 2D canvas is rasterised straight into the picture
// the compositor shows, at half the CPU (benchmarks/bench_display.py). ?renderer=2d or
// ?renderer=webgl overrides the choice. Either way drawing is frugal: the road comes in
// chunks of about 100 m and a frame draws only those within the screen's view and its fog.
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
// `camera` and `drawn`, those of its first screen, `drawing`, the renderer ("2d" or
// "webgl"), `renderer`, what WebGL runs on here (null without WebGL2), and `antialias`,
// whether edges are smoothed (2D always; WebGL multisamples on a GPU only).

import { makeCanvas2d } from "/display/display_2d.js";
import { isSoftwareRenderer, makeWebgl, webglRendererName } from "/display/display_webgl.js";

const MAX_EXTRAPOLATION = 0.1; // s: beyond this a missing update freezes the view
const CLOCK_RELAX = 0.05; // ms per pose: lets the clock offset follow a sim that runs slow
const LOOK_DISTANCE = 50.0; // m, as scene.driver_camera
// What both renderers draw alike: nothing nearer than NEAR (nothing of the car is drawn, so
// nothing is nearer than the road), and a sky of SKY_ROWS + 1 rows of colour (skyRows).
const VIEW = { near: 0.5, skyRows: 24 };
// Ours: how long before its next frame is due a page asks the viewer for the newest state
// ("fresh"). A pose takes 1-2 ms from the viewer to the page here (benchmarks/bench_display.py,
// its socket hop), so at 4 ms it arrives before the frame; the pump's own sends still come.
const FRESH_LEAD_MS = 4.0;

let renderer = null; // display_2d.js's or display_webgl.js's
let canvas = null;
let options = null; // token, screen, screens, renderer: the page's address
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
let scene = null; // what culling needs (chunks' circles, the fog) and the renderer's own
let sample = null;
let clockOffset = null; // ms: arrival − trial time of the least-delayed pose
let appliedSeq = -1;

async function loadScene(version) {
  if (loadingVersion === version) return;
  loadingVersion = version;
  const response = await fetch(`/display/scene?token=${encodeURIComponent(options.token)}`, { cache: "no-store" });
  if (!response.ok) throw new Error(`scene: HTTP ${response.status}`);
  const data = await response.json();
  if (loadingVersion !== version) return; // a newer version was asked for meanwhile
  const old = scene;
  scene = {
    chunks: data.chunks.map((c) => ({ x: c.centre[0], y: c.centre[1], radius: c.radius })),
    fogFar: data.fog.far,
    fogColour: data.fog.colour,
    drawn: renderer.build(data),
  };
  sceneVersion = version;
  record.chunks = scene.chunks.length;
  record.light = data.light;
  if (old) renderer.drop(old.drawn);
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

// The camera's axes in the world: right, up and forward (z up).
function basisOf({ yaw, pitch }) {
  const forward = [Math.cos(pitch) * Math.cos(yaw), Math.cos(pitch) * Math.sin(yaw), Math.sin(pitch)];
  const right = [Math.sin(yaw), -Math.cos(yaw), 0.0]; // forward × z, normalised
  const up = [
    right[1] * forward[2] - right[2] * forward[1],
    right[2] * forward[0] - right[0] * forward[2],
    right[0] * forward[1] - right[1] * forward[0],
  ];
  return { right, up, forward };
}

// The sky's rows of colour on a view, from the horizon up: row k is where the colour is k /
// skyRows of the way from the horizon's to the top's (it rises with the elevation to the
// power 0.6, up to 0.8 rad), as a height on the screen (−1 its bottom, 1 its top); the
// renderers interpolate the colour between rows and paint the ground below the horizon.
function skyRows(camera, lens) {
  const rows = new Float32Array(VIEW.skyRows + 1);
  for (let row = 0; row <= VIEW.skyRows; row += 1) {
    const elevation = 0.8 * (row / VIEW.skyRows) ** (1 / 0.6);
    rows[row] = Math.tan(elevation - camera.pitch) / lens.tanHalfHeight;
  }
  return rows;
}

// tan of half the screen's horizontal and vertical field of view.
function lensOf(screen, aspect) {
  const tanHalfWidth = Math.tan((screen.fov_deg * Math.PI) / 360);
  return { tanHalfWidth, tanHalfHeight: tanHalfWidth / aspect };
}

// ------------------------------------------------------------------------ drawing

// The chunks that may show on this screen: those whose bounding circle reaches into the
// screen's horizontal wedge from the eye, no farther than the fog's end (beyond it
// everything has the fog's colour). The wedge is the view frustum's trace on the ground,
// widened by a metre for its pitch and the posts.
function visibleChunks(camera, tanHalfWidth) {
  const half = Math.atan(tanHalfWidth);
  const [ex, ey] = camera.eye;
  const far = scene.fogFar;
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

// Every screen's view in its own viewport, side by side across the canvas; returns the
// chunks each drew.
function draw(cameras) {
  const [width, height] = wantedSize;
  const road = show === "road" && scene && cameras;
  const clear = show === "road" && scene ? scene.fogColour : [0, 0, 0];
  const views = road ? cameras.map((camera, index) => {
    const left = Math.round((index * width) / cameras.length);
    const right = Math.round(((index + 1) * width) / cameras.length);
    const lens = lensOf(screens[index], (right - left) / height);
    return { left, right, camera, basis: basisOf(camera), lens, sky: skyRows(camera, lens),
      chunks: visibleChunks(camera, lens.tanHalfWidth) };
  }) : null;
  renderer.draw(width, height, views, scene && scene.drawn, clear);
  return views ? views.map((view) => view.chunks) : [];
}

// A task posted from a frame's callback runs once the thread is done with that frame (its
// commit; for WebGL on a software compositor, the read-back of the picture, which waits for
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

// The renderer a page draws with: the one `asked` for (?renderer=2d|webgl), else WebGL
// where it runs on a GPU and the 2D canvas where it does not (see the top of this file).
function chooseRenderer(asked, webglName) {
  if (asked === "webgl" || (asked !== "2d" && webglName !== null && !isSoftwareRenderer(webglName))) {
    const webgl = makeWebgl(canvas, VIEW, webglName);
    if (webgl) return webgl;
  }
  return makeCanvas2d(canvas, VIEW);
}

// Runs the screen on `canvas` (an HTMLCanvasElement or an OffscreenCanvas) for the page's
// `options` (token, screen, screens, renderer), sending what it did to `report` after every
// frame; returns its resize(width, height), the drawing buffer's size in pixels.
export function startDisplay(onCanvas, pageOptions, onReport) {
  canvas = onCanvas;
  options = pageOptions;
  report = onReport;
  const webglName = webglRendererName();
  renderer = chooseRenderer(options.renderer, webglName);
  if (!renderer) {
    report({ error: "neither a 2D nor a WebGL2 context is available" });
  } else {
    Object.assign(record, { renderer: webglName, drawing: renderer.kind, antialias: renderer.antialias, frames: 0 });
    connect();
    requestAnimationFrame(frame);
  }
  return (width, height) => { wantedSize = [width, height]; };
}
