// steerlab: the session page — what happens now and next, the rig controls, live readouts,
// the break timer, tablet pairing, the drive list, rig health and the 3D view.
import { api, blobUrl, el, every, fmt } from "/static/js/api.js";
import { beep, setDerivedAlerts, setStoredAlerts } from "/static/js/console.js";
import { healthAlerts, level, NODES, rateText, supervisedServices } from "/static/js/health.js";

const root = document.getElementById("session-root");
const sessionId = root.dataset.sessionId;
const VEHICLE_WIDTH = Number(root.dataset.vehicleWidth); // the front track TLC uses [m]
const $ = (id) => document.getElementById(id);

const QUESTIONNAIRE_NAMES = { nasa_tlx: "NASA-TLX", nausea: "Nausea", van_der_laan: "Van der Laan" };
const SHORT_NAMES = { nasa_tlx: "TLX", nausea: "Nausea", van_der_laan: "VdL" };

const LIVE_STALE_S = 2.0; // telemetry older than this is shown as stale [s]

let view = null; // the session view from /api/sessions/{id}
let live = null; // the latest /api/rig/stream event
let breakTimer = null;

// ---------------------------------------------------------------- session view

function stepText(step) {
  if (!step) return ["–", ""];
  switch (step.kind) {
    case "consent": return ["Informed consent", "confirm that the participant consented"];
    case "demographics": return ["Demographics", "age, gender, years of licence"];
    case "trial": {
      const trial = view.trials.find((t) => t.index === step.trial_index);
      return [step.label.replaceAll(" ", "\u00a0"), trial ? `${trial.condition} · ${trial.kind} · ${trial.lane_width} m road` : ""];
    }
    case "questionnaire": return [QUESTIONNAIRE_NAMES[step.questionnaire] || step.questionnaire, `on the tablet, after ${step.label}`];
    case "break": return ["Break", "after the block"];
    case "done": return ["Done", "all drives and questionnaires complete"];
    default: return [step.kind, ""];
  }
}

function dueTrial() {
  const step = view && view.current_step;
  if (!step || step.kind !== "trial") return null;
  return view.trials.find((t) => t.index === step.trial_index) || null;
}

function nextTrial() {
  const step = view && view.next_step;
  if (!step || step.kind !== "trial") return null;
  return view.trials.find((t) => t.index === step.trial_index) || null;
}

function runningTrial() {
  if (!view || !live || live.active_run_id === null || live.active_run_id === undefined) return null;
  return view.trials.find((t) => t.runs.some((r) => r.id === live.active_run_id)) || null;
}

let loading = null;
function loadSession() {
  // one request at a time: the timer, the live stream and the buttons all ask for it
  loading = loading || api("GET", `/api/sessions/${sessionId}`).then((data) => {
    view = data;
    renderSession();
  }).finally(() => { loading = null; });
  return loading;
}

function renderSession() {
  $("session-title").textContent = `Participant ${view.participant_code}`;
  document.title = `${view.participant_code} · session · steerlab`;
  $("session-state").textContent = view.state + (view.stop_reason ? `: ${view.stop_reason}` : "");
  $("session-state").className = `badge ${view.state}`;
  // a drive that ended early is not a completed one: counted apart
  const early = view.trials_ended_early ? ` · ${view.trials_ended_early} ended early` : "";
  $("session-sequence").textContent = `sequence #${view.sequence_index + 1} (${view.sequence_label}) · ${view.trials_completed} of ${view.trials_total} drives completed${early}`;
  $("back-to-study").href = `/console/studies/${view.study_id}`;

  const [nowWhat, nowDetail] = view.state === "active" ? stepText(view.current_step)
    : view.state === "stop_pending" ? ["Stop rule met: confirm below", view.stop_detail || ""]
      : [view.state === "done" ? "Session complete" : "Session stopped", view.stop_detail || ""];
  const [nextWhat, nextDetail] = stepText(view.next_step);
  $("now-what").textContent = nowWhat;
  $("now-detail").textContent = nowDetail;
  $("next-what").textContent = view.state === "active" ? nextWhat : "–";
  $("next-detail").textContent = view.state === "active" ? nextDetail : "";

  for (const id of ["pair-card", "stop-card"]) $(id).hidden = view.state !== "active";
  $("stop-rule-card").hidden = view.state !== "stop_pending";
  if (view.state === "stop_pending") $("stop-rule-detail").textContent = `${view.participant_code}: ${view.stop_detail}.`;
  $("resume-card").hidden = view.state !== "stopped";
  renderStepActions();
  renderNotes();
  renderDemographics();
  renderBreak();
  renderTrials();
  renderControls();
}

