// The trainer's keys are physical keys (KeyboardEvent.code); each is labelled with what the
// participant's own keyboard layout types there, where the browser can tell (Chromium's
// navigator.keyboard.getLayoutMap); otherwise with the US label the server wrote.
export async function layoutLabels() {
  try {
    if (navigator.keyboard && navigator.keyboard.getLayoutMap) return await navigator.keyboard.getLayoutMap();
  } catch { /* not allowed here (e.g. in a frame): keep the US labels */ }
  return null;
}

// Relabels every element with a data-code attribute; returns the label of each code.
export async function labelKeys(codes) {
  const layout = await layoutLabels();
  const labels = {};
  for (const [code, usLabel] of Object.entries(codes)) labels[code] = (layout && layout.get(code)) || usLabel;
  for (const el of document.querySelectorAll("[data-code]")) {
    if (labels[el.dataset.code]) el.textContent = labels[el.dataset.code];
  }
  return labels;
}
