// The instructions: the trainer's keys as the participant's layout types them.
import { GridView } from "./grid.js";
import { labelKeys } from "./keys.js";

const keys = document.getElementById("keys").dataset;
labelKeys({ [keys.rewardCode]: keys.rewardLabel, [keys.punishCode]: keys.punishLabel });

// A target behaviour's picture: the map with the move wanted in each square it judges.
const picture = document.getElementById("behaviour-picture");
if (picture) {
  const { map, wanted } = JSON.parse(document.getElementById("behaviour-data").textContent);
  const grid = new GridView(picture);
  grid.setMap(map);
  picture.style.aspectRatio = grid.aspectRatio;
  grid.show(map.start, null, null);
  grid.drawBehaviour(wanted);
}
