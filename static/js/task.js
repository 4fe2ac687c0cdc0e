// The task page: control period, practice and training, over one reconnecting socket.
import { participantTime } from "./clock.js";
import { Connection } from "./connection.js";
import { GridView } from "./grid.js";
import { labelKeys, learnLabel } from "./keys.js";

const root = document.getElementById("task");
const token = root.dataset.token;
const pit = root.dataset.pit === "yes";
const grid = new GridView(document.getElementById("grid"));
const board = document.getElementById("board");
const overlay = document.getElementById("overlay");
const overlayTitle = document.getElementById("overlay-title");
const overlayText = document.getElementById("overlay-text");
const startButton = document.getElementById("start");
const phaseName = document.getElementById("phase-name");
const counts = document.getElementById("counts");
const connectionBadge = document.getElementById("connection");
const flash = document.getElementById("flash");
const controlHelp = document.getElementById("control-help");
const keyHint = document.getElementById("key-hint");

// The page's words, in the experiment's language; fill("… {name} …", { name }) fills them in.
const TEXTS = JSON.parse(document.getElementById("texts").textContent);
const fill = (text, values) => text.replace(/\{(\w+)\}/g, (whole, name) => (name in values ? String(values[name]) : whole));

// The experiment's two physical keys, labelled as the participant's layout types them (the
// browser's layout map, else what each key typed when first pressed), and where each is.
const KEYS = {
  reward: root.dataset.rewardCode, punish: root.dataset.punishCode,
  labels: { [root.dataset.rewardCode]: root.dataset.rewardLabel, [root.dataset.punishCode]: root.dataset.punishLabel },
  places: { [root.dataset.rewardCode]: root.dataset.rewardPlace, [root.dataset.punishCode]: root.dataset.punishPlace },
  known: new Set(),  // codes whose label the layout map or a first press gave
};
labelKeys(KEYS.labels).then(({ labels, fromLayout }) => {
  Object.assign(KEYS.labels, labels);
  for (const code of fromLayout) KEYS.known.add(code);
});
const pressKeys = () => fill(TEXTS.keys, { reward: KEYS.labels[KEYS.reward], punish: KEYS.labels[KEYS.punish] });

// "0.8 seconds", from the step period the server drives the run at
const seconds = (ms) => (ms === 1000 ? TEXTS.one_second : fill(TEXTS.seconds, { n: Number((ms / 1000).toFixed(2)).toLocaleString(document.documentElement.lang) }));

const PHASES = {
  control: { name: TEXTS.control_name, text: () => TEXTS.control_text },
  practice: {
    name: TEXTS.practice_name,
    text: (hello) => fill(TEXTS.practice_text, { seconds: seconds(hello.step_ms), keys: pressKeys() }),
  },
  training: {
    name: TEXTS.training_name,
    text: () => (TEXTS.behaviour
      ? fill(TEXTS.training_text_behaviour, { behaviour: TEXTS.behaviour, keys: pressKeys() })
      : fill(pit ? TEXTS.training_text_pit : TEXTS.training_text, { keys: pressKeys() })),
  },
};

const state = {
  phase: null, started: false, step: -1, seq: 0, goalsNeeded: null, ended: false, lastMove: 0, start: null, restart: null,
  creditWindowS: 0, clockGuardS: 0, stopped: new Set(), saving: false,
  reported: -1,  // the last step of this phase reported shown
  held: new Map(),  // outbox key → { message, timer }: "shown" reports waiting to be sent
  unfocused: false,  // the page lost keyboard focus (and said so)
  focusPaused: false,  // the overlay shown is the one for a lost focus
};

// The server finishes a step's credit window only once the page has said that every press
// before the window's end has been sent (docs/protocol.md, Timing). A clock vouches for
// clockGuardS before it is sent, the time the browser may take to hand a key press to the page.
const vouchedClock = () => participantTime() - state.clockGuardS;

function reportClock(phase) {
  connection.whenResent(() => (phase !== state.phase || state.stopped.has(phase)
    ? null
    : { type: "clock", t: vouchedClock(), phase }));
}

