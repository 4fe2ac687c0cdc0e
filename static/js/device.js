// Before consent: a device that cannot take part (a touch screen only, or a window too small
// for the maze) gets a polite page instead of the consent form, and the server records it.
const card = document.getElementById("consent");

function problem() {
  const touchOnly = !matchMedia("(any-pointer: fine)").matches && navigator.maxTouchPoints > 0;
  if (touchOnly) return "touch-only";
  if (innerWidth < Number(card.dataset.minWidth) || innerHeight < Number(card.dataset.minHeight)) return "small-window";
  return null;
}

async function refuse(reason) {
  const response = await fetch(`/p/${card.dataset.token}/device`, {
    method: "POST",
    body: new URLSearchParams({ reason, width: innerWidth, height: innerHeight }),
  });
  const { title, body } = await response.json();
  const heading = document.createElement("h1");
  heading.textContent = title;
  const text = document.createElement("p");
  text.textContent = body;
  text.id = "device-message";
  card.replaceChildren(heading, text);
  card.dataset.refused = reason;
  if (reason === "small-window") {
    // the study continues as soon as the window fits
    addEventListener("resize", () => { if (!problem()) location.reload(); });
  }
}

if (card) {
  const reason = problem();
  if (reason) refuse(reason);
}