let shownStep = null;
function renderStepActions() {
  const box = $("step-actions");
  const step = view.current_step;
  // the view reloads every 2 s: keep what is shown (and half-filled forms) while the step stays
  const due = dueTrial();
  const key = JSON.stringify([view.step_index, view.state, due && due.status]);
  if (key === shownStep) return;
  shownStep = key;
  $("control-error").textContent = ""; // an error about the step before no longer applies
  box.replaceChildren();
  if (!step) return;
  if (step.kind === "consent") {
    box.append(el("button", { type: "button", id: "btn-consent", onclick: () => act(`/api/sessions/${sessionId}/consent`) },
      "Confirm informed consent"));
  } else if (step.kind === "demographics") {
    const form = el("form", { class: "inline-fields", id: "demographics-form" },
      el("div", { class: "field" }, el("label", { for: "d-age" }, "Age"), el("input", { id: "d-age", type: "number", min: 16, max: 100, required: true })),
      el("div", { class: "field" }, el("label", { for: "d-gender" }, "Gender"), el("select", { id: "d-gender" },
        ...["female", "male", "non_binary", "prefer_not_to_say"].map((g) => el("option", { value: g }, g.replaceAll("_", " "))))),
      el("div", { class: "field" }, el("label", { for: "d-licence" }, "Licence [years]"), el("input", { id: "d-licence", type: "number", min: 0, max: 85, step: 0.5, required: true })),
      el("button", { type: "submit" }, "Save"));
    form.addEventListener("submit", (event) => {
      event.preventDefault();
      act(`/api/sessions/${sessionId}/demographics`, {
        age: Number($("d-age").value), gender: $("d-gender").value, licence_years: Number($("d-licence").value),
      });
    });
    box.append(form);
  } else if (step.kind === "trial") {
    const trial = dueTrial();
    if (trial && trial.status === "ended_early") {
      box.append(el("p", { class: "stale-note" }, `${trial.label} ended early. Start it again, or accept the partial drive.`),
        el("button", { type: "button", class: "secondary", onclick: () => act(`/api/sessions/${sessionId}/trial/accept-partial`) },
          "Accept the partial drive"));
    }
  } else if (step.kind === "questionnaire") {
    box.append(el("p", { class: "muted" }, "The participant answers on the tablet; this page moves on by itself."),
      el("button", { type: "button", class: "quiet", id: "btn-paper", onclick: () => showPaperForm(step.questionnaire) },
        "Enter the answers from a paper form"));
  }

}

function randomId(prefix) {
  const bytes = crypto.getRandomValues(new Uint8Array(12));
  return prefix + Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
}

// The fallback when a tablet fails: the experimenter types the answers of a paper form.
async function showPaperForm(name) {
  const definition = await api("GET", `/api/questionnaires/${name}`);
  const items = [...definition.items, ...(definition.extra_choice_items || [])];
  const submissionId = randomId("paper");
  const error = el("p", { class: "form-error", role: "alert" });
  const fields = items.map((item) => {
    const options = item.kind === "choice"
      ? item.options.map((o) => [o.value, `${o.value} · ${o.label}`])
      : Array.from({ length: Math.round((item.maximum - item.minimum) / item.step) + 1 }, (_, i) => {
        const value = item.minimum + i * item.step;
        const pole = value === item.minimum ? ` (${item.left_anchor})` : value === item.maximum ? ` (${item.right_anchor})` : "";
        return [value, `${value}${pole}`];
      });
    return el("div", { class: "field" },
      el("label", { for: `paper-${item.name}` }, item.kind === "choice" && items.length === 1 ? item.prompt : item.prompt.split(":")[0]),
      el("select", { id: `paper-${item.name}`, "data-item": item.name },
        el("option", { value: "" }, "—"), ...options.map(([value, label]) => el("option", { value }, label))));
  });
  // the language of the paper form is stored with the answers, like a tablet's
  const language = el("select", { id: "paper-language" },
    ...[["en", "English"], ["nl", "Nederlands"], ["de", "Deutsch"]].map(([code, name]) => el("option", { value: code }, name)));
  const form = el("form", { id: "paper-form", class: "paper-form" },
    el("h3", {}, `${definition.title} (paper form)`),
    el("div", { class: "field" }, el("label", { for: "paper-language" }, "Language of the paper form"), language), ...fields,
    el("div", { class: "row" }, el("button", { type: "submit" }, "Store the answers"),
      el("button", { type: "button", class: "quiet", onclick: () => form.remove() }, "Cancel")), error);
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const answers = {};
    const missing = [];
    for (const select of form.querySelectorAll("select[data-item]")) {
      if (select.value === "") missing.push(select.previousElementSibling.textContent);
      else answers[select.dataset.item] = Number(select.value);
    }
    if (missing.length) { error.textContent = `Still open: ${missing.join(", ")}.`; return; }
    try {
      await api("POST", `/api/sessions/${sessionId}/responses`, { submission_id: submissionId, questionnaire: name, answers, language: language.value });
      form.remove();
      shownStep = null;
      await loadSession();
    } catch (err) {
      error.textContent = err.message;
    }
  });
  const old = $("paper-form");
  if (old) old.remove();
  $("step-actions").append(form);
}

