// steerlab: the participant tablet — pairing, then the questionnaire due now, calmly.
//
// - Pairing: the experimenter's one-time code (typed, or in the link's #code=...) becomes a
//   bearer token kept in localStorage; the tablet then reads only /api/tablet/due.
// - Answers are kept in localStorage while they are given (a reload loses nothing), and a
//   finished questionnaire goes to an outbox with a client submission id before it is sent:
//   without network it stays there and is sent when the connection returns; the server stores
//   a retried submission once.
// - Between questionnaires a neutral "please wait" screen polls for the next one. Condition
//   names never reach the tablet ("Drive 2 of 9").
// - Once per pairing a welcome screen explains the tablet and offers a practice question
//   (never sent); a questionnaire that falls due takes precedence over it.
// - A dark theme for a darkened simulator room (the "Dark" button, kept on the tablet).

const TOKEN_KEY = "steerlab.tablet.token";
const DRAFT_KEY = "steerlab.tablet.draft";
const OUTBOX_KEY = "steerlab.tablet.outbox";
const WELCOMED_KEY = "steerlab.tablet.welcomed"; // the pairing whose participant was welcomed
const THEME_KEY = "steerlab.tablet.theme";
const POLL_MS = 2000;
const RETRY_MS = 3000;

const screen = document.getElementById("screen");
let due = null; // last /api/tablet/due answer
let shownKey = null; // key of what the screen shows now
let online = true;

