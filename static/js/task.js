// The task page: control period, practice and training, over one reconnecting socket.
import { participantTime } from "./clock.js";
import { Connection } from "./connection.js";
import { GridView } from "./grid.js";

const root = document.getElementById("task");
const token = root.dataset.token;
const pit = root.dataset.pit === "yes";
const grid = new GridView(document.getElementById("grid"));
const overlay = document.getElementById("overlay");
const overlayTitle = document.getElementById("overlay-title");
const overlayText = document.getElementById("overlay-text");
const startButton = document.getElementById("start");
const phaseName = document.getElementById("phase-name");
const counts = document.getElementById("counts");
const connectionBadge = document.getElementById("connection");
const flash = document.getElementById("flash");
const controlHelp = document.getElementById("control-help");

const PHASES = {
  control: {
    name: "Driving practice",
    title: "Driving practice",
    text: "Use the arrow keys to drive Kermitbot to the water. Do it twice to learn the maze.",
  },
  practice: {
    name: "Practice training",
    title: "Practice training",
    text: (hello) => `Now Kermitbot moves by itself on a small practice map, one step every ${seconds(hello.step_ms)}. Press / to reward and z to punish. This practice does not count.`,
  },
  training: {
    name: "Training",
    title: "Training",
    text: "Teach Kermitbot to find the water as fast as possible" + (pit ? ", and to avoid the black pit that takes it back to the start." : ".") + " Press / to reward and z to punish.",
  },
};

// "0.8 seconds", from the step period the server drives the run at
const seconds = (ms) => `${Number((ms / 1000).toFixed(2))} second${ms === 1000 ? "" : "s"}`;

const state = {
  phase: null, started: false, step: -1, seq: 0, goalsNeeded: null, ended: false, lastMove: 0, start: null, restart: null,
  creditWindowS: 0, clockGuardS: 0, stopped: new Set(), saving: false,
};

// The server finishes a step's credit window only once the page has said that every press
// before the window's end has been sent: after each drawn step, once its window has passed,
// the page reports its clock (docs/protocol.md, Timing). A report vouches for clockGuardS
// before it is sent, the time the browser may take to hand a key press to the page.
function reportClock(phase) {
  if (phase !== state.phase || state.stopped.has(phase)) return;
  connection.send({ type: "clock", t: participantTime() - state.clockGuardS, phase });
}

// After a move into the water (or the pit) the robot stays there, then is drawn at the start
// before its next move, as in the original study (the server says when: start_drawn_after_ms).
function drawStartLater(message) {
  clearTimeout(state.restart);
  state.restart = null;
  if (message.start_drawn_after_ms == null || state.start == null) return;
  state.restart = setTimeout(() => {
    state.restart = null;
    grid.show(state.start, null, null);
  }, message.start_drawn_after_ms);
}

function showOverlay(title, text, withStart) {
  overlayTitle.textContent = title;
  overlayText.textContent = text;
  startButton.hidden = !withStart;
  overlay.hidden = false;
  if (withStart) startButton.focus();
}

function showCounts(goals, stepsLeft) {
  if (state.phase === "control") counts.textContent = `Water reached: ${goals} of ${state.goalsNeeded}`;
  else counts.textContent = `Water reached: ${goals}` + (stepsLeft != null ? ` · Steps left: ${stepsLeft}` : "");
}

function drawStep(message) {
  // Draw in the next animation frame and report that frame's time as when it was shown.
  requestAnimationFrame((frameTime) => {
    if (state.saving) {  // the server saved what it waited for: the run goes on
      state.saving = false;
      overlay.hidden = true;
    }
    grid.show(message.cell, message.prev, message.action);
    drawStartLater(message);
    state.step = message.step;
    showCounts(message.goals, message.steps_left);
    if (message.phase !== "control") {
      const shown = participantTime(frameTime);
      connection.sendReliably(`shown:${message.phase}:${message.step}`, {
        type: "shown", step: message.step, t: shown, phase: message.phase,
      });
      const wait = (shown + state.creditWindowS + state.clockGuardS - participantTime()) * 1000;
      setTimeout(() => reportClock(message.phase), Math.max(0, wait));
    }
  });
}

function onHello(message) {
  state.phase = message.phase;
  state.goalsNeeded = message.goals_needed;
  state.ended = false;
  state.seq = Math.max(state.seq, message.next_seq || 0);
  state.creditWindowS = (message.credit_window_ms || 0) / 1000;
  state.clockGuardS = (message.clock_guard_ms || 0) / 1000;
  grid.setMap(message.map);
  state.start = message.map.start;
  clearTimeout(state.restart);
  const last = message.last_step;
  if (last && (last.goal || last.pit)) {  // back at the start by now
    grid.show(message.position, null, null);
    state.step = last.step;
  } else if (last) {
    grid.show(last.cell, last.prev, last.action);
    state.step = last.step;
  } else {
    grid.show(message.position, null, null);
    state.step = -1;
  }
  const phase = PHASES[message.phase];
  phaseName.textContent = phase.name;
  controlHelp.hidden = message.phase !== "control";
  for (const key of document.querySelectorAll("[data-feedback-key]")) key.hidden = message.phase === "control";
  showCounts(message.goals, message.steps_left);
  if (message.started) {
    overlay.hidden = true;
    connection.send({ type: "ready" });
  } else {
    showOverlay(phase.title, typeof phase.text === "function" ? phase.text(message) : phase.text, true);
  }
  connection.resendOutbox();
  if (message.phase !== "control" && state.step >= 0) reportClock(message.phase);
}