let breakChimed = null; // the break whose end was announced
function renderBreak() {
  const card = $("break-card");
  clearInterval(breakTimer);
  if (!view.break_ends_at) { card.hidden = true; $("break-over").hidden = true; return; }
  card.hidden = false;
  const ends = new Date(view.break_ends_at).getTime();
  const tick = () => {
    const left = Math.max(0, Math.round((ends - Date.now()) / 1000));
    $("break-timer").textContent = `${Math.floor(left / 60)}:${String(left % 60).padStart(2, "0")}`;
    $("btn-end-break").disabled = left > 0;
    $("btn-end-break-early").hidden = left === 0;
    $("break-over").hidden = left > 0;
    if (left === 0 && breakChimed !== view.break_ends_at) {
      breakChimed = view.break_ends_at; // once per break, also across the 2 s reloads
      beep();
    }
  };
  tick();
  breakTimer = setInterval(tick, 500);
}

let notesShown = null;
function renderNotes() {
  const key = JSON.stringify([view.notes, view.trials.length, view.read_only]);
  if (key === notesShown) return; // keep a half-typed note across the 2 s reloads
  notesShown = key;
  $("notes-list").replaceChildren(...(view.notes.length ? view.notes.map((n) => el("li", { "data-note": n.id },
    el("span", { class: "small muted" }, `${new Date(n.created_at).toLocaleString()} · ${n.author} · ${n.drive ? `drive ${n.drive}` : "session"}`),
    el("div", {}, n.text))) : [el("li", { class: "muted small" }, "No notes yet.")]));
  const select = $("note-drive");
  const chosen = select.value;
  select.replaceChildren(el("option", { value: "" }, "the session"),
    ...view.trials.map((t) => el("option", { value: t.index }, `drive ${t.index + 1} (${t.condition})`)));
  select.value = chosen;
  $("note-form").hidden = view.read_only;
}

$("note-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  const drive = $("note-drive").value;
  await act(`/api/sessions/${sessionId}/notes`, {
    text: $("note-text").value, trial_index: drive === "" ? null : Number(drive),
  });
  if (!$("control-error").textContent) $("note-text").value = "";
});

function renderDemographics() {
  const d = view.demographics;
  const entered = d.age !== null && d.age !== undefined;
  $("demographics-card").hidden = !entered;
  if (!entered) return;
  $("demographics-now").textContent = `age ${d.age} · ${d.gender.replaceAll("_", " ")} · licence ${d.licence_years} years`;
  $("btn-edit-demographics").hidden = view.read_only || !$("demographics-edit").hidden;
}

$("btn-edit-demographics").addEventListener("click", () => {
  const d = view.demographics;
  $("e-age").value = d.age;
  $("e-gender").value = d.gender;
  $("e-licence").value = d.licence_years;
  $("demographics-edit").hidden = false;
  $("btn-edit-demographics").hidden = true;
});

$("demographics-edit").addEventListener("submit", async (event) => {
  event.preventDefault();
  $("control-error").textContent = "";
  try {
    view = await api("PUT", `/api/sessions/${sessionId}/demographics`, {
      age: Number($("e-age").value), gender: $("e-gender").value, licence_years: Number($("e-licence").value),
    });
    $("demographics-edit").hidden = true;
    renderSession();
  } catch (err) {
    $("control-error").textContent = err.message;
  }
});

