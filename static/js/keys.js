// The trainer's keys are physical keys (KeyboardEvent.code); each is labelled with what the
// participant's own keyboard layout types there: where the browser can tell (Chromium's
// navigator.keyboard.getLayoutMap), from the start; elsewhere (Firefox, Safari) with the US
// label the server wrote until the key is first pressed, then with what it typed.
export async function layoutLabels() {
  try {
    if (navigator.keyboard && navigator.keyboard.getLayoutMap) return await navigator.keyboard.getLayoutMap();
  } catch { /* not allowed here (e.g. in a frame): keep the US labels */ }
  return null;
}

// Writes each code's label into every element with that data-code.
export function relabel(labels) {
  for (const el of document.querySelectorAll("[data-code]")) {
    if (labels[el.dataset.code]) el.textContent = labels[el.dataset.code];
  }
}

// Relabels the keys from the layout map; returns the label of each code and the codes the
// layout map named.
export async function labelKeys(codes) {
  const layout = await layoutLabels();
  const labels = {};
  const fromLayout = [];
  for (const [code, usLabel] of Object.entries(codes)) {
    const named = layout && layout.get(code);
    labels[code] = named || usLabel;
    if (named) fromLayout.push(code);
  }
  relabel(labels);
  return { labels, fromLayout };
}

// A trainer key pressed for the first time names itself: what it typed, unshifted, is its
// label on this layout (keys = { labels, known }). Returns whether a label changed.
export function learnLabel(keys, event) {
  const code = event.code;
  if (!code || !(code in keys.labels) || keys.known.has(code)) return false;
  if (event.shiftKey || event.altKey || event.ctrlKey || event.metaKey) return false;
  const typed = event.key || "";
  if ([...typed].length !== 1) return false;  // a dead key, or a name such as "Unidentified"
  keys.known.add(code);
  const label = typed === " " ? keys.labels[code] : typed.toLowerCase();
  if (label === keys.labels[code]) return false;
  keys.labels[code] = label;
  relabel(keys.labels);
  return true;
}
