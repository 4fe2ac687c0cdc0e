// Plays back a logged run on the admin page: the robot step by step at any speed, with a
// scrubber, the presses made while each step was on screen, the credit each step received,
// any loss of the page's keyboard focus, and, as heat maps, the agent's state values and Ĥ's
// greedy move in each cell at that step.
// Everything shown comes from the server's replay of the log (app/admin/replay.py).
import { GridView } from "./grid.js";

const root = document.getElementById("replay");
const grid = new GridView(document.getElementById("grid"));
const scrubber = document.getElementById("scrubber");
const stepNumber = document.getElementById("step-number");
const counts = document.getElementById("counts");
const playButton = document.getElementById("play");
const speed = document.getElementById("speed");
const showValues = document.getElementById("show-values");
const stepPresses = document.getElementById("step-presses");
const stepCredits = document.getElementById("step-credits");
const stepFocus = document.getElementById("step-focus");
const STEP_MS = 800; // one step a period at 1×, as the study shows it

let data = null;
let timer = null;

function show(index) {
  const step = data.steps[index];
  const frame = data.frames[index];
  grid.show(step.cell, step.prev, step.action);
  if (showValues.checked && frame) grid.showValues(data.cells, frame.values, frame.greedy);
  else grid.showValues([], [], []);
  scrubber.value = String(index);
  stepNumber.textContent = String(step.step);
  root.dataset.step = String(step.step);
  const goals = data.steps.slice(0, index + 1).filter((s) => s.goal).length;
  counts.textContent = `step ${step.step} of ${data.steps.length} · water ${goals}`;
  stepPresses.replaceChildren(...data.presses.filter((p) => p.step === step.step).map((p) => {
    const item = document.createElement("li");
    item.className = p.value > 0 ? "reward" : "punish";
    item.textContent = `#${p.seq} ${p.value > 0 ? "reward" : "punish"} at ${p.t.toFixed(3)}`;
    return item;
  }));
  stepFocus.replaceChildren(...data.focus.filter((f) => f.step === step.step).map((f) => {
    const item = document.createElement("li");
    item.textContent = f.back == null
      ? `the page lost keyboard focus at ${f.lost.toFixed(3)} and never got it back`
      : `the page lost keyboard focus for ${(f.back - f.lost).toFixed(1)} s (the run paused)`;
    return item;
  }));
  stepCredits.replaceChildren(...(data.credits[step.step] || []).map(([seq, share]) => {
    const item = document.createElement("li");
    item.textContent = `press #${seq}: ${share.toFixed(3)}`;
    return item;
  }));
}

function stop() {
  clearTimeout(timer);
  timer = null;
  playButton.textContent = "Play";
}

function tick() {
  const next = Number(scrubber.value) + 1;
  if (next >= data.steps.length) { stop(); return; }
  show(next);
  timer = setTimeout(tick, STEP_MS / Number(speed.value));
}

playButton.addEventListener("click", () => {
  if (timer !== null) { stop(); return; }
  playButton.textContent = "Pause";
  timer = setTimeout(tick, STEP_MS / Number(speed.value));
});
scrubber.addEventListener("input", () => { stop(); show(Number(scrubber.value)); });
showValues.addEventListener("change", () => show(Number(scrubber.value)));

fetch(`/admin/api/runs/${root.dataset.run}/replay`, { headers: { accept: "application/json" } })
  .then((response) => response.json())
  .then((loaded) => {
    data = loaded;
    grid.setMap(data.map);
    scrubber.max = String(Math.max(0, data.steps.length - 1));
    if (data.steps.length) show(0);
    root.dataset.ready = "yes";
  });
