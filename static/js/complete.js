// The completion page: a Prolific participant is sent back after a short countdown, with the
// code on screen and the button to go at once.
const link = document.getElementById("return");
const shown = document.getElementById("countdown");
if (link && shown) {
  let left = Number(shown.dataset.seconds);
  const tick = () => {
    shown.textContent = String(left);
    if (left <= 0) {
      location.assign(link.href);
      return;
    }
    left -= 1;
    setTimeout(tick, 1000);
  };
  tick();
}
