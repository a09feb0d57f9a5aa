// The participant's screen drawn off the page's main thread: the page (display.js) sends
// its canvas's OffscreenCanvas, its address's options and the canvas's size, then new sizes;
// display_view.js draws, and each frame's report goes back to the page, as does this
// thread's clock when the page pings it.

import { startDisplay } from "/display/display_view.js";

let resize = null;
onmessage = (event) => {
  if (event.data.ping) {
    postMessage({ pong: performance.timeOrigin + performance.now() });
    return;
  }
  const { canvas, options, size } = event.data;
  if (canvas) resize = startDisplay(canvas, options, (update) => postMessage(update));
  if (size && resize) resize(...size);
};
