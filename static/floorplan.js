// Top-down floor plan to scale: the 1 m frame (open side toward +y, drawn at the top),
// both sensors with their 60 degree fields of view, the target with its uncertainty circle
// and a fading trail, and x/y axes with ticks in mm. World: mm, origin at sensor "left",
// +x toward "right", +y into the frame. Colours come from the theme (static/theme.js).

import { palette } from "./theme.js";

const MARGIN_MM = 160;
const AXIS_LEFT_PX = 54;   // room for the y labels (CSS pixels)
const AXIS_BOTTOM_PX = 30; // room for the x labels
const TICK_MM = 100;
const LABEL_MM = 200;
const BEYOND_OPEN_SIDE_MM = 400; // people walk in through the open side: show some of it
const FOV_DEG = 60;

export class FloorPlan {
  constructor(canvas) {
    this.canvas = canvas;
    this.rig = null;
    this.position = null;
    this.trail = [];
    this.markerPx = null;
    // Layers drawn above the floor and the sensors, below the trail and the target:
    // objects with draw(ctx, view); view = { w, h, scale, toPx, dpr } (canvas pixels).
    this.overlays = [];
    this.axes = true;
  }

  // Canvas CSS pixels <-> world millimetres (for pointer input and tests).
  toWorld(cssX, cssY) {
    const { scale, dpr, h, ox, oy, b } = this.layout();
    return [b.x0 + (cssX * dpr - ox) / scale, b.y0 + (h - oy - cssY * dpr) / scale];
  }

  toCss(x, y) {
    const { toPx, dpr } = this.layout();
    const [px, py] = toPx(x, y);
    return [px / dpr, py / dpr];
  }

  setRig(rig) {
    this.rig = rig;
    this.draw();
  }

  update(position, trail) {
    this.position = position;
    this.trail = trail || [];
    this.draw();
  }

  bounds() {
    const f = this.rig.frame;
    return { x0: f.x0_mm - MARGIN_MM, y0: f.y0_mm - MARGIN_MM,
      x1: f.x0_mm + f.side_mm + MARGIN_MM, y1: f.y0_mm + f.side_mm + BEYOND_OPEN_SIDE_MM };
  }

  layout() {
    const rect = this.canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(100, Math.round(rect.width * dpr));
    const h = Math.max(100, Math.round(rect.height * dpr));
    if (this.canvas.width !== w || this.canvas.height !== h) {
      this.canvas.width = w;
      this.canvas.height = h;
    }
    const b = this.bounds();
    const padL = (this.axes ? AXIS_LEFT_PX : 0) * dpr;
    const padB = (this.axes ? AXIS_BOTTOM_PX : 0) * dpr;
    const scale = Math.min((w - padL) / (b.x1 - b.x0), (h - padB) / (b.y1 - b.y0));
    const ox = padL + (w - padL - scale * (b.x1 - b.x0)) / 2;
    const oy = padB + (h - padB - scale * (b.y1 - b.y0)) / 2;
    // screen y grows downward; world +y is drawn upward
    const toPx = (x, y) => [ox + (x - b.x0) * scale, h - oy - (y - b.y0) * scale];
    return { w, h, scale, toPx, dpr, ox, oy, b };
  }