function renderTrials() {
  const current = view.current_step && view.current_step.trial_index;
  $("trials-table").querySelector("tbody").replaceChildren(...view.trials.map((t) => el("tr",
    { class: t.index === current ? "current" : null, "data-trial": t.index },
    el("td", { class: "num" }, `${t.index + 1}`),
    el("td", {}, el("strong", {}, t.condition), " ", el("span", { class: "muted" }, `${t.kind} · ${t.lane_width} m`),
      el("div", { class: "small muted" }, `block ${t.block + 1}${t.runs.length > 1 ? ` · ${t.runs.length} runs` : ""}`),
      ...t.runs.filter((r) => r.rows).map((r) => runLine(t, r)),
      rerunButton(t)),
    el("td", {}, el("span", { class: `badge ${t.status}` }, t.status.replaceAll("_", " "))),
    el("td", { class: "small q-cell" }, ...t.questionnaires.map((q) => el("div", { title: q.done && q.scores ? scoreText(q.name, q.scores) : "not answered yet" },
      q.done ? "✓ " : "○ ", SHORT_NAMES[q.name] || q.name,
      q.done && q.scores ? el("span", { class: "muted" }, ` ${scoreText(q.name, q.scores)}`) : null))),
  )));
}

/** One recorded run: its plot, its 3D replay, whether it counts, and the rig's health. */
function runLine(trial, run) {
  const recorded = !["starting", "running"].includes(run.status);
  const health = run.health;
  const several = trial.runs.filter((r) => r.rows).length > 1;
  const due = dueTrial();
  const choosable = recorded && !run.counts && several && !view.read_only && !(due && due.id === trial.id);
  return el("div", { class: "small run-line", "data-run": run.id },
    el("a", { href: `/api/runs/${run.id}/trajectory.svg`, target: "_blank", rel: "noopener", "data-plot": run.id },
      `plot of run ${run.number}`),
    recorded && root.dataset.viewerEnabled === "true" ? [" · ", el("a", { href: "#", "data-replay": run.id, onclick: (event) => openReplay(event, trial, run) }, "3D replay")] : null,
    run.end_state && run.end_state !== "finished" ? el("span", { class: "muted" }, ` (${run.end_state.replaceAll("_", " ")})`) : null,
    run.counts && several ? el("span", { class: "badge ok", "data-counts": run.id, title: "this run's data are in the statistics and the export's trials" }, "counts") : null,
    !run.counts && several && recorded ? el("span", { class: "muted", title: "kept in the export (runs.csv), out of the statistics" }, " not counted") : null,
    choosable ? el("button", { type: "button", class: "quiet", "data-count-run": run.id, onclick: () => countRun(trial, run) }, "count this run") : null,
    run.rerun_reason ? el("div", { class: "muted" }, `re-run: ${run.rerun_reason}`) : null,
    health ? el("div", { class: `level-${health.level}`, "data-health": run.id, title: healthTitle(health) },
      healthLine(health)) : null);
}

/** The worst problem in words (the list holds the worst first), the rest counted; the
 * tooltip has every problem and counter. */
function healthLine(health) {
  if (health.level === "ok" || !health.problems.length) return "rig ok during this run";
  const more = health.problems.length - 1;
  return `rig: ${health.problems[0].text}${more ? ` (+${more} more)` : ""}`;
}

function healthTitle(health) {
  const problems = (health.problems || []).map((p) => `${p.level}: ${p.text}`);
  const counters = Object.entries(health.counters || {}).map(([name, value]) => `${name} = ${Number.isInteger(value) ? value : fmt(value, 3)}`);
  return [...problems, ...(problems.length ? [""] : []), ...counters].join("\n");
}

/** Drive a drive already driven again (with a reason): between drives, in a break, or after. */
function rerunButton(trial) {
  const due = dueTrial();
  const step = view.current_step;
  const between = view.state === "done" || (view.state === "active" && step && ["trial", "break"].includes(step.kind));
  if (view.read_only || !between || !["completed", "ended_early"].includes(trial.status) || (due && due.id === trial.id)) return null;
  return el("button", { type: "button", class: "quiet", "data-rerun": trial.id, onclick: () => {
    const reason = prompt(`Why is drive ${trial.index + 1} driven again? (kept with the run and in the audit log)`);
    if (reason && reason.trim()) act(`/api/trials/${trial.id}/rerun`, { reason: reason.trim() });
  } }, "drive again");
}

