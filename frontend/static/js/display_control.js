// steerlab: the console's control of the participant screens (what they show, their light)
// and the link of each screen to open on the projectors' browsers. Only this logged-in page
// changes them, through /api/display; the screens themselves take no input.
import { api, el } from "/static/js/api.js";

const $ = (id) => document.getElementById(id);

function render(state) {
  $("display-state").textContent =
    `Showing ${state.show === "road" ? "the road" : "a blank screen"}, ${state.light} light, ${state.rate_hz} Hz.`;
  const host = location.hostname.includes(":") ? `[${location.hostname}]` : location.hostname;
  $("display-links").replaceChildren(...Object.entries(state.paths || {}).map(([name, path]) => {
    const url = `${location.protocol}//${host}:${state.port}${path}`;
    return el("li", {}, `${name}: `, el("a", { href: url, target: "_blank", rel: "noopener" }, url));
  }));
  $("display-road").disabled = state.show === "road";
  $("display-blank").disabled = state.show === "blank";
  $("display-day").disabled = state.light === "day";
  $("display-dusk").disabled = state.light === "dusk";
}

async function load() {
  try {
    render(await api("GET", "/api/display"));
  } catch (err) {
    $("display-state").textContent = err.message;
  }
}

async function change(body) {
  try {
    await api("PUT", "/api/display", body);
  } catch (err) {
    $("display-state").textContent = err.message;
  }
  await load();
}

$("display-road").addEventListener("click", () => change({ show: "road" }));
$("display-blank").addEventListener("click", () => change({ show: "blank" }));
$("display-day").addEventListener("click", () => change({ light: "day" }));
$("display-dusk").addEventListener("click", () => change({ light: "dusk" }));
load();
