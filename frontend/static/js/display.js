// The participant's screen page: one full-window canvas, drawn by display_view.js in a
// worker (display_worker.js) on the canvas's OffscreenCanvas, so that nothing the page's
// main thread does (its compositing, its other tasks) delays a pose on its way to a frame;
// where a browser has no OffscreenCanvas, the same code draws on this thread.
// The page reads no input: nothing on it can be clicked, and what it shows is chosen by
// the experimenter's console only.
//
// window.steerlabDisplay holds what the screen did (display_view.js says what), for tests
// and the latency benchmark, `thread`, where it draws ("worker" or "main"), and
// `workerClock`, the worker's clock against the page's.

const LOG_LIMIT = 200000; // rows kept of each log
const CLOCK_CHECKS = 50;
const now = () => performance.timeOrigin + performance.now();

const params = new URLSearchParams(location.search);
const options = {
  token: params.get("token") || "",
  screen: params.get("screen") || "",
  // screens=left,centre,right: one canvas across the window, a viewport per screen, left
  // to right in that order (one page and one drawing context for a PC driving several
  // projectors).
  screens: params.get("screens") || "",
  // renderer=2d|webgl: what draws (display_view.js chooses by default).
  renderer: params.get("renderer") || "",
};
// Render scale: the canvas draws this share of the window's pixels in each direction and
// the browser stretches the picture to the window (0.25-1; 1 by default). For a display PC
// that renders in software, where a frame's cost grows with its pixels.
const renderScale = Math.min(Math.max(Number(params.get("scale")) || 1, 0.25), 1);
const canvas = document.getElementById("road");
const inWorker = typeof canvas.transferControlToOffscreen === "function";

const record = {
  ready: false, frames: 0, received: [], applied: [], frameLog: [], camera: null, screen: null,
  screens: null, views: null, show: null, light: null, error: null, renderer: null,
  antialias: null, chunks: 0, drawn: [], thread: inWorker ? "worker" : "main", workerClock: null,
};
window.steerlabDisplay = record;

// A frame's report: the logs' new rows are appended, the rest replaced.
function merge(update) {
  for (const [name, value] of Object.entries(update)) {
    if (name === "frames") record.frames += value;
    else if (["received", "applied", "frameLog"].includes(name)) {
      const room = LOG_LIMIT - record[name].length;
      if (room > 0) record[name].push(...value.slice(0, room));
    } else record[name] = value;
  }
}

// The drawing buffer's size [px]: the window's, times the render scale.
function bufferSize() {
  const ratio = (window.devicePixelRatio || 1) * renderScale;
  return [canvas.clientWidth, canvas.clientHeight].map((n) => Math.max(1, Math.round(n * ratio)));
}

document.addEventListener("contextmenu", (event) => event.preventDefault());

if (inWorker) {
  const worker = new Worker("/display/display_worker.js", { type: "module" });
  // The worker's clock against this one's: the tightest of CLOCK_CHECKS round trips
  // brackets (worker − page) [ms]; Chromium counts both from one clock (the bracket holds
  // 0), which the latency benchmark checks.
  let pinged = null;
  let checks = 0;
  const ping = () => { pinged = now(); worker.postMessage({ ping: true }); };
  worker.onmessage = (event) => {
    if (event.data.pong === undefined) {
      merge(event.data);
      if (pinged === null && checks < CLOCK_CHECKS && record.ready) ping();
      return;
    }
    const back = now();
    const bracket = [event.data.pong - back, event.data.pong - pinged];
    const kept = record.workerClock;
    if (!kept || bracket[1] - bracket[0] < kept[1] - kept[0]) record.workerClock = bracket;
    pinged = null;
    checks += 1;
  };
  worker.onerror = (event) => { record.error = `worker: ${event.message}`; };
  const offscreen = canvas.transferControlToOffscreen();
  worker.postMessage({ canvas: offscreen, options, size: bufferSize() }, [offscreen]);
  addEventListener("resize", () => worker.postMessage({ size: bufferSize() }));
} else {
  const { startDisplay } = await import("/display/display_view.js");
  const resize = startDisplay(canvas, options, merge);
  resize(...bufferSize());
  addEventListener("resize", () => resize(...bufferSize()));
}
