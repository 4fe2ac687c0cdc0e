// The instructions: the trainer's keys as the participant's layout types them.
import { labelKeys } from "./keys.js";

const keys = document.getElementById("keys").dataset;
labelKeys({ [keys.rewardCode]: keys.rewardLabel, [keys.punishCode]: keys.punishLabel });