async function countRun(trial, run) {
  const reason = prompt(`Why should run ${run.number} of drive ${trial.index + 1} count? (the audit log keeps it)`);
  if (reason && reason.trim()) await act(`/api/trials/${trial.id}/counted-run`, { run_id: run.id, reason: reason.trim() });
}

async function openReplay(event, trial, run) {
  event.preventDefault();
  // the window opens at the click (no popup blocker), and goes to the replay once it runs
  const target = window.open("about:blank", "_blank");
  $("control-error").textContent = "";
  try {
    const replay = await api("POST", `/api/runs/${run.id}/replay`);
    const url = viewUrl(replay.port);
    if (target) target.location.href = url; else location.href = url;
  } catch (err) {
    if (target) target.close();
    $("control-error").textContent = err.message;
  }
}

function scoreText(name, scores) {
  if (name === "nasa_tlx") return fmt(scores.weighted_tlx ?? scores.raw_tlx, 0);
  if (name === "nausea") return fmt(scores.level, 0);
  if (name === "van_der_laan") return `U ${fmt(scores.usefulness, 1)} · S ${fmt(scores.satisfying, 1)}`;
  return "";
}

function renderControls() {
  const due = dueTrial();
  const running = runningTrial();
  const rigBusy = live && live.active_run_id !== null && live.active_run_id !== undefined;
  // the server refuses a start while the e-stop is latched (409); the button says why first
  const blocked = live && live.start_blocked;
  $("btn-start").disabled = !due || rigBusy || Boolean(blocked);
  $("btn-start").title = blocked || "";
  $("start-blocked").textContent = due && !rigBusy && blocked ? blocked : "";
  // between the rig's end of a drive and the session's next reload the drive is "ending",
  // not one to start again
  const lastRun = due && due.runs.length ? due.runs[due.runs.length - 1] : null;
  const ending = lastRun && ["starting", "running"].includes(lastRun.status);
  $("btn-start").disabled = $("btn-start").disabled || Boolean(ending);
  $("btn-start").textContent = running ? `${running.label} driving…`
    : ending ? `${due.label} ending…`
      : lastRun ? `Start ${due.label} again` : due ? `Start ${due.label}` : "Start";
  $("btn-stop").disabled = !running;
  $("btn-abort").disabled = !running;
}

async function act(url, body) {
  $("control-error").textContent = "";
  try {
    const result = await api("POST", url, body);
    if (result && result.current_step !== undefined) { view = result; renderSession(); } else { await loadSession(); }
  } catch (err) {
    $("control-error").textContent = err.message;
  }
}

$("btn-start").addEventListener("click", () => { const t = dueTrial(); if (t) act(`/api/trials/${t.id}/start`, {}); });
$("btn-stop").addEventListener("click", () => { const t = runningTrial(); if (t) act(`/api/trials/${t.id}/stop`); });
$("btn-abort").addEventListener("click", () => { const t = runningTrial(); if (t) act(`/api/trials/${t.id}/abort`); });
$("btn-estop").addEventListener("click", () => act("/api/rig/estop"));
$("btn-reset").addEventListener("click", () => act("/api/rig/reset"));
$("btn-end-break").addEventListener("click", () => act(`/api/sessions/${sessionId}/break/end`, { early: false }));
$("btn-end-break-early").addEventListener("click", () => {
  if (confirm("End the break before its time is up?")) act(`/api/sessions/${sessionId}/break/end`, { early: true });
});
$("btn-confirm-stop").addEventListener("click", () => act(`/api/sessions/${sessionId}/stop-rule/confirm`));
$("btn-override-stop").addEventListener("click", () => {
  const reason = $("override-reason").value.trim();
  if (!reason) { $("control-error").textContent = "Say why the session goes on despite the stop rule."; return; }
  act(`/api/sessions/${sessionId}/stop-rule/override`, { reason });
});
$("btn-resume").addEventListener("click", () => {
  const reason = $("resume-reason").value.trim();
  if (!reason) { $("control-error").textContent = "Say why the session is resumed."; return; }
  act(`/api/sessions/${sessionId}/resume`, { reason });
});
$("btn-stop-session").addEventListener("click", () => {
  if (!confirm("Stop this session for good? Remaining drives are cancelled.")) return;
  act(`/api/sessions/${sessionId}/stop`, { reason: $("stop-reason").value, detail: $("stop-detail").value });
});