  drawAxes(ctx, { h, scale, toPx, dpr, b }) {
    const c = palette();
    const [left, bottom] = toPx(b.x0, b.y0);
    const [right, top] = toPx(b.x1, b.y1);
    ctx.strokeStyle = c.axis;
    ctx.fillStyle = c.muted;
    ctx.lineWidth = 1 * dpr;
    ctx.font = `${Math.round(11 * dpr)}px system-ui, sans-serif`;
    ctx.beginPath();
    ctx.moveTo(left, top); ctx.lineTo(left, bottom); ctx.lineTo(right, bottom);
    ctx.stroke();
    const first = (v) => Math.ceil(v / TICK_MM) * TICK_MM;
    ctx.textAlign = "center";
    ctx.textBaseline = "top";
    const labelled = { x: [], y: [] };
    for (let x = first(b.x0); x <= b.x1; x += TICK_MM) {
      const [px] = toPx(x, b.y0);
      const major = x % LABEL_MM === 0;
      ctx.beginPath(); ctx.moveTo(px, bottom); ctx.lineTo(px, bottom + (major ? 6 : 3) * dpr);
      ctx.stroke();
      if (major && (x >= 0 || scale * LABEL_MM > 40 * dpr)) {
        ctx.fillText(String(x), px, bottom + 8 * dpr);
        labelled.x.push(x);
      }
    }
    ctx.textAlign = "right";
    ctx.textBaseline = "middle";
    for (let y = first(b.y0); y <= b.y1; y += TICK_MM) {
      const [, py] = toPx(b.x0, y);
      const major = y % LABEL_MM === 0;
      ctx.beginPath(); ctx.moveTo(left, py); ctx.lineTo(left - (major ? 6 : 3) * dpr, py);
      ctx.stroke();
      if (major) {
        ctx.fillText(String(y), left - 8 * dpr, py);
        labelled.y.push(y);
      }
    }
    this.canvas.dataset.ticksX = labelled.x.join(","); // the labelled ticks, mm (for tests)
    this.canvas.dataset.ticksY = labelled.y.join(",");
    ctx.textAlign = "right";
    ctx.textBaseline = "alphabetic";
    ctx.fillText("x mm", right, Math.min(h - 2 * dpr, bottom + 26 * dpr));
    ctx.save();
    ctx.translate(left - 42 * dpr, top + 4 * dpr);
    ctx.rotate(-Math.PI / 2);
    ctx.textAlign = "right";
    ctx.fillText("y mm", 0, 0);
    ctx.restore();
  }

