// steerlab: the list of studies and the form that creates one.
import { api, el, when } from "/static/js/api.js";

const tbody = document.querySelector("#studies-table tbody");
const form = document.getElementById("study-form");
const error = document.getElementById("study-error");

const showArchived = document.getElementById("show-archived");
async function load() {
  const all = await api("GET", "/api/studies");
  const archived = all.filter((s) => s.archived_at).length;
  showArchived.parentElement.hidden = !archived;
  showArchived.nextElementSibling.textContent = `show ${archived} archived`;
  const studies = showArchived.checked ? all : all.filter((s) => !s.archived_at);
  if (!studies.length) {
    tbody.replaceChildren(el("tr", {}, el("td", { colspan: 4, class: "muted" }, "No study yet: create one.")));
    return;
  }
  tbody.replaceChildren(...studies.map((s) => el("tr", {},
    el("td", {}, el("a", { href: `/console/studies/${s.id}` }, s.name),
      s.archived_at ? el("span", { class: "badge small" }, " archived") : null),
    el("td", {}, s.protocol_name),
    el("td", { class: "num" }, s.target_participants ? `${s.participants} / ${s.target_participants}` : s.participants),
    el("td", {}, when(s.created_at)),
  )));
}

async function loadProtocols() {
  const protocols = await api("GET", "/api/protocols");
  form.querySelector("#study-protocol").replaceChildren(...protocols.map((p) =>
    el("option", { value: p.name }, `${p.title} (${p.name}: ${p.sequences} sequences, ${p.trials_per_session} drives)`)));
}

form.addEventListener("submit", async (event) => {
  event.preventDefault();
  error.textContent = "";
  try {
    const study = await api("POST", "/api/studies", {
      name: form.querySelector("#study-name").value.trim(),
      protocol: form.querySelector("#study-protocol").value,
      description: form.querySelector("#study-description").value,
    });
    location.href = `/console/studies/${study.id}`;
  } catch (err) {
    error.textContent = err.message;
  }
});

showArchived.addEventListener("change", load);
load();
loadProtocols();
