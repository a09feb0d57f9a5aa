// steerlab: the Plan page — start, follow, cancel and read a power analysis of the study.
import { api, el } from "/static/js/api.js";

const root = document.getElementById("plan-root");
const studyId = root.dataset.studyId;
const $ = (id) => document.getElementById(id);
const STAGES = { pool: "simulating the pool of participants", cohorts: "testing the simulated studies", done: "done" };
let current = null;
let timer = null;

function checked(id) {
  return [...$(id).querySelectorAll("input:checked")].map((box) => box.value);
}

function showError(text) {
  $("plan-error").textContent = text || "";
}

function pivot(rows) {
  // One row per measure, width and comparison; N80 / N90 per test.
  const methods = [...new Set(rows.map((r) => r.method))];
  const keyed = new Map();
  for (const r of rows) {
    const key = `${r.measure}|${r.lane_width}|${r.comparison}`;
    if (!keyed.has(key)) keyed.set(key, { measure: r.measure, width: r.lane_width, comparison: r.comparison });
    keyed.get(key)[r.method] = `${r.n_80 ?? "–"} / ${r.n_90 ?? "–"}`;
  }
  return el("table", { class: "stats-table", id: "plan-sample-size" },
    el("thead", {}, el("tr", {}, el("th", {}, "Measure"), el("th", {}, "Road"), el("th", {}, "Comparison"),
      ...methods.map((m) => el("th", {}, `${m}: N80 / N90`)))),
    el("tbody", {}, ...[...keyed.values()].map((r) => el("tr", {},
      el("td", {}, r.measure), el("td", {}, `${r.width} m`), el("td", {}, r.comparison),
      ...methods.map((m) => el("td", {}, r[m] ?? "–"))))));
}

function render(job) {
  current = job;
  const running = job.state === "running";
  $("plan-job").hidden = !running && job.state !== "failed" && job.state !== "cancelled";
  $("plan-start").disabled = running;
  $("plan-cancel").hidden = !running;
  const fraction = (job.progress && job.progress.fraction) || 0;
  $("plan-bar").style.width = `${Math.round(100 * (job.state === "done" ? 1 : fraction))}%`;
  $("plan-state").textContent = {
    running: `Running… ${Math.round(100 * fraction)} %`, done: "Done", failed: "Failed", cancelled: "Cancelled",
  }[job.state];
  $("plan-stage").textContent = job.state === "failed" ? job.error : (STAGES[job.progress?.stage] || "");
  if (job.state === "done") {
    showError("");  // a refusal while it ran no longer applies
    showResult(job.id);
  }
  else $("plan-result").hidden = true;
}

async function showResult(jobId) {
  const job = await api("GET", `/api/power/${jobId}`);
  const files = `/api/power/${jobId}/files`;
  $("plan-table").replaceChildren(pivot(job.sample_size || []));
  $("plan-figure").src = `${files}/figures/power_curves.svg`;
  $("plan-downloads").replaceChildren(
    ...[["power_report.md", "report (Markdown)"], ["power.csv", "power table (CSV)"],
      ["sample_size.csv", "sample sizes (CSV)"], ["effect_sizes.csv", "effect sizes (CSV)"],
      ["figures/power_curves.pdf", "figure (PDF)"], ["figures/power_curves.png", "figure (PNG)"]]
      .filter(([name]) => job.files.includes(name))
      .map(([name, label]) => el("a", { class: "button secondary", href: `${files}/${name}`, download: "" }, label)));
  $("plan-result").hidden = false;
}

async function poll() {
  clearTimeout(timer);
  if (!current || current.state !== "running") return;
  try {
    render(await api("GET", `/api/power/${current.id}`));
  } catch (error) {
    showError(error.message);
  }
  if (current.state === "running") timer = setTimeout(poll, 1000);
}

$("plan-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  showError("");
  try {
    const job = await api("POST", `/api/studies/${studyId}/power`, {
      participants: $("p-n").value.trim(),
      cohorts: Number($("p-cohorts").value),
      alpha: Number($("p-alpha").value),
      effect_factor: Number($("p-effect").value),
      seed: Number($("p-seed").value),
      methods: checked("p-methods"),
      measures: checked("p-measures"),
      per_sequence: $("p-pool").value ? Number($("p-pool").value) : null,
      window: [Number($("p-wstart").value), Number($("p-wend").value)],
    });
    render(job);
    timer = setTimeout(poll, 500);
  } catch (error) {
    showError(error.message);
  }
});

$("plan-cancel").addEventListener("click", async () => {
  if (!current) return;
  try {
    render(await api("DELETE", `/api/power/${current.id}`));
  } catch (error) {
    showError(error.message);
  }
});

// A reload finds the newest analysis of the study again, running or done.
(async () => {
  try {
    const jobs = await api("GET", `/api/studies/${studyId}/power`);
    if (jobs.length) {
      render(jobs[0]);
      if (jobs[0].state === "running") timer = setTimeout(poll, 500);
    }
  } catch (error) {
    showError(error.message);
  }
})();