// A step's "shown" report waits until the step's credit window has passed and then carries
// the clock, so that one message a step says both; a report still held is sent at once
// before anything that needs it (hiding the page, stopping, a new connection).
function sendHeld(key) {
  const held = state.held.get(key);
  if (held === undefined) return;
  clearTimeout(held.timer);
  state.held.delete(key);
  connection.sendReliably(key, { ...held.message, clock: vouchedClock() });
}

function sendAllHeld() {
  for (const key of [...state.held.keys()]) sendHeld(key);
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
  if (state.phase === "control") counts.textContent = fill(TEXTS.goals_of, { goals, needed: state.goalsNeeded });
  else counts.textContent = fill(TEXTS.goals, { goals }) + (stepsLeft != null ? ` · ${fill(TEXTS.steps_left, { left: stepsLeft })}` : "");
}

function drawStep(message) {
  // Draw in the next animation frame and report that frame's time as when it was shown.
  requestAnimationFrame((frameTime) => {
    // a step of a phase that has since ended would be drawn on the next phase's map
    if (message.phase !== state.phase) return;
    if (state.saving) {  // the server saved what it waited for: the run goes on
      state.saving = false;
      overlay.hidden = true;
    }
    grid.show(message.cell, message.prev, message.action);
    drawStartLater(message);
    state.step = message.step;
    showCounts(message.goals, message.steps_left);
    reportShown(message.phase, message.step, frameTime);
  });
}

// Each step is reported once, with the time of the frame that first drew it: normally its
// step message's, but a step can reach the page only as a hello's last_step (one sent while
// the connection was down, or taken and committed by a server that died before sending it),
// and a step never reported would have no time on screen to be credited for.
function reportShown(phase, step, frameTime) {
  if (phase === "control" || step <= state.reported) return;
  state.reported = step;
  const shown = participantTime(frameTime);
  const key = `shown:${phase}:${step}`;
  const wait = (shown + state.creditWindowS + state.clockGuardS - participantTime()) * 1000;
  const timer = setTimeout(() => sendHeld(key), Math.max(0, wait));
  state.held.set(key, { message: { type: "shown", step, t: shown, phase }, timer });
}

// The progress bar the server drew for the stage the page was opened in, moved on to the
// live phase the server says the participant is in now.
function showJourney(phase) {
  const parts = [...document.querySelectorAll("#journey li")];
  const here = parts.findIndex((li) => li.dataset.stage === phase);
  if (here < 0) return;
  parts.forEach((li, i) => { li.className = i < here ? "done" : i === here ? "current" : ""; });
  const left = document.getElementById("journey-left");
  left.textContent = left.dataset.format
    .replace("{part}", here + 1).replace("{parts}", parts.length).replace("{left}", parts[here].dataset.left);
}

function onHello(message) {
  showJourney(message.phase);
  if (message.phase !== state.phase) state.reported = -1;
  state.phase = message.phase;
  state.goalsNeeded = message.goals_needed;
  state.ended = false;
  state.seq = Math.max(state.seq, message.next_seq || 0);
  state.creditWindowS = (message.credit_window_ms || 0) / 1000;
  state.clockGuardS = (message.clock_guard_ms || 0) / 1000;
  grid.setMap(message.map);
  // the board takes the map's shape (the practice map is wider than it is high)
  board.style.aspectRatio = grid.aspectRatio;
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
  if (last) {
    requestAnimationFrame((frameTime) => {
      if (state.phase === message.phase) reportShown(message.phase, last.step, frameTime);
    });
  }
  const phase = PHASES[message.phase];
  phaseName.textContent = phase.name;
  controlHelp.hidden = message.phase !== "control";
  for (const key of document.querySelectorAll("[data-press-key]")) key.hidden = message.phase === "control";
  showCounts(message.goals, message.steps_left);
  if (message.started) {
    overlay.hidden = true;
    connection.send({ type: "ready" });
  } else {
    showOverlay(phase.name, phase.text(message), true);
  }
  state.focusPaused = false;
  if (state.unfocused && message.phase !== "control") {
    // a server that restarted does not know: the run waits for the keyboard again
    connection.send({ type: "focus", focused: false, t: participantTime(), phase: message.phase });
    if (message.started) {
      state.focusPaused = true;
      showOverlay(TEXTS.paused, TEXTS.paused_text, false);
    }
  }
  connection.resendOutbox();
  sendAllHeld();
  if (message.phase !== "control" && state.step >= 0) reportClock(message.phase);
}