// ---------------------------------------------------------------- tablet pairing

let pairedShown = null;
async function loadTabletStatus() {
  const status = await api("GET", `/api/sessions/${sessionId}/tablet`);
  const badge = $("tablet-state");
  badge.textContent = status.paired ? `paired ${new Date(status.paired_at).toLocaleTimeString()}` : status.code_pending ? "code shown, waiting" : "not paired";
  badge.className = `badge ${status.paired ? "ok" : status.code_pending ? "warn" : ""}`;
  // once the tablet used the code, the code is spent: take it off the screen
  if (status.paired && !status.code_pending && pairedShown !== status.paired_at && $("pair-code")) {
    $("pair-block").replaceChildren(el("p", { class: "muted" }, "The tablet is paired and shows the participant's questionnaires."));
  }
  pairedShown = status.paired_at;
  $("btn-unpair").hidden = !status.paired;
  $("btn-pair").textContent = status.paired || status.code_pending ? "Show a new pairing code" : "Show a pairing code";
}

$("btn-unpair").addEventListener("click", async () => {
  try {
    await api("POST", `/api/sessions/${sessionId}/tablet/unpair`);
    $("pair-block").replaceChildren(el("p", { class: "muted" }, "Unpaired: the tablet shows its code screen again."));
    pairedShown = null;
    loadTabletStatus();
  } catch (err) {
    $("pair-block").replaceChildren(el("p", { class: "form-error" }, err.message));
  }
});

$("btn-pair").addEventListener("click", async () => {
  try {
    const pairing = await api("POST", `/api/sessions/${sessionId}/tablet-code`);
    // the console may run on the server itself: the link needs an address the tablet reaches
    const link = `${root.dataset.tabletOrigin || location.origin}/tablet#code=${pairing.code}`;
    const unreachable = root.dataset.loopbackOnly !== "true" ? null : el("div", { class: "small stale-note", id: "pair-loopback" },
      "This server listens on this computer only (127.0.0.1): a tablet elsewhere cannot reach it. Start it with --host 0.0.0.0 to pair a tablet over the lab network.");
    const expires = new Date(pairing.expires_at);
    // the QR image is drawn from a POST body: the code stays out of URLs and access logs
    const qr = el("img", { alt: "QR code of the pairing link", id: "pair-qr" });
    blobUrl(`/api/sessions/${sessionId}/tablet-code/qr.svg`, { text: link }).then((src) => { qr.src = src; }, (err) => console.warn(err));
    $("pair-block").replaceChildren(el("div", { class: "pair-block" },
      qr,
      el("div", {},
        el("div", { class: "small muted" }, "Type this code on the tablet"),
        el("div", { class: "pair-code", id: "pair-code" }, pairing.code),
        el("div", { class: "small" }, "or open ", el("a", { href: link, id: "pair-link", target: "_blank" }, link)),
        el("div", { class: "small muted" }, `valid until ${expires.toLocaleTimeString()} · one tablet, once`), unreachable)));
    loadTabletStatus();
  } catch (err) {
    $("pair-block").replaceChildren(el("p", { class: "form-error" }, err.message));
  }
});

// ---------------------------------------------------------------- live readouts

