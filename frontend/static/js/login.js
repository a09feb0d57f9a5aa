// steerlab: the experimenter's login form.
import { api } from "/static/js/api.js";

const form = document.getElementById("login-form");
const error = document.getElementById("login-error");

/** The page to go to after login: only a path on this server (the server checks it too). */
export function safeNext(target) {
  const fallback = "/console";
  if (!target || target.length > 2000) return fallback;
  let decoded;
  try { decoded = decodeURIComponent(target); } catch { return fallback; }
  for (const text of [target, decoded]) {
    // browsers drop tab and newline inside URLs: "/\t/evil.example" would be "//evil.example"
    if (/[\u0000-\u001f\u007f\\]/.test(text)) return fallback;
    if (!text.startsWith("/") || text.startsWith("//")) return fallback;
  }
  const url = new URL(target, location.origin);
  return url.origin === location.origin ? url.pathname + url.search + url.hash : fallback;
}

form.addEventListener("submit", async (event) => {
  event.preventDefault();
  error.textContent = "";
  try {
    const result = await api("POST", "/api/auth/login", {
      username: form.username.value.trim(),
      password: form.password.value,
    }, { loginRedirect: false });
    const next = safeNext(form.dataset.next);
    if (result.password_problem) {
      // an older password still works, but breaks today's rules: say so before going on
      const note = document.createElement("p");
      note.id = "password-note";
      note.textContent = `You are logged in, but your password breaks today's rules (${result.password_problem}). Please change it soon.`;
      const go = document.createElement("a");
      go.href = next;
      go.id = "login-continue";
      go.textContent = "Continue";
      form.replaceChildren(note, go);
      return;
    }
    location.href = next;
  } catch (err) {
    if (err.status === 401) error.textContent = "Wrong username or password.";
    else if (err.status === 429) error.textContent = "Too many attempts or the server is busy: please wait a moment and try again.";
    else error.textContent = err.message;
    form.password.select();
  }
});