// The run's last step has had its time: take no more presses for it, show its end, and say
// when (the run ends for credit then). The answer stays in the outbox until the run_end.
function onStop(message) {
  const phase = message.phase;
  showOverlay(TEXTS.well_done, phase === "training" ? TEXTS.training_over : TEXTS.next_part, false);
  if (state.stopped.has(phase)) return;  // answered: the outbox resends it after a reconnection
  sendAllHeld();  // the last step's time on screen, before the run's end
  state.stopped.add(phase);
  reportDisplay(phase);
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
    showOverlay(TEXTS.well_done, TEXTS.training_over, false);
    connection.stop();
    setTimeout(() => location.assign(message.url), 1200);
  } else {
    showOverlay(TEXTS.well_done, TEXTS.next_part, false);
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
        showOverlay(TEXTS.saving, TEXTS.saving_text, false);
      }
      if (message.code === "abandoned" || message.code === "replaced") {
        showOverlay(TEXTS.session_ended, message.code === "replaced" ? TEXTS.replaced : TEXTS.abandoned, false);
      }
      break;
    default: break;
  }
}

function onState(s) {
  connectionBadge.dataset.state = s;
  connectionBadge.textContent = TEXTS[`state_${s}`] || s;
  if (s === "closed" && !state.ended) showOverlay(TEXTS.connection_lost, TEXTS.reconnecting, false);
}

const connection = new Connection(`/ws/${token}`, { onMessage, onState });

startButton.addEventListener("click", () => {
  overlay.hidden = true;
  state.started = true;
  connection.send({ type: "ready" });
  startButton.blur();
});

// A press is acknowledged in its key's colour, around the board, around the robot and on
// the key's legend, for PRESS_SHOWN_MS (long enough to be seen) before fading out.
const PRESS_SHOWN_MS = 250;
let pressShown = null;

function showPress(kind) {
  clearTimeout(pressShown);
  flash.className = `flash ${kind}`;
  grid.acknowledge(kind);
  for (const key of document.querySelectorAll("[data-press-key]")) {
    key.classList.toggle("pressed", key.classList.contains(kind));
  }
  pressShown = setTimeout(() => {
    flash.className = "flash";
    grid.acknowledge(null);
    for (const key of document.querySelectorAll("[data-press-key]")) key.classList.remove("pressed");
  }, PRESS_SHOWN_MS);
}

// +1 for the reward key, -1 for the punish key, by physical key; a browser that gives no
// code (some virtual keyboards) is matched by the US label instead.
function feedbackValue(event) {
  const code = event.code && event.code !== "Unidentified" ? event.code : null;
  if (code) return code === KEYS.reward ? 1 : code === KEYS.punish ? -1 : 0;
  const typed = (event.key || "").toLowerCase();
  if (typed === root.dataset.rewardLabel) return 1;
  if (typed === root.dataset.punishLabel) return -1;
  return 0;
}

const ARROWS = { ArrowUp: "up", ArrowDown: "down", ArrowLeft: "left", ArrowRight: "right" };
// keys that type nothing themselves: pressed on the way to another key
const MODIFIERS = new Set(["Shift", "Control", "Alt", "AltGraph", "Meta", "OS", "CapsLock", "NumLock", "Fn", "FnLock", "Hyper", "Super"]);
// The browser's own shortcuts stay the participant's: anything with Ctrl, Alt or Meta, and
// the function keys (F5 reloads, and the study resumes).
const browserShortcut = (event) => event.ctrlKey || event.altKey || event.metaKey || /^F\d{1,2}$/.test(event.key);
const taking = () => state.phase !== null && state.phase !== "control" && overlay.hidden
  && state.step >= 0 && !state.stopped.has(state.phase);

let hintShown = null;
function hint(text) {
  clearTimeout(hintShown);
  keyHint.textContent = text;
  keyHint.hidden = false;
  hintShown = setTimeout(() => { keyHint.hidden = true; }, 4000);
}