const LANE_VIEW_M = 8.0; // metres across the lane drawing
function laneSvg(laneWidth, offset, overEdge) {
  const W = 600, H = 170, scale = W / LANE_VIEW_M, cx = W / 2;
  const ns = "http://www.w3.org/2000/svg";
  const svg = $("lane-view");
  const make = (tag, attrs) => {
    const node = document.createElementNS(ns, tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
    return node;
  };
  const children = [];
  // the road (asphalt) with the lane's edge lines; +y (left) is to the left on screen
  const half = (laneWidth / 2) * scale;
  children.push(make("rect", { x: 0, y: 0, width: W, height: H, fill: "#7b8a6a" }));
  children.push(make("rect", { x: cx - half - 0.6 * scale, y: 0, width: 2 * half + 1.2 * scale, height: H, fill: "#4a525b" }));
  for (const sign of [-1, 1]) {
    children.push(make("rect", { x: cx + sign * half - 0.075 * scale, y: 0, width: 0.15 * scale, height: H, fill: "#f5f5f5" }));
  }
  children.push(make("line", { x1: cx, y1: 0, x2: cx, y2: H, stroke: "#cfd6dc", "stroke-width": 1, "stroke-dasharray": "8 10" }));
  // scale bar: 1 m
  children.push(make("rect", { x: 12, y: H - 16, width: scale, height: 4, fill: "#fff" }));
  const label = make("text", { x: 12, y: H - 22, fill: "#fff", "font-size": 12 });
  label.textContent = "1 m";
  children.push(label);
  if (offset !== null && offset !== undefined) {
    const carX = cx - offset * scale;
    const carW = VEHICLE_WIDTH * scale;
    children.push(make("rect", {
      x: carX - carW / 2, y: 40, width: carW, height: 96, rx: 14,
      fill: overEdge ? "#b3261e" : "#2f6f9f", stroke: "#fff", "stroke-width": 2, id: "lane-car",
    }));
    children.push(make("rect", { x: carX - carW / 2 + 10, y: 54, width: carW - 20, height: 26, rx: 5, fill: "#cfe1ef", opacity: 0.85 }));
  }
  svg.replaceChildren(...children);
  $("lane-caption").textContent = `Lane ${fmt(laneWidth, 1)} m wide, car ${VEHICLE_WIDTH} m wide (front track), drawn to scale, seen from behind.`;
}

function setReadout(id, text) {
  const node = $(id);
  if (node.textContent !== text) node.textContent = text;
}

function renderLive() {
  const tele = live && live.telemetry;
  const fresh = tele && live.telemetry_age_s !== null && live.telemetry_age_s < LIVE_STALE_S;
  const status = live && live.status;
  const rigState = status ? status.state : "no status";
  $("rig-state").textContent = `rig: ${rigState}`;
  $("rig-state").className = `badge ${rigState === "running" ? "running" : rigState === "error" ? "bad" : ""}`;
  const driving = live && live.active_run_id !== null && live.active_run_id !== undefined;
  const due = dueTrial() || nextTrial();
  // between drives the lane of the drive due next is drawn, without the car
  const laneWidth = tele && (fresh || driving || !due) && tele.lane_width ? tele.lane_width : due ? due.lane_width : 3.0;
  // readouts of a finished drive stay visible (marked "last data … ago") until the next one
  if (tele) {
    setReadout("ro-speed", fmt(tele.speed * 3.6, 1));
    const side = tele.lateral_offset > 0.005 ? " L" : tele.lateral_offset < -0.005 ? " R" : "";
    setReadout("ro-lateral", `${fmt(Math.abs(tele.lateral_offset), 2)}${side}`);
    setReadout("ro-tlc", tele.tlc === null ? "∞" : fmt(tele.tlc, 2));
    $("ro-tlc-box").classList.toggle("alarm", tele.tlc !== null && tele.tlc < 1.0);
    setReadout("ro-torque", fmt(tele.guidance_torque, 2));
    setReadout("ro-elapsed", fmt(tele.t, 1));
    const margin = laneWidth / 2 - VEHICLE_WIDTH / 2;
    const showCar = fresh || driving;
    laneSvg(laneWidth, showCar ? tele.lateral_offset : null, showCar && Math.abs(tele.lateral_offset) > margin);
  } else {
    laneSvg(laneWidth, null, false);
  }
  const progress = status && typeof status.progress === "number" ? status.progress : null;
  setReadout("ro-progress", progress === null ? "–" : fmt(100 * progress, 0));
  $("progress-bar").style.width = `${progress === null ? 0 : 100 * progress}%`;
  $("live-age").textContent = !tele ? "no telemetry yet" : fresh ? "live" : `last data ${fmt(live.telemetry_age_s, 0)} s ago`;
  $("live-age").className = `small ${fresh || !driving ? "muted" : "stale-note"}`;
  renderHealthMini();
  renderControls();
}

function renderHealthMini() {
  const health = (live && live.health) || {};
  const supervisor = health.supervisor && health.supervisor.alive ? health.supervisor.values : {};
  const restarts = Object.fromEntries(supervisedServices(supervisor).map((s) => [s.name, s.restarts]));
  $("health-mini").replaceChildren(...NODES.map((node) => {
    const h = health[node];
    const v = (h && h.values) || {};
    const p99 = level("latency_p99_ms", v.latency_p99_ms);
    const late = level("late_steps_window", v.late_steps_window);
    return el("div", { class: "row", style: "margin-bottom:0.3rem", "data-node": node },
      el("span", { class: `dot ${h && h.alive ? "on" : ""}` }),
      el("strong", {}, node), h && h.alive ? "online" : "offline",
      h ? el("span", { class: "muted", "data-rate": node }, rateText(node, v)) : null,
      node === "sim" && h && v.trial_state === "running" ? el("span", { class: late ? `level-${late}` : "muted" }, `late ${v.late_steps_window ?? "–"}/s`) : null,
      node === "controller" && h && v.state_rate_hz >= 1 ? el("span", { class: p99 ? `level-${p99}` : "muted" }, `p99 ${fmt(v.latency_p99_ms, 2)} ms`) : null,
      restarts[node] ? el("span", { class: "badge offline", "data-restarts": restarts[node] },
        `restarted ${restarts[node]}×`) : null);
  }));
}

let lastRunId = null;
function onLive(data) {
  live = data;
  setStoredAlerts(data.alerts || []);
  setDerivedAlerts(healthAlerts(data));
  renderLive();
  // the session moves on when a run ends (questionnaires) or an answer arrives: reload it
  if (data.active_run_id !== lastRunId) { lastRunId = data.active_run_id; loadSession().catch(() => {}); }
}

function connectLive() {
  const source = new EventSource("/api/rig/stream");
  source.onmessage = (event) => onLive(JSON.parse(event.data));
  source.onerror = () => {
    source.close();
    setTimeout(connectLive, 2000);
    api("GET", "/api/rig/live").then(onLive).catch(() => {});
  };
}

// ---------------------------------------------------------------- 3D view

/** The address of a 3D view (live or replay) on `port`, with the experimenter's token. */
function viewUrl(port) {
  let host = root.dataset.viewerHost;
  // a view bound to loopback or all interfaces is reached under the console's own host name
  if (["0.0.0.0", "127.0.0.1", "localhost", "::", "::1"].includes(host)) host = location.hostname;
  // the view's gate admits the token once and keeps it in a cookie for the view's own requests
  const token = encodeURIComponent(root.dataset.viewerToken || "");
  return `${location.protocol}//${host.includes(":") ? `[${host}]` : host}:${port}/?token=${token}`;
}

const VIEWER_PAUSED_KEY = "steerlab.viewerPaused";

function setupViewer() {
  const frame = $("viewer-frame");
  if (root.dataset.viewerEnabled !== "true") {
    frame.replaceWith(el("p", { class: "muted" }, "The 3D view is switched off (settings.viewer.enabled)."));
    $("viewer-link").hidden = true;
    return;
  }
  const url = viewUrl(root.dataset.viewerPort);
  $("viewer-link").href = url;
  // Paused (kept per browser), the frame holds a blank page: the view's software rendering
  // takes most of a CPU core, which a rig on the same PC may need (docs/rig.md).
  const paused = () => localStorage.getItem(VIEWER_PAUSED_KEY) === "true";
  const pause = $("viewer-pause");
  const show = () => {
    const off = paused();
    frame.src = off ? "about:blank" : url;
    frame.style.display = off ? "none" : "";
    $("viewer-paused").hidden = !off;
    pause.textContent = off ? "Show" : "Pause";
    pause.hidden = false;
  };
  pause.addEventListener("click", () => {
    localStorage.setItem(VIEWER_PAUSED_KEY, String(!paused()));
    show();
  });
  // a cross-origin probe: it resolves (opaquely) when the view answers, and fails when not
  fetch(url, { mode: "no-cors", cache: "no-store" }).then(show).catch(() => {
    frame.replaceWith(el("div", { class: "viewer-frame viewer-off" },
      el("p", {}, "The 3D view does not answer at ", el("code", {}, url), "."),
      el("p", { class: "small" }, "Start it with ", el("code", {}, "steerlab view"), " (steerlab run starts it with the lab).")));
  });
}

setupViewer();
laneSvg(3.0, null, false);
connectLive();
every(2000, async () => {
  try {
    await loadSession();
  } catch (err) {
    if (!view) {
      $("now-what").textContent = "Session not available";
      $("now-detail").textContent = err.message;
    }
    throw err;
  }
});
every(3000, loadTabletStatus);
