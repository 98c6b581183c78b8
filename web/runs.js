// The runs page: GET /api/runs every 2 s, links to each run's files, a form to POST /api/runs.
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const esc = (s) => String(s).replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
  const show = (v) => (typeof v === "number" ? (Number.isInteger(v) ? v : v.toPrecision(4)) : JSON.stringify(v));

  async function loadScenarios() {
    const r = await fetch("/api/scenarios");
    const { scenarios } = await r.json();
    $("scenario").innerHTML = scenarios.map((s) => `<option value="${esc(s.name)}">${esc(s.name)}</option>`).join("");
  }
  async function loadRuns() {
    try {
      const { runs } = await (await fetch("/api/runs")).json();
      $("runs").innerHTML = runs.map((r) => {
        const metrics = r.metrics ? Object.entries(r.metrics).map(([k, v]) => `${esc(k)}: ${esc(show(v))}`).join("\n") : "";
        const files = r.files.map((f) => {
          const url = `/api/runs/${encodeURIComponent(r.id)}/files/${encodeURIComponent(f)}`;
          return `<a href="${url}" target="_blank">${esc(f)}</a>`;
        }).join("<br>");
        const status = r.status === "running" ? `running ${Math.round(100 * r.progress)}%` : r.status;
        return `<tr data-id="${esc(r.id)}"><td>${esc(r.id)}</td><td>${esc(r.scenario)}</td>` +
          `<td>${esc(status)}${r.error ? "<br>" + esc(r.error) : ""}</td>` +
          `<td class="metrics">${metrics}</td><td>${files}</td></tr>`;
      }).join("") || `<tr><td colspan="5">no runs yet</td></tr>`;
    } catch (e) { $("message").textContent = "cannot list runs: " + e.message; }
  }
  $("start").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    let overrides;
    try { overrides = JSON.parse($("overrides").value || "{}"); }
    catch (e) { $("message").textContent = "overrides are not JSON: " + e.message; return; }
    // starting a run takes the lease token (this tab's console holds control) or the API key
    let credential = null;
    try { credential = sessionStorage.getItem("uvms-lease-token") || sessionStorage.getItem("uvms-api-key"); } catch (_) { /* none */ }
    const headers = { "Content-Type": "application/json" };
    if (credential) headers.Authorization = "Bearer " + credential;
    const r = await fetch("/api/runs", {
      method: "POST", headers, body: JSON.stringify({ scenario: $("scenario").value, overrides }),
    });
    const body = await r.json();
    const why = Array.isArray(body.detail) ? body.detail.map((d) => d.msg).join("; ") : body.detail;
    $("message").textContent = r.ok ? `started ${body.id}` : (r.status === 401 || r.status === 403)
      ? "Starting a run needs control: claim it in the console (in this tab) first, or the API key." : "refused: " + why;
    loadRuns();
  });
  loadScenarios();
  loadRuns();
  setInterval(loadRuns, 2000);
})();
