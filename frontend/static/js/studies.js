// steerlab: the list of studies, and the form that creates one — showing the protocol's
// design first, and checking an uploaded protocol with its problems at their lines.
import { api, el, when } from "/static/js/api.js";

const tbody = document.querySelector("#studies-table tbody");
const form = document.getElementById("study-form");
const error = document.getElementById("study-error");
const $ = (id) => document.getElementById(id);
const CUSTOM = "__custom__";
let checkedText = null; // the custom YAML that passed the check

async function load() {
  const studies = await api("GET", "/api/studies");
  if (!studies.length) {
    tbody.replaceChildren(el("tr", {}, el("td", { colspan: 4, class: "muted" }, "No study yet: create one.")));
    return;
  }
  // running studies first, archived (read-only) ones after them
  const ordered = [...studies.filter((s) => !s.archived_at), ...studies.filter((s) => s.archived_at)];
  tbody.replaceChildren(...ordered.map((s) => el("tr", { class: s.archived_at ? "archived" : null },
    el("td", {}, el("a", { href: `/console/studies/${s.id}` }, s.name),
      s.archived_at ? el("span", { class: "badge", title: "archived: read-only" }, "read-only") : null),
    el("td", {}, s.protocol_name),
    el("td", { class: "num" }, s.target_participants ? `${s.participants} / ${s.target_participants}` : s.participants),
    el("td", {}, when(s.created_at)),
  )));
}

function designView(d) {
  const rows = d.first_sequence.map((t) => el("tr", {},
    el("td", { class: "num" }, t.drive), el("td", {}, t.block), el("td", {}, t.condition), el("td", {}, t.kind),
    el("td", { class: "num" }, `${t.lane_width} m`), el("td", {}, t.questionnaires.join(", "))));
  return [
    el("h3", {}, d.title || d.name),
    el("p", {}, `${d.conditions.map((c) => `${c.name} (${c.law})`).join(", ")} · roads ${Object.entries(d.lane_widths).map(([k, v]) => `${k} ${v} m`).join(", ")} · ` +
      `${d.sequences} counterbalanced sequences · ${d.trials_per_session} drives per participant` +
      (d.target_participants ? ` · ${d.target_participants} participants planned` : "")),
    el("p", {}, `Breaks: ${d.breaks.after_each_block && d.breaks.duration_s > 0 ? `${d.breaks.duration_s / 60} min after each block` : "none"} · ` +
      `stop rules: ${d.stop_rules.length ? d.stop_rules.join(", ") : "none"} · road ${d.trial.road} at ${d.trial.speed_kmh} km/h`),
    el("p", { class: "muted" }, "The first sequence:"),
    el("div", { class: "table-wrap" }, el("table", { id: "design-table" },
      el("thead", {}, el("tr", {}, el("th", {}, "Drive"), el("th", {}, "Block"), el("th", {}, "Condition"), el("th", {}, "Kind"), el("th", {}, "Road"), el("th", {}, "Then"))),
      el("tbody", {}, ...rows))),
  ];
}

async function showDesign() {
  const name = $("study-protocol").value;
  $("custom-protocol").hidden = name !== CUSTOM;
  $("protocol-problems").replaceChildren();
  if (name === CUSTOM) {
    $("protocol-design").replaceChildren(el("p", { class: "muted" }, "Check the protocol to see its design."));
    return;
  }
  try {
    $("protocol-design").replaceChildren(...designView(await api("GET", `/api/protocols/${name}/design`)));
  } catch (err) {
    $("protocol-design").replaceChildren(el("p", { class: "form-error" }, err.message));
  }
}

async function checkCustom() {
  const text = $("protocol-yaml").value;
  checkedText = null;
  $("protocol-problems").replaceChildren();
  if (!text.trim()) { $("protocol-problems").append(el("li", {}, "Choose a file or paste the protocol first.")); return false; }
  const result = await api("POST", "/api/protocols/check", { protocol_yaml: text });
  if (!result.valid) {
    $("protocol-design").replaceChildren();
    $("protocol-problems").replaceChildren(...result.problems.map((p) => el("li", { "data-line": p.line ?? "" },
      el("strong", {}, p.line ? `line ${p.line}` : "the file"), p.field ? ` · ${p.field}` : "", `: ${p.message}`)));
    return false;
  }
  checkedText = text;
  $("protocol-design").replaceChildren(...designView(result.design));
  return true;
}

async function loadProtocols() {
  const protocols = await api("GET", "/api/protocols");
  $("study-protocol").replaceChildren(...protocols.map((p) =>
    el("option", { value: p.name }, `${p.title} (${p.name}: ${p.sequences} sequences, ${p.trials_per_session} drives)`)),
  el("option", { value: CUSTOM }, "A protocol of your own (YAML file)…"));
  await showDesign();
}

$("study-protocol").addEventListener("change", showDesign);
$("protocol-file").addEventListener("change", async (event) => {
  const file = event.currentTarget.files[0];
  if (!file) return;
  $("protocol-yaml").value = await file.text();
  checkCustom().catch((err) => { $("protocol-problems").replaceChildren(el("li", {}, err.message)); });
});
$("protocol-yaml").addEventListener("input", () => { checkedText = null; });
$("btn-check-protocol").addEventListener("click", () => {
  checkCustom().catch((err) => { $("protocol-problems").replaceChildren(el("li", {}, err.message)); });
});

form.addEventListener("submit", async (event) => {
  event.preventDefault();
  error.textContent = "";
  const custom = $("study-protocol").value === CUSTOM;
  try {
    if (custom && checkedText !== $("protocol-yaml").value && !(await checkCustom())) {
      error.textContent = "The protocol has problems (listed above): fix them first.";
      return;
    }
    const body = { name: $("study-name").value.trim(), description: $("study-description").value };
    if (custom) body.protocol_yaml = $("protocol-yaml").value; else body.protocol = $("study-protocol").value;
    const study = await api("POST", "/api/studies", body);
    location.href = `/console/studies/${study.id}`;
  } catch (err) {
    error.textContent = err.message;
  }
});

load();
loadProtocols();
