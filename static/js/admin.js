// Admin pages: copy buttons, confirmations, the map editor, the live monitor, reports.
import { GridView } from "./grid.js";

const csrf = document.body.dataset.csrf;

// The map editor: a file's text goes into the text box; "Check and preview" draws the map as
// participants will see it, or lists what is wrong and where.
for (const editor of document.querySelectorAll("[data-map-editor]")) {
  const text = editor.querySelector("[data-map-text]");
  const result = editor.querySelector("[data-map-result]");
  editor.querySelector("[data-map-file]").addEventListener("change", async (event) => {
    const file = event.target.files[0];
    if (file) text.value = await file.text();
  });
  editor.querySelector("[data-map-preview]").addEventListener("click", async () => {
    const body = new URLSearchParams({
      map_name: editor.querySelector("[name=map_name]").value,
      map_text: text.value,
      behaviour_text: editor.querySelector("[name=behaviour_text]").value,
      behaviour_description: editor.querySelector("[name=behaviour_description]").value,
    });
    const response = await fetch("/admin/api/maps/check", { method: "POST", body, headers: { "x-csrf-token": csrf, accept: "application/json" } });
    result.replaceChildren();
    if (!response.ok) { result.textContent = `Could not check the map: ${response.status}`; return; }
    const answer = await response.json();
    if (!answer.ok) {
      const list = document.createElement("ul");
      list.className = "error map-problems";
      for (const problem of answer.problems) {
        const item = document.createElement("li");
        item.textContent = problem;
        list.appendChild(item);
      }
      result.appendChild(list);
      return;
    }
    for (const line of answer.summary) {
      const p = document.createElement("p");
      p.className = "small";
      p.textContent = line;
      result.appendChild(p);
    }
    const board = document.createElement("div");
    board.className = "map-board";
    result.appendChild(board);
    const grid = new GridView(board);
    grid.setMap(answer.map);
    board.style.aspectRatio = grid.aspectRatio;
    if (answer.behaviour) grid.drawBehaviour(answer.behaviour.wanted);
    grid.show(answer.map.start, null, null);
  });
}

for (const button of document.querySelectorAll("button.copy")) {
  button.addEventListener("click", async () => {
    const input = document.getElementById(button.dataset.target);
    input.select();
    try { await navigator.clipboard.writeText(input.value); } catch { document.execCommand("copy"); }
    button.textContent = "Copied";
    setTimeout(() => { button.textContent = "Copy"; }, 1500);
  });
}

for (const form of document.querySelectorAll("form.confirm")) {
  form.addEventListener("submit", (event) => { if (!confirm(form.dataset.confirm)) event.preventDefault(); });
}

function cell(text) { const td = document.createElement("td"); td.textContent = text ?? ""; return td; }

function fillTable(table, rows, render) {
  for (const row of [...table.querySelectorAll("tr")].slice(1)) row.remove();
  for (const item of rows) {
    const tr = document.createElement("tr");
    for (const node of render(item)) tr.appendChild(node);
    table.appendChild(tr);
  }
}

const experiment = document.getElementById("experiment");
if (experiment) {
  const slug = experiment.dataset.slug;
  async function refresh() {
    const response = await fetch(`/admin/api/experiments/${slug}/monitor`, { headers: { accept: "application/json" } });
    if (!response.ok) return;
    const data = await response.json();
    for (const c of data.conditions) {
      const row = document.querySelector(`tr[data-condition="${CSS.escape(c.name)}"]`);
      if (!row) continue;
      for (const key of ["assigned", "active", "completed", "abandoned"]) {
        row.querySelector(`.${key}`).textContent = c[key] ?? "";
      }
    }
    fillTable(document.getElementById("sessions"), data.sessions, (s) => {
      const watch = document.createElement("td");
      const link = document.createElement("a");
      link.href = `/admin/watch/${s.participant_id}`; link.textContent = "watch"; link.className = "watch";
      watch.appendChild(link);
      return [cell(s.participant_id), cell(s.phase), cell(s.step), cell(s.goals), cell(s.feedback_per_100_steps),
        cell(s.run_state), cell(s.socket), cell(s.rtt_ms == null ? "" : `${s.rtt_ms} ms`), watch];
    });
    fillTable(document.getElementById("errors"), data.errors, (e) => [cell(e.participant_id), cell(`${e.ago_s} s`), cell(e.code), cell(e.message)]);
    fillTable(document.getElementById("refusals"), data.refusals, (r) => [cell(r.when), cell(r.reason)]);
    document.getElementById("monitor-updated").textContent = `updated ${new Date().toLocaleTimeString()}`;
  }
  refresh();
  setInterval(refresh, 2000);

  const status = document.getElementById("report-status");
  document.getElementById("make-report").addEventListener("click", async () => {
    const simulated = document.getElementById("report-simulated").checked ? "?simulated=1" : "";
    const response = await fetch(`/admin/experiments/${slug}/report${simulated}`, { method: "POST", headers: { "x-csrf-token": csrf } });
    if (!response.ok) { status.textContent = `Could not start: ${response.status}`; return; }
    let job = await response.json();
    while (job.state === "queued" || job.state === "running") {
      status.textContent = `Working: ${job.stage}${job.total ? ` (${job.done} of ${job.total})` : ""}…`;
      await new Promise((resolve) => setTimeout(resolve, 500));
      job = await (await fetch(`/admin/api/jobs/${job.id}`)).json();
    }
    if (job.state === "done") {
      status.innerHTML = "";
      const link = document.createElement("a");
      link.href = job.download; link.textContent = "Download the report (zip)"; link.id = "report-download"; link.className = "button primary";
      status.appendChild(link);
    } else {
      status.textContent = `The report failed: ${job.error}`;
    }
  });
}
