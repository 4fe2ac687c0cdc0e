// Draws the maze as SVG: cells, walls, the water, the black pit, wheel tracks from the
// previously occupied cell, and Kermitbot with eyes pointing the way it last moved.
const NS = "http://www.w3.org/2000/svg";
const CELL = 100;
const LOOK = { up: [0, -1], down: [0, 1], left: [-1, 0], right: [1, 0] };

function el(name, attrs, parent) {
  const node = document.createElementNS(NS, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (parent) parent.appendChild(node);
  return node;
}

export class GridView {
  constructor(container) { this.container = container; }

  setMap(map) {
    this.map = map;
    this.container.replaceChildren();
    // the drawing's own proportions (a 6-unit margin around the border), for its container
    this.aspectRatio = `${map.width * CELL + 12} / ${map.height * CELL + 12}`;
    const svg = el("svg", { viewBox: `-6 -6 ${map.width * CELL + 12} ${map.height * CELL + 12}`, role: "img",
      "aria-label": this.container.dataset.label || "the maze" });
    const open = new Set(map.open.map(([x, y]) => `${x},${y}`));
    for (let y = 0; y < map.height; y++) {
      for (let x = 0; x < map.width; x++) {
        el("rect", { x: x * CELL, y: y * CELL, width: CELL, height: CELL,
          fill: open.has(`${x},${y}`) ? "#f4f1e8" : "#5b5b5b", stroke: "#d8d2c2", "stroke-width": 1 }, svg);
      }
    }
    const [gx, gy] = map.goal;
    el("path", { d: `M${gx * CELL + 50} ${gy * CELL + 14} C${gx * CELL + 50} ${gy * CELL + 14} ${gx * CELL + 24} ${gy * CELL + 50} ${gx * CELL + 24} ${gy * CELL + 64} a26 26 0 0 0 52 0 C${gx * CELL + 76} ${gy * CELL + 50} ${gx * CELL + 50} ${gy * CELL + 14} ${gx * CELL + 50} ${gy * CELL + 14}z`,
      fill: "#2b8fd8", stroke: "#135d94", "stroke-width": 4, class: "water" }, svg);
    if (map.pit) {
      const [px, py] = map.pit;
      el("circle", { cx: px * CELL + 50, cy: py * CELL + 50, r: 36, fill: "#111", class: "pit" }, svg);
    }
    this.tracks = el("g", { class: "tracks" }, svg);
    for (const [[ax, ay], [bx, by]] of map.walls) {
      if (ax === bx) { // wall below (ax, min y)
        const y = Math.max(ay, by) * CELL;
        el("line", { x1: ax * CELL, y1: y, x2: (ax + 1) * CELL, y2: y, stroke: "#222", "stroke-width": 8, "stroke-linecap": "round" }, svg);
      } else {
        const x = Math.max(ax, bx) * CELL;
        el("line", { x1: x, y1: ay * CELL, x2: x, y2: (ay + 1) * CELL, stroke: "#222", "stroke-width": 8, "stroke-linecap": "round" }, svg);
      }
    }
    el("rect", { x: 0, y: 0, width: map.width * CELL, height: map.height * CELL, fill: "none", stroke: "#222", "stroke-width": 10 }, svg);
    this.robot = this.drawRobot(svg);
    this.container.appendChild(svg);
    this.svg = svg;
  }

  drawRobot(svg) {
    const g = el("g", { class: "robot", id: "robot" }, svg);
    this.halo = el("rect", { x: 3, y: 3, width: 94, height: 94, rx: 24, class: "halo", id: "halo" }, g);
    el("rect", { x: 8, y: 30, width: 10, height: 40, rx: 3, fill: "#555" }, g);
    el("rect", { x: 82, y: 30, width: 10, height: 40, rx: 3, fill: "#555" }, g);
    el("rect", { x: 16, y: 18, width: 68, height: 64, rx: 16, fill: "#3bb54a", stroke: "#1f6e29", "stroke-width": 4 }, g);
    el("circle", { cx: 38, cy: 44, r: 11, fill: "#fff" }, g);
    el("circle", { cx: 62, cy: 44, r: 11, fill: "#fff" }, g);
    this.pupils = [el("circle", { cx: 38, cy: 44, r: 5, fill: "#111" }, g), el("circle", { cx: 62, cy: 44, r: 5, fill: "#111" }, g)];
    return g;
  }

  // Arrows of a target behaviour: the move wanted in each cell it judges ([x, y, action]).
  drawBehaviour(wanted) {
    const layer = el("g", { class: "behaviour" }, this.svg);
    for (const [x, y, action] of wanted) {
      const [dx, dy] = LOOK[action];
      const cx = x * CELL + 50, cy = y * CELL + 50;
      el("line", { x1: cx - dx * 26, y1: cy - dy * 26, x2: cx + dx * 26, y2: cy + dy * 26,
        stroke: "#c06000", "stroke-width": 7, "stroke-linecap": "round" }, layer);
      el("path", { d: `M${cx + dx * 34} ${cy + dy * 34} L${cx + dx * 16 - dy * 14} ${cy + dy * 16 - dx * 14} L${cx + dx * 16 + dy * 14} ${cy + dy * 16 + dx * 14}z`,
        fill: "#c06000" }, layer);
    }
  }

  // A heat map of state values (green high, red low, scaled to the largest magnitude) with
  // an arrow for the greedy move in each cell; empty lists clear it.
  showValues(cells, values, greedy) {
    if (!this.heat) {
      this.heat = el("g", { class: "heat" }, null);
      this.svg.insertBefore(this.heat, this.tracks);
    }
    this.heat.replaceChildren();
    const scale = Math.max(1e-9, ...values.map((v) => Math.abs(v)));
    cells.forEach(([x, y], i) => {
      const v = values[i];
      const strength = Math.min(1, Math.abs(v) / scale);
      const colour = v >= 0 ? `rgba(40, 160, 60, ${0.55 * strength})` : `rgba(200, 50, 40, ${0.55 * strength})`;
      el("rect", { x: x * CELL, y: y * CELL, width: CELL, height: CELL, fill: colour,
        class: "value", "data-cell": `${x},${y}`, "data-value": String(v), "data-greedy": greedy[i] }, this.heat);
      const [dx, dy] = LOOK[greedy[i]];
      const cx = x * CELL + 50, cy = y * CELL + 50;
      el("path", { d: `M${cx + dx * 40} ${cy + dy * 40} L${cx + dx * 28 - dy * 8} ${cy + dy * 28 - dx * 8} L${cx + dx * 28 + dy * 8} ${cy + dy * 28 + dx * 8}z`,
        fill: "#333", opacity: 0.7 }, this.heat);
    });
  }

  // Rings the robot in the colour of a press ("reward" or "punish"), or clears the ring.
  acknowledge(kind) {
    if (this.halo) this.halo.setAttribute("class", kind ? `halo ${kind}` : "halo");
  }

  show(cell, prev, action) {
    const [x, y] = cell;
    this.robot.setAttribute("transform", `translate(${x * CELL} ${y * CELL})`);
    this.robot.dataset.cell = `${x},${y}`;
    const [dx, dy] = LOOK[action] || [0, 0];
    this.pupils[0].setAttribute("cx", 38 + dx * 5); this.pupils[0].setAttribute("cy", 44 + dy * 5);
    this.pupils[1].setAttribute("cx", 62 + dx * 5); this.pupils[1].setAttribute("cy", 44 + dy * 5);
    this.tracks.replaceChildren();
    if (prev && (prev[0] !== x || prev[1] !== y)) {
      const [px, py] = prev;
      const horizontal = py === y;
      for (const off of [-14, 14]) {
        el("line", {
          x1: px * CELL + 50 + (horizontal ? 0 : off), y1: py * CELL + 50 + (horizontal ? off : 0),
          x2: x * CELL + 50 + (horizontal ? 0 : off), y2: y * CELL + 50 + (horizontal ? off : 0),
          stroke: "#8a7f6a", "stroke-width": 6, "stroke-dasharray": "10 8" }, this.tracks);
      }
    }
  }
}