// The run's last step has had its time: take no more presses for it, show its end, and say
// when (the run ends for credit then). The answer stays in the outbox until the run_end.
function onStop(message) {
  const phase = message.phase;
  showOverlay("Well done!", phase === "training" ? "Training is over. One moment…" : "Get ready for the next part…", false);
  if (state.stopped.has(phase)) return;  // answered: the outbox resends it after a reconnection
  state.stopped.add(phase);
  const stoppedAt = participantTime();
  const key = `stopped:${phase}`;
  const answer = (t) => connection.sendReliably(key, { type: "stopped", t, phase });
  // a hidden page draws no frames: it stopped when it was told to
  if (document.hidden) answer(stoppedAt);
  else requestAnimationFrame((frameTime) => answer(Math.max(stoppedAt, participantTime(frameTime))));
}

function onRunEnd(message) {
  state.ended = true;
  if (message.url) {
    showOverlay("Well done!", "Training is over. One moment…", false);
    connection.stop();
    setTimeout(() => location.assign(message.url), 1200);
  } else {
    showOverlay("Well done!", "Get ready for the next part…", false);
  }
}

function onMessage(message) {
  measureRtt(message);
  switch (message.type) {
    case "hello": onHello(message); break;
    case "step": drawStep(message); break;
    case "stop": onStop(message); break;
    case "run_end": onRunEnd(message); break;
    case "redirect": connection.stop(); location.assign(message.url); break;
    case "error":
      if (message.code === "saving") {
        state.saving = true;
        showOverlay("Saving…", "One moment: Kermitbot waits until your training so far is saved.", false);
      }
      if (message.code === "abandoned" || message.code === "replaced") {
        showOverlay("Session ended", message.code === "replaced" ? "This study is open in another tab or window." : "This session has ended.", false);
      }
      break;
    default: break;
  }
}

function onState(s) {
  connectionBadge.dataset.state = s;
  connectionBadge.textContent = { open: "connected", connecting: "connecting…", closed: "reconnecting…", done: "done" }[s] || s;
  if (s === "closed" && !state.ended) showOverlay("Connection lost", "Reconnecting… Kermitbot waits for you.", false);
}

const connection = new Connection(`/ws/${token}`, { onMessage, onState });

startButton.addEventListener("click", () => {
  overlay.hidden = true;
  state.started = true;
  connection.send({ type: "ready" });
  startButton.blur();
});

function showFlash(kind) {
  flash.className = `flash ${kind}`;
  requestAnimationFrame(() => requestAnimationFrame(() => { flash.className = "flash"; }));
}

const ARROWS = { ArrowUp: "up", ArrowDown: "down", ArrowLeft: "left", ArrowRight: "right" };

document.addEventListener("keydown", (event) => {
  const t = participantTime(event.timeStamp || performance.now());
  if (state.phase === "control" && ARROWS[event.key]) {
    event.preventDefault();
    if (!overlay.hidden || performance.now() - state.lastMove < 120) return;
    state.lastMove = performance.now();
    connection.send({ type: "move", action: ARROWS[event.key] });
    return;
  }
  let value = 0;
  if (event.key === "/") value = 1;
  else if (event.key === "z" || event.key === "Z") value = -1;
  if (!value) return;
  event.preventDefault(); // "/" opens quick find in Firefox
  if (state.phase === "control" || !overlay.hidden || state.step < 0 || state.stopped.has(state.phase)) return;
  state.seq += 1;
  const seq = state.seq;
  connection.sendReliably(`feedback:${seq}`, {
    type: "feedback", seq, value, key: event.key, t, step: state.step, repeat: event.repeat, phase: state.phase,
  });
  if (!event.repeat) showFlash(value > 0 ? "reward" : "punish");
});

document.addEventListener("visibilitychange", () => {
  connection.send({ type: "visibility", hidden: document.hidden, t: participantTime() });
});

let lastRtt = null;
setInterval(() => {
  const ping = { type: "ping", id: Date.now(), t: participantTime() };
  if (lastRtt !== null) ping.rtt_ms = lastRtt;
  connection.send(ping);
}, 5000);
const measureRtt = (message) => {
  if (message.type === "pong") lastRtt = Math.round((participantTime() - message.t) * 1000);
};