  draw() {
    const ctx = this.canvas.getContext("2d");
    if (!this.rig) return;
    const view = this.layout();
    const { w, h, scale, toPx, dpr } = view;
    const c = palette();
    ctx.clearRect(0, 0, w, h);
    if (this.axes) this.drawAxes(ctx, view);
    const f = this.rig.frame;
    // floor inside the frame
    const [fx0, fy1] = toPx(f.x0_mm, f.y0_mm + f.side_mm);
    ctx.fillStyle = c["plan-floor"];
    ctx.fillRect(fx0, fy1, f.side_mm * scale, f.side_mm * scale);
    // grid every 100 mm
    ctx.strokeStyle = c["plan-grid"];
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (let d = 100; d < f.side_mm; d += 100) {
      const [ax, ay] = toPx(f.x0_mm + d, f.y0_mm);
      const [, by] = toPx(f.x0_mm + d, f.y0_mm + f.side_mm);
      ctx.moveTo(ax, ay); ctx.lineTo(ax, by);
      const [cx, cy] = toPx(f.x0_mm, f.y0_mm + d);
      const [dx] = toPx(f.x0_mm + f.side_mm, f.y0_mm + d);
      ctx.moveTo(cx, cy); ctx.lineTo(dx, cy);
    }
    ctx.stroke();
    // three boards: back (y0), left and right; the +y side is open
    const corners = [[f.x0_mm, f.y0_mm + f.side_mm], [f.x0_mm, f.y0_mm],
      [f.x0_mm + f.side_mm, f.y0_mm], [f.x0_mm + f.side_mm, f.y0_mm + f.side_mm]];
    ctx.strokeStyle = c["plan-board"];
    ctx.lineWidth = Math.max(3, 19 * scale);
    ctx.beginPath();
    corners.forEach(([x, y], i) => {
      const [px, py] = toPx(x, y);
      if (i === 0) ctx.moveTo(px, py); else ctx.lineTo(px, py);
    });
    ctx.stroke();
    ctx.setLineDash([6 * dpr, 6 * dpr]);
    ctx.strokeStyle = c["plan-open"];
    ctx.lineWidth = 1.5 * dpr;
    ctx.beginPath();
    ctx.moveTo(...toPx(corners[0][0], corners[0][1]));
    ctx.lineTo(...toPx(corners[3][0], corners[3][1]));
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.fillStyle = c.muted;
    ctx.font = `${Math.round(12 * dpr)}px system-ui, sans-serif`;
    ctx.textAlign = "center";
    const [mx, my] = toPx(f.x0_mm + f.side_mm / 2, f.y0_mm + f.side_mm);
    ctx.fillText("open side", mx, my - 6 * dpr);
    const [sx, sy] = toPx(f.x0_mm + f.side_mm / 2, f.y0_mm);
    ctx.fillText("1 m", sx, sy + 16 * dpr);
    // sensors and fields of view
    for (const s of this.rig.sensors) {
      const [px, py] = toPx(s.x_mm, s.y_mm);
      const r = 1300 * scale;
      const a0 = -(s.yaw_deg + FOV_DEG / 2) * Math.PI / 180;
      const a1 = -(s.yaw_deg - FOV_DEG / 2) * Math.PI / 180;
      ctx.fillStyle = c["plan-fov"];
      ctx.strokeStyle = c["plan-fov-line"];
      ctx.lineWidth = 1 * dpr;
      ctx.beginPath();
      ctx.moveTo(px, py);
      ctx.arc(px, py, r, a0, a1);
      ctx.closePath();
      ctx.fill();
      ctx.stroke();
      ctx.fillStyle = c["plan-sensor"];
      ctx.fillRect(px - 6 * dpr, py - 6 * dpr, 12 * dpr, 12 * dpr);
      ctx.fillStyle = c.fg;
      ctx.fillText(s.id, px, py + 20 * dpr);
    }
    ctx.save();
    ctx.beginPath();
    ctx.rect(view.ox, 0, w - view.ox, h - view.oy); // overlays stay inside the axes
    ctx.clip();
    for (const overlay of this.overlays) overlay.draw(ctx, { w, h, scale, toPx, dpr });
    // trail, oldest faintest
    const n = this.trail.length;
    for (let i = 1; i < n; i++) {
      const [ax, ay] = toPx(this.trail[i - 1][0], this.trail[i - 1][1]);
      const [bx, by] = toPx(this.trail[i][0], this.trail[i][1]);
      ctx.globalAlpha = (0.6 * i) / n;
      ctx.strokeStyle = c["plan-trail"];
      ctx.lineWidth = 2 * dpr;
      ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
    }
    ctx.globalAlpha = 1;
    // target: cylinder to scale plus the 1-sigma circle
    const p = this.position;
    this.markerPx = null;
    if (p && p.valid && p.x_mm !== null) {
      const [tx, ty] = toPx(p.x_mm, p.y_mm);
      if (p.sigma_mm) {
        ctx.strokeStyle = c["plan-target"];
        ctx.setLineDash([4 * dpr, 4 * dpr]);
        ctx.lineWidth = 1.5 * dpr;
        ctx.beginPath();
        ctx.arc(tx, ty, Math.max(3, p.sigma_mm * scale), 0, 2 * Math.PI);
        ctx.stroke();
        ctx.setLineDash([]);
      }
      const r = Math.max(4 * dpr, (this.rig.target_radius_mm || 50) * scale);
      const x0 = view.ox;
      const y1 = h - view.oy;
      const inside = tx >= x0 && ty >= 0 && tx <= w && ty <= y1;
      ctx.fillStyle = p.degraded ? c.warn : c["plan-target"];
      ctx.strokeStyle = ctx.fillStyle;
      ctx.beginPath();
      if (inside) {
        ctx.arc(tx, ty, r, 0, 2 * Math.PI);
        ctx.fill();
      } else { // beyond the drawn area: a hollow marker on the edge, toward the target
        const cx = Math.min(Math.max(tx, x0 + r + 2), w - r - 2);
        const cy = Math.min(Math.max(ty, r + 2), y1 - r - 2);
        ctx.lineWidth = 2 * dpr;
        ctx.arc(cx, cy, r, 0, 2 * Math.PI);
        ctx.stroke();
      }
      this.markerPx = [tx / dpr, ty / dpr];
      this.canvas.dataset.markerX = String(Math.round(p.x_mm));
      this.canvas.dataset.markerY = String(Math.round(p.y_mm));
    } else {
      delete this.canvas.dataset.markerX;
      delete this.canvas.dataset.markerY;
    }
    ctx.restore();
  }
}