// ---------------------------------------------------------------- small helpers

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [name, value] of Object.entries(attrs)) {
    if (value === null || value === undefined || value === false) continue;
    if (name.startsWith("on") && typeof value === "function") node.addEventListener(name.slice(2), value);
    else node.setAttribute(name, value === true ? "" : String(value));
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

const load = (key, fallback) => {
  try { return JSON.parse(localStorage.getItem(key)) ?? fallback; } catch { return fallback; }
};
const save = (key, value) => localStorage.setItem(key, JSON.stringify(value));

function submissionId() {
  // crypto.getRandomValues works on plain-http lab networks too (randomUUID needs https)
  const bytes = crypto.getRandomValues(new Uint8Array(16));
  return "t" + Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
}

class NetworkError extends Error {}

async function call(method, url, body, token = localStorage.getItem(TOKEN_KEY)) {
  const headers = { Accept: "application/json" };
  if (token) headers.Authorization = `Bearer ${token}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  let response;
  try {
    response = await fetch(url, { method, headers, body: body === undefined ? undefined : JSON.stringify(body), cache: "no-store" });
  } catch (error) {
    throw new NetworkError(String(error));
  }
  let data = null;
  try { data = await response.json(); } catch { data = null; }
  return { status: response.status, ok: response.ok, data };
}

function setOnline(value) {
  if (online === value) return;
  online = value;
  const banner = document.getElementById("net-banner");
  if (banner) banner.hidden = online;
}

// what a questionnaire screen is about: this pairing (a re-paired tablet starts afresh), the
// drive and the questionnaire
const pairingTag = () => (localStorage.getItem(TOKEN_KEY) || "").slice(0, 12);
const questionnaireKey = (view) => view && view.questionnaire ? `${view.drive}|${view.questionnaire.name}|${pairingTag()}` : null;

// ---------------------------------------------------------------- screens

function netBanner() {
  return el("div", { class: "net-banner", id: "net-banner", hidden: online },
    "No connection at the moment. Your answers are kept on this tablet.");
}

function center(title, text, extra) {
  return [netBanner(), el("div", { class: "tablet-center" }, el("h1", {}, title), text ? el("p", {}, text) : null, extra || null)];
}

function show(key, nodes) {
  shownKey = key;
  screen.replaceChildren(...nodes, themeButton());
  screen.dataset.screen = key ? key.split("|")[0] : "";
}

function applyTheme(theme) {
  document.body.classList.toggle("dark", theme === "dark");
  localStorage.setItem(THEME_KEY, theme);
}

function themeButton() {
  const dark = document.body.classList.contains("dark");
  return el("button", {
    type: "button", class: "theme-toggle quiet", id: "theme-toggle", "aria-pressed": dark ? "true" : "false",
    onclick: (event) => {
      applyTheme(document.body.classList.contains("dark") ? "light" : "dark");
      event.currentTarget.setAttribute("aria-pressed", document.body.classList.contains("dark") ? "true" : "false");
      event.currentTarget.textContent = document.body.classList.contains("dark") ? "Light" : "Dark";
    },
  }, dark ? "Light" : "Dark");
}

// ---------------------------------------------------------------- welcome and practice

const welcomed = () => localStorage.getItem(WELCOMED_KEY) === pairingTag();

function showWelcome() {
  const practice = el("div", { class: "practice", id: "practice" },
    el("p", { class: "choice-prompt" }, "Practice: how comfortable is the seat right now? (This answer is not stored.)"),
    el("div", { class: "choice-list q-item", role: "radiogroup", "data-item": "practice" },
      ...[[1, "Comfortable"], [2, "Acceptable"], [3, "Uncomfortable"]].map(([value, label]) => el("button", {
        type: "button", class: "choice", role: "radio", "data-value": value, "aria-checked": "false",
        onclick: (event) => {
          practice.querySelectorAll(".choice").forEach((b) => b.setAttribute("aria-checked", "false"));
          event.currentTarget.setAttribute("aria-checked", "true");
          note.textContent = "That is how it works: tap the answer that fits, then Done.";
        },
      }, el("span", { class: "level" }, value), el("span", {}, label)))));
  const note = el("p", { class: "muted", id: "practice-note", "aria-live": "polite" });
  show("welcome", [netBanner(), el("div", { class: "tablet-welcome" },
    el("h1", {}, "Welcome"),
    el("p", {}, "You will drive a few times in the simulator. After each drive this tablet asks you some short questions about it."),
    el("p", {}, "Tap the answer that fits best: there are no right or wrong answers. If a question is unclear, ask the experimenter."),
    practice, note,
    el("button", { type: "button", class: "big-button", id: "welcome-ready", onclick: () => {
      localStorage.setItem(WELCOMED_KEY, pairingTag());
      shownKey = null;
      render();
    } }, "I am ready"))]);
}

function showPairing(message) {
  const input = el("input", { class: "pair-input", id: "pair-code", maxlength: 8, autocomplete: "off", autocapitalize: "characters", inputmode: "text", "aria-label": "Code" });
  const error = el("p", { class: "form-error", id: "pair-error", role: "alert" }, message || "");
  const form = el("form", { class: "tablet-center", onsubmit: (event) => { event.preventDefault(); pair(input.value); } },
    el("h1", {}, "Welcome"),
    el("p", {}, "Please enter the code the experimenter shows you."),
    input, el("button", { type: "submit", class: "big-button" }, "Connect"), error);
  show("pairing", [form]);
  input.focus();
}

let breakTicker = null;
const waitKey = (view) => `wait|${view ? view.state : ""}|${view && view.state === "break" ? view.break_ends_at : ""}`;
function showWaiting(view) {
  const onBreak = view && view.state === "break";
  const headline = onBreak ? "Time for a break" : "Please wait";
  const text = onBreak
    ? "Relax for a few minutes. The next questions will appear here by themselves."
    : "The experimenter will guide you. The next questions will appear here by themselves.";
  const countdown = onBreak && view.break_ends_at
    ? el("p", { class: "break-countdown", id: "break-countdown", "aria-live": "polite" }) : null;
  show(waitKey(view),
    center(headline, text, countdown || el("p", { class: "wait-dots muted", "aria-hidden": "true" }, "\u00a0")));
  screen.dataset.screen = "wait";
  clearInterval(breakTicker);
  if (countdown) {
    const ends = new Date(view.break_ends_at).getTime();
    const tick = () => {
      const left = Math.max(0, Math.round((ends - Date.now()) / 1000));
      countdown.textContent = left > 0
        ? `${Math.floor(left / 60)}:${String(left % 60).padStart(2, "0")} left`
        : "The break is over. The experimenter will continue with you.";
      if (!left) clearInterval(breakTicker);
    };
    tick();
    breakTicker = setInterval(tick, 500);
  }
}

function showDone(view) {
  show(`end|${view.state}`, center("Thank you", "You have finished. Please tell the experimenter."));
  screen.dataset.screen = "end";
}

function showSending() {
  show("sending", center("Thank you", "Your answers are saved on this tablet and will be sent as soon as the connection is back.",
    el("p", { class: "wait-dots muted" })));
  screen.dataset.screen = "sending";
}

// ---------------------------------------------------------------- questionnaire

function showQuestionnaire(view) {
  const q = view.questionnaire;
  const key = questionnaireKey(view);
  let draft = load(DRAFT_KEY, null);
  if (!draft || draft.key !== key) { draft = { key, answers: {} }; save(DRAFT_KEY, draft); }
  const answers = draft.answers;
  const setAnswer = (name, value) => {
    answers[name] = value;
    save(DRAFT_KEY, { key, answers });
    const item = screen.querySelector(`[data-item="${name}"]`);
    if (item) item.classList.remove("missing");
    if (!missingItems(q, answers).length) missingNote.textContent = "";
  };

  let body;
  if (q.name === "nasa_tlx") body = tlxBody(q, answers, setAnswer);
  else if (q.name === "van_der_laan") body = vdlBody(q, answers, setAnswer);
  else body = choiceBody(q, answers, setAnswer);

  const missingNote = el("div", { class: "missing", id: "missing", role: "alert" });
  const submit = el("button", { type: "button", id: "submit" }, "Done");
  submit.addEventListener("click", () => {
    const missing = missingItems(q, answers);
    screen.querySelectorAll(".q-item").forEach((n) => n.classList.toggle("missing", missing.some((m) => m.name === n.dataset.item)));
    if (missing.length) {
      missingNote.textContent = missing.length === 1
        ? `Please answer: ${itemLabel(q, missing[0])}.`
        : `Please answer all questions. Still open: ${missing.map((m) => itemLabel(q, m)).join(", ")}.`;
      return;
    }
    queueSubmission(key, q.name, { ...answers });
  });

  show(key, [
    netBanner(),
    el("div", { class: "tablet-head" }, el("h1", {}, q.title), view.drive ? el("span", { class: "drive", id: "drive" }, view.drive) : null),
    el("p", { class: "tablet-instructions" }, q.instructions),
    body,
    el("div", { class: "tablet-foot" }, missingNote, submit),
  ]);
  screen.dataset.screen = q.name;
}

function allItems(q) {
  return [...q.items, ...(q.extra_choice_items || [])];
}

function missingItems(q, answers) {
  return allItems(q).filter((item) => answers[item.name] === undefined);
}

function itemLabel(q, item) {
  if (q.name === "nasa_tlx" && item.kind === "scale") return item.prompt.split(":")[0];
  if (q.name === "van_der_laan") return `${item.left_anchor} – ${item.right_anchor}`;
  if (q.items.length === 1) return "the question";
  return item.prompt;
}

function tlxBody(q, answers, setAnswer) {
  const scales = q.items.map((item) => {
    const [title, ...rest] = item.prompt.split(": ");
    const marks = [];
    const count = Math.round((item.maximum - item.minimum) / item.step);
    for (let i = 0; i <= count; i += 1) {
      marks.push(el("span", { class: `mark${i === count / 2 ? " mid" : ""}`, style: `left:${(100 * i) / count}%` }));
    }
    const thumb = el("span", { class: "thumb" });
    const scale = el("div", {
      class: "tlx-scale", role: "slider", tabindex: 0, "aria-label": title,
      "aria-valuemin": item.minimum, "aria-valuemax": item.maximum, "data-name": item.name,
    }, el("span", { class: "track" }), ...marks, thumb);
    const place = (value) => {
      scale.classList.add("answered");
      thumb.style.left = `${(100 * (value - item.minimum)) / (item.maximum - item.minimum)}%`;
      scale.setAttribute("aria-valuenow", value);
      scale.setAttribute("aria-valuetext", `mark ${(value - item.minimum) / item.step + 1} of ${count + 1}`);
    };
    const fromPointer = (event) => {
      const box = scale.getBoundingClientRect();
      const fraction = Math.min(1, Math.max(0, (event.clientX - box.left) / box.width));
      const value = item.minimum + Math.round(fraction * count) * item.step;
      place(value);
      setAnswer(item.name, value);
    };
    scale.addEventListener("pointerdown", (event) => { scale.setPointerCapture(event.pointerId); fromPointer(event); });
    scale.addEventListener("pointermove", (event) => { if (scale.hasPointerCapture(event.pointerId)) fromPointer(event); });
    scale.addEventListener("keydown", (event) => {
      const now = answers[item.name] ?? (item.minimum + item.maximum) / 2;
      const delta = { ArrowLeft: -item.step, ArrowRight: item.step }[event.key];
      if (delta === undefined) return;
      event.preventDefault();
      const value = Math.min(item.maximum, Math.max(item.minimum, now + delta));
      place(value);
      setAnswer(item.name, value);
    });
    if (answers[item.name] !== undefined) place(answers[item.name]);
    return el("div", { class: "tlx-item q-item", "data-item": item.name },
      el("div", { class: "title" }, title),
      el("div", { class: "prompt" }, rest.join(": ")),
      scale,
      el("div", { class: "tlx-anchors" }, el("span", {}, item.left_anchor), el("span", {}, item.right_anchor)));
  });
  const extra = (q.extra_choice_items || []).map((item) => pairRow(item, answers, setAnswer));
  return el("div", { class: "tlx-grid" }, ...scales, ...extra);
}

function pairRow(item, answers, setAnswer) {
  const buttons = item.options.map((option) => el("button", {
    type: "button", class: "choice", role: "radio", "aria-checked": answers[item.name] === option.value ? "true" : "false",
    onclick: (event) => {
      event.currentTarget.parentElement.querySelectorAll(".choice").forEach((b) => b.setAttribute("aria-checked", "false"));
      event.currentTarget.setAttribute("aria-checked", "true");
      setAnswer(item.name, option.value);
    },
  }, option.label));
  return el("div", { class: "tlx-item q-item", "data-item": item.name, role: "radiogroup" },
    el("div", { class: "prompt" }, item.prompt), el("div", { class: "choice-list" }, ...buttons));
}

function choiceBody(q, answers, setAnswer) {
  return el("div", { style: "flex:1;display:flex;flex-direction:column" }, ...q.items.map((item) => {
    const buttons = item.options.map((option) => el("button", {
      type: "button", class: "choice", role: "radio", "data-value": option.value,
      "aria-checked": answers[item.name] === option.value ? "true" : "false",
      onclick: (event) => {
        group.querySelectorAll(".choice").forEach((b) => b.setAttribute("aria-checked", "false"));
        event.currentTarget.setAttribute("aria-checked", "true");
        setAnswer(item.name, option.value);
      },
    }, el("span", { class: "level" }, option.value), el("span", {}, option.label)));
    const group = el("div", { class: "choice-list q-item", role: "radiogroup", "aria-label": item.prompt, "data-item": item.name }, ...buttons);
    return el("div", { style: "flex:1;display:flex;flex-direction:column" },
      el("p", { class: "choice-prompt" }, item.prompt), group);
  }));
}

function vdlBody(q, answers, setAnswer) {
  return el("div", { class: "vdl-list" }, ...q.items.map((item) => {
    const boxes = [];
    for (let position = item.minimum; position <= item.maximum; position += item.step) {
      boxes.push(el("button", {
        type: "button", class: "vdl-box", role: "radio", "data-value": position,
        "aria-label": `${item.left_anchor} – ${item.right_anchor}: box ${position} of ${item.maximum}`,
        "aria-checked": answers[item.name] === position ? "true" : "false",
        onclick: (event) => {
          row.querySelectorAll(".vdl-box").forEach((b) => b.setAttribute("aria-checked", "false"));
          event.currentTarget.setAttribute("aria-checked", "true");
          setAnswer(item.name, position);
        },
      }));
    }
    const row = el("div", { class: "vdl-row q-item", role: "radiogroup", "data-item": item.name },
      el("span", { class: "pole left" }, item.left_anchor),
      el("div", { class: "vdl-boxes" }, ...boxes),
      el("span", { class: "pole right" }, item.right_anchor));
    return row;
  }));
}

// ---------------------------------------------------------------- sending

function queueSubmission(key, questionnaire, answers) {
  const outbox = load(OUTBOX_KEY, []);
  if (!outbox.some((entry) => entry.key === key)) {
    // the entry keeps the token it was answered under: answers always reach their own session
    outbox.push({ key, questionnaire, answers, submission_id: submissionId(), token: localStorage.getItem(TOKEN_KEY) });
    save(OUTBOX_KEY, outbox);
  }
  localStorage.removeItem(DRAFT_KEY);
  flushOutbox();
}

let flushing = false;
async function flushOutbox() {
  if (flushing) return;
  flushing = true;
  try {
    let outbox = load(OUTBOX_KEY, []);
    while (outbox.length) {
      const entry = outbox[0];
      let result;
      try {
        result = await call("POST", "/api/tablet/responses", {
          submission_id: entry.submission_id, questionnaire: entry.questionnaire, answers: entry.answers,
        }, entry.token);
      } catch (error) {
        if (!(error instanceof NetworkError)) throw error;
        setOnline(false);
        if (shownKey === entry.key || shownKey === "sending") showSending();
        setTimeout(flushOutbox, RETRY_MS);
        return;
      }
      setOnline(true);
      outbox = load(OUTBOX_KEY, []).filter((e) => e.submission_id !== entry.submission_id);
      save(OUTBOX_KEY, outbox);
      if (result.status === 401) {
        // the pairing it was answered under was revoked: the answers cannot be sent any more
        if (entry.token === localStorage.getItem(TOKEN_KEY)) {
          localStorage.removeItem(TOKEN_KEY);
          showPairing("This tablet is no longer paired. Please ask the experimenter.");
          return;
        }
        continue;
      }
      if (result.status === 422 && shownKey === entry.key) {
        // the server refused the answers: show why, keep them for a correction
        save(DRAFT_KEY, { key: entry.key, answers: entry.answers });
        const note = document.getElementById("missing");
        if (note) note.textContent = describe(result.data);
        return;
      }
    }
    await poll();
  } finally {
    flushing = false;
  }
}

function describe(data) {
  if (!data || !data.detail) return "The answers could not be stored.";
  if (typeof data.detail === "string") return data.detail;
  return data.detail.map((d) => d.msg).join("; ");
}

// ---------------------------------------------------------------- the loop

async function pair(code) {
  const clean = code.trim().toUpperCase().replace(/[\s-]/g, "");
  if (!clean) { showPairing("Please enter the code."); return; }
  let result;
  try {
    result = await call("POST", "/api/tablet/pair", { code: clean });
  } catch {
    showPairing("No connection to the lab. Please try again in a moment.");
    return;
  }
  if (!result.ok) { showPairing("This code does not work. Please ask the experimenter for a new one."); return; }
  localStorage.setItem(TOKEN_KEY, result.data.token);
  localStorage.removeItem(DRAFT_KEY);
  await poll();
}

async function poll() {
  if (!localStorage.getItem(TOKEN_KEY)) return;
  let result;
  try {
    result = await call("GET", "/api/tablet/due");
  } catch {
    setOnline(false);
    return;
  }
  setOnline(true);
  if (result.status === 401) { localStorage.removeItem(TOKEN_KEY); showPairing(); return; }
  if (!result.ok) return;
  due = result.data;
  render();
}

function render() {
  const key = questionnaireKey(due);
  const outbox = load(OUTBOX_KEY, []);
  if (key && outbox.some((entry) => entry.key === key)) {
    if (shownKey !== "sending") showSending();
    return;
  }
  if (due.state === "questionnaire") {
    if (shownKey !== key) showQuestionnaire(due);
  } else if (due.state === "done" || due.state === "stopped") {
    if (shownKey !== `end|${due.state}`) showDone(due);
  } else if (!welcomed()) {
    if (shownKey !== "welcome") showWelcome();
  } else if (shownKey !== waitKey(due)) {
    showWaiting(due);
  }
}

async function keepScreenOn() {
  // the tablet should not lock between questionnaires (needs https; harmless without)
  try { if (navigator.wakeLock) await navigator.wakeLock.request("screen"); } catch { /* optional */ }
}

async function start() {
  const theme = new URLSearchParams(location.search).get("theme") || localStorage.getItem(THEME_KEY);
  applyTheme(theme === "dark" ? "dark" : "light");
  keepScreenOn();
  document.addEventListener("visibilitychange", () => { if (document.visibilityState === "visible") keepScreenOn(); });
  const match = /[#&]code=([A-Za-z0-9-]+)/.exec(location.hash);
  if (match) {
    history.replaceState(null, "", location.pathname); // the code is single-use: do not keep it
    await pair(match[1]);
  } else if (localStorage.getItem(TOKEN_KEY)) {
    showWaiting(null);
    await poll();
  } else {
    showPairing();
  }
  if (load(OUTBOX_KEY, []).length) flushOutbox();
  setInterval(() => { if (!flushing && load(OUTBOX_KEY, []).length) flushOutbox(); else poll(); }, POLL_MS);
  window.addEventListener("online", () => flushOutbox());
}

start();
