// Read-only live view of one participant's session.
import { GridView } from "./grid.js";

// The protocol's constants, as the server renders them into the page (app/live/protocol.py).
const PROTOCOL = JSON.parse(document.getElementById("protocol").textContent);
const root = document.getElementById("watch");
const grid = new GridView(document.getElementById("grid"));
const counts = document.getElementById("counts");
const phaseName = document.getElementById("phase-name");
const badge = document.getElementById("connection");
const presses = document.getElementById("presses");
const flash = document.getElementById("flash");
const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/admin/ws/watch/${root.dataset.participant}`;

function connect() {
  const socket = new WebSocket(url);
  socket.addEventListener("open", () => { badge.textContent = "watching"; badge.dataset.state = "open"; });
  socket.addEventListener("close", (event) => {
    badge.textContent = "disconnected"; badge.dataset.state = "closed";
    if (event.code !== PROTOCOL.close_codes.not_logged_in) setTimeout(connect, 2000);
  });
  socket.addEventListener("message", (event) => {
    const m = JSON.parse(event.data);
    if (m.type === "hello") {
      badge.textContent = "watching"; badge.dataset.state = "open";
      grid.setMap(m.map);
      const last = m.last_step;
      if (last) grid.show(last.cell, last.prev, last.action); else grid.show(m.position, null, null);
      phaseName.textContent = `Participant ${root.dataset.participant}: ${m.phase}`;
    } else if (m.type === "step") {
      grid.show(m.cell, m.prev, m.action);
      counts.textContent = `step ${m.step} · water ${m.goals}` + (m.steps_left != null ? ` · ${m.steps_left} left` : "");
    } else if (m.type === "press") {
      const item = document.createElement("li");
      const key = m.value > 0 ? root.dataset.rewardKey : root.dataset.punishKey;
      item.textContent = `${m.value > 0 ? "reward" : "punish"} ${key} on step ${m.step}${m.credited ? "" : " (not credited)"}`;
      item.className = m.value > 0 ? "reward" : "punish";
      presses.prepend(item);
      flash.className = `flash ${m.value > 0 ? "reward" : "punish"}`;
      requestAnimationFrame(() => requestAnimationFrame(() => { flash.className = "flash"; }));
    } else if (m.type === "ended") {
      // not live: the last step of the latest run, and whether the study was finished
      grid.setMap(m.map);
      grid.show(m.cell, m.prev, m.action);
      counts.textContent = `step ${m.step} · water ${m.goals}`;
      phaseName.textContent = `Participant ${root.dataset.participant}: ${m.message}`;
      badge.textContent = m.finished ? "finished" : "not live"; badge.dataset.state = "closed";
    } else if (m.type === "idle") {
      phaseName.textContent = `Participant ${root.dataset.participant}: ${m.message}`;
      badge.textContent = m.finished ? "finished" : "not live"; badge.dataset.state = "closed";
    }
  });
}
connect();
