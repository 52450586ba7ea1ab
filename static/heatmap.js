// One sensor's zone grid drawn as seen from behind the sensor.
//
// Zone k = row * N + col in chip order; tracking/geometry.py documents that column 0 is the
// sensor's RIGHTMOST column seen from behind. So screen column c (0 = left) shows chip
// column N - 1 - c, and screen row r shows chip row r (row 0 at the top).
// Hovering or tapping a zone says in words what it read and what the tracker made of it.

import { palette } from "./theme.js";
import { zoneDetail } from "./words.js";

export const RANGE_MM = 2000;
const VALID = new Set([5, 6, 9]);
// viridis-like stops, far (dark) to near (bright)
const STOPS = [
  [0.0, [68, 1, 84]], [0.25, [59, 82, 139]], [0.5, [33, 145, 140]],
  [0.75, [94, 201, 98]], [1.0, [253, 231, 37]],
];

export function colourFor(distanceMm) {
  const t = 1 - Math.max(0, Math.min(1, distanceMm / RANGE_MM));
  for (let i = 1; i < STOPS.length; i++) {
    const [t1, c1] = STOPS[i];
    const [t0, c0] = STOPS[i - 1];
    if (t <= t1) {
      const f = (t - t0) / (t1 - t0);
      const c = c0.map((v, j) => Math.round(v + f * (c1[j] - v)));
      return `rgb(${c[0]},${c[1]},${c[2]})`;
    }
  }
  return "rgb(253,231,37)";
}

export function zoneAt(n, screenRow, screenCol) {
  return screenRow * n + (n - 1 - screenCol);
}

export function drawLegend(canvas) {
  // drawn at the displayed size so the labels stay crisp and never overlap
  const dpr = window.devicePixelRatio || 1;
  const rect = canvas.getBoundingClientRect();
  const w = Math.max(160, Math.round(rect.width * dpr));
  const h = Math.round(34 * dpr);
  canvas.width = w;
  canvas.height = h;
  const ctx = canvas.getContext("2d");
  const pad = Math.round(14 * dpr);
  const barW = w - 2 * pad;
  const barH = Math.round(12 * dpr);
  for (let x = 0; x < barW; x++) {
    ctx.fillStyle = colourFor((x / (barW - 1)) * RANGE_MM);
    ctx.fillRect(pad + x, 0, 1, barH);
  }
  ctx.fillStyle = getComputedStyle(canvas).color || "#ccc";
  ctx.font = `${Math.round(11 * dpr)}px system-ui, sans-serif`;
  ctx.textBaseline = "top";
  ctx.textAlign = "center";
  for (const mm of [0, 500, 1000, 1500, 2000]) {
    const x = pad + (mm / RANGE_MM) * (barW - 1);
    ctx.fillRect(Math.round(x), barH, 1, Math.round(4 * dpr));
    ctx.fillText(String(mm), x, barH + Math.round(5 * dpr));
  }
}

export class Heatmap {
  constructor(canvas, tooltip) {
    this.canvas = canvas;
    this.tooltip = tooltip;
    this.grid = null;
    this.filled = 0;
    canvas.addEventListener("mousemove", (e) => this.hover(e));
    canvas.addEventListener("click", (e) => this.hover(e));
    canvas.addEventListener("mouseleave", () => { this.tooltip.hidden = true; });
  }

  update(grid) {
    this.grid = grid;
    this.draw();
  }

  size() {
    const rect = this.canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    const px = Math.max(64, Math.round(rect.width * dpr));
    if (this.canvas.width !== px || this.canvas.height !== px) {
      this.canvas.width = px;
      this.canvas.height = px;
    }
    return px;
  }

  draw() {
    const px = this.size();
    const ctx = this.canvas.getContext("2d");
    ctx.clearRect(0, 0, px, px);
    const g = this.grid;
    const pal = palette();
    if (!g || !g.distance_mm) {
      ctx.fillStyle = pal["heat-empty"];
      ctx.fillRect(0, 0, px, px);
      ctx.fillStyle = pal.muted;
      ctx.textAlign = "center";
      ctx.font = `${Math.round(px / 12)}px system-ui, sans-serif`;
      ctx.fillText("no frame", px / 2, px / 2);
      this.filled = 0;
      this.canvas.dataset.filled = "0";
      return;
    }
    const n = Math.round(Math.sqrt(g.distance_mm.length));
    const cell = px / n;
    const used = new Set(g.used || []);
    let filled = 0;
    ctx.font = `${Math.round(cell / (n === 8 ? 3.4 : 4))}px system-ui, sans-serif`;
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    for (let r = 0; r < n; r++) {
      for (let c = 0; c < n; c++) {
        const k = zoneAt(n, r, c);
        const valid = VALID.has(g.target_status[k]) && g.nb_target_detected[k] > 0;
        const x = c * cell;
        const y = r * cell;
        if (valid) {
          ctx.fillStyle = colourFor(g.distance_mm[k]);
          filled++;
        } else {
          ctx.fillStyle = pal["heat-empty"];
        }
        ctx.fillRect(x + 1, y + 1, cell - 2, cell - 2);
        if (!valid) {
          ctx.strokeStyle = pal["heat-cross"];
          ctx.lineWidth = Math.max(1, cell / 30);
          ctx.beginPath();
          ctx.moveTo(x + cell * 0.3, y + cell * 0.3);
          ctx.lineTo(x + cell * 0.7, y + cell * 0.7);
          ctx.moveTo(x + cell * 0.7, y + cell * 0.3);
          ctx.lineTo(x + cell * 0.3, y + cell * 0.7);
          ctx.stroke();
        } else {
          const d = g.distance_mm[k];
          ctx.fillStyle = d < RANGE_MM * 0.45 ? "#111" : "#eee";
          ctx.fillText(String(d), x + cell / 2, y + cell / 2);
        }
        if (used.has(k)) {
          ctx.strokeStyle = pal["heat-used"];
          ctx.lineWidth = Math.max(2, cell / 12);
          ctx.strokeRect(x + ctx.lineWidth / 2 + 1, y + ctx.lineWidth / 2 + 1,
            cell - ctx.lineWidth - 2, cell - ctx.lineWidth - 2);
        }
      }
    }
    this.filled = filled;
    this.canvas.dataset.filled = String(filled);
  }

  hover(event) {
    const g = this.grid;
    if (!g || !g.distance_mm) { this.tooltip.hidden = true; return; }
    const rect = this.canvas.getBoundingClientRect();
    const n = Math.round(Math.sqrt(g.distance_mm.length));
    const c = Math.floor(((event.clientX - rect.left) / rect.width) * n);
    const r = Math.floor(((event.clientY - rect.top) / rect.height) * n);
    if (c < 0 || r < 0 || c >= n || r >= n) { this.tooltip.hidden = true; return; }
    const k = zoneAt(n, r, c);
    this.tooltip.textContent = zoneDetail(g.sensor, n, r, c, k, g);
    this.tooltip.hidden = false;
  }
}
