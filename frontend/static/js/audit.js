// steerlab: the audit-log page — every entry, filtered by who, action, target and time.
import { api, el } from "/static/js/api.js";

const $ = (id) => document.getElementById(id);

function params() {
  const query = new URLSearchParams({ limit: $("a-limit").value });
  for (const [name, id] of [["actor", "a-actor"], ["action", "a-action"], ["target", "a-target"]]) {
    const value = $(id).value.trim();
    if (value) query.set(name, value);
  }
  // the inputs hold local times; the log keeps UTC
  for (const [name, id] of [["since", "a-since"], ["until", "a-until"]]) {
    if ($(id).value) query.set(name, new Date($(id).value).toISOString());
  }
  return query;
}

function detailText(detail) {
  return Object.entries(detail || {}).map(([k, v]) => `${k}=${typeof v === "object" ? JSON.stringify(v) : v}`).join(" · ");
}

async function load() {
  $("audit-error").textContent = "";
  let rows;
  try {
    rows = await api("GET", `/api/audit?${params()}`);
  } catch (err) {
    $("audit-error").textContent = err.message;
    $("audit-table").querySelector("tbody").replaceChildren();
    $("audit-count").textContent = "";
    return;
  }
  $("audit-count").textContent = `${rows.length} entr${rows.length === 1 ? "y" : "ies"}`;
  $("audit-table").querySelector("tbody").replaceChildren(...(rows.length ? rows.map((e) => el("tr", { "data-action": e.action },
    el("td", { class: "small" }, new Date(e.at).toLocaleString()),
    el("td", {}, e.actor),
    el("td", {}, el("code", {}, e.action)),
    el("td", {}, e.target),
    el("td", { class: "small muted" }, detailText(e.detail)),
  )) : [el("tr", {}, el("td", { colspan: 5, class: "muted" }, "No entry matches these filters."))]));
}

$("audit-filters").addEventListener("submit", (event) => { event.preventDefault(); load(); });
load();