// A key that is neither trainer key: said so, never credited, and recorded. A layout that
// types one of the keys' labels elsewhere (a German keyboard's "/" is Shift+7) is told where
// the key is.
function answerOtherKey(event, t) {
  const typed = (event.key || "").toLowerCase();
  const misplaced = [KEYS.reward, KEYS.punish].find((code) => KEYS.labels[code] === typed && KEYS.places[code]);
  if (misplaced) {
    const text = misplaced === KEYS.reward ? TEXTS.reward_elsewhere : TEXTS.punish_elsewhere;
    hint(fill(text, { typed: event.key, place: KEYS.places[misplaced] }));
  } else {
    hint(fill(TEXTS.other_key, { keys: pressKeys() }));
  }
  if (!event.repeat) {
    connection.send({ type: "other_key", key: (event.key || "").slice(0, 16), code: event.code || null, t, phase: state.phase });
  }
}

document.addEventListener("keydown", (event) => {
  const t = participantTime(event.timeStamp || performance.now());
  if (state.phase === "control" && ARROWS[event.key]) {
    event.preventDefault();
    if (!overlay.hidden || performance.now() - state.lastMove < 120) return;
    state.lastMove = performance.now();
    connection.send({ type: "move", action: ARROWS[event.key] });
    return;
  }
  const value = feedbackValue(event);
  // While the task runs no key does what the browser would do with it ("/" and "'" open
  // Quick Find in Firefox and take the keyboard from the page), short of its shortcuts.
  if (overlay.hidden && !browserShortcut(event)) event.preventDefault();
  if (!value) {
    if (taking() && !browserShortcut(event) && !MODIFIERS.has(event.key)) answerOtherKey(event, t);
    return;
  }
  event.preventDefault();
  if (learnLabel(KEYS, event)) keyHint.hidden = true;  // what the hint said may have been wrong
  if (!taking()) return;
  state.seq += 1;
  const seq = state.seq;
  connection.sendReliably(`press:${seq}`, {
    type: "press", seq, value, key: event.key, code: event.code || null, t, step: state.step, repeat: event.repeat, phase: state.phase,
  });
  if (!event.repeat) showPress(value > 0 ? "reward" : "punish");
});

// Without keyboard focus (a find bar, another window in front, a click outside the page)
// presses go elsewhere: practice and training pause, as for a hidden page, and the page says
// how to go on; the server records the loss and the return.
function onFocusChange(focused) {
  if (state.phase === null || state.phase === "control") return;
  if (focused === !state.unfocused) return;
  state.unfocused = !focused;
  connection.send({ type: "focus", focused, t: participantTime(), phase: state.phase });
  if (!focused && overlay.hidden && !state.ended) {
    state.focusPaused = true;
    showOverlay(TEXTS.paused, TEXTS.paused_text, false);
  } else if (focused && state.focusPaused) {
    state.focusPaused = false;
    overlay.hidden = true;
  }
}
addEventListener("blur", () => onFocusChange(false));
addEventListener("focus", () => onFocusChange(true));
// a click on the paused page gives it the keyboard back (some engines focus only the element)
overlay.addEventListener("click", () => { if (state.focusPaused) window.focus(); });

// The participant's display, measured while a run is on screen: the median interval between
// animation frames (its refresh period), sent with the browser's and screen's sizes when the
// run stops.
const frameIntervals = [];
let lastFrame = null;
function measureFrame(frameTime) {
  if (state.phase !== "control" && overlay.hidden && !document.hidden) {
    if (lastFrame !== null && frameTime - lastFrame < 1000) frameIntervals.push(frameTime - lastFrame);
    lastFrame = frameTime;
  } else {
    lastFrame = null;
  }
  requestAnimationFrame(measureFrame);
}
requestAnimationFrame(measureFrame);

function reportDisplay(phase) {
  const intervals = frameIntervals.splice(0).sort((a, b) => a - b);
  if (!intervals.length) return;
  connection.send({
    type: "display", phase, frames: intervals.length,
    frame_period_ms: Math.round(intervals[Math.floor(intervals.length / 2)] * 1000) / 1000,
    user_agent: navigator.userAgent.slice(0, 512), device_pixel_ratio: window.devicePixelRatio || 1,
    window_width: innerWidth, window_height: innerHeight, screen_width: screen.width, screen_height: screen.height,
  });
}

document.addEventListener("visibilitychange", () => {
  if (document.hidden) sendAllHeld();  // a hidden page may be closed or frozen next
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
