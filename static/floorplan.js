// Top-down floor plan to scale: the 1 m frame (open side toward +y, drawn at the top),
// both sensors with their 60 degree fields of view, the target with its uncertainty circle
// and a fading trail. World: mm, origin at sensor "left", +x toward "right", +y into the frame.

const MARGIN_MM = 160;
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
    const scale = Math.min(w / (b.x1 - b.x0), h / (b.y1 - b.y0));
    const ox = (w - scale * (b.x1 - b.x0)) / 2;
    const oy = (h - scale * (b.y1 - b.y0)) / 2;
    // screen y grows downward; world +y is drawn upward
    const toPx = (x, y) => [ox + (x - b.x0) * scale, h - oy - (y - b.y0) * scale];
    return { w, h, scale, toPx, dpr, ox, oy, b };
  }

  draw() {
    const ctx = this.canvas.getContext("2d");
    if (!this.rig) return;
    const { w, h, scale, toPx, dpr } = this.layout();
    ctx.clearRect(0, 0, w, h);
    const f = this.rig.frame;
    // floor inside the frame
    const [fx0, fy1] = toPx(f.x0_mm, f.y0_mm + f.side_mm);
    ctx.fillStyle = "#1d2430";
    ctx.fillRect(fx0, fy1, f.side_mm * scale, f.side_mm * scale);
    // grid every 100 mm
    ctx.strokeStyle = "#2b3444";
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
    ctx.strokeStyle = "#c8a46e";
    ctx.lineWidth = Math.max(3, 19 * scale);
    ctx.beginPath();
    corners.forEach(([x, y], i) => {
      const [px, py] = toPx(x, y);
      if (i === 0) ctx.moveTo(px, py); else ctx.lineTo(px, py);
    });
    ctx.stroke();
    ctx.setLineDash([6 * dpr, 6 * dpr]);
    ctx.strokeStyle = "#6b7a90";
    ctx.lineWidth = 1.5 * dpr;
    ctx.beginPath();
    ctx.moveTo(...toPx(corners[0][0], corners[0][1]));
    ctx.lineTo(...toPx(corners[3][0], corners[3][1]));
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.fillStyle = "#8fa0b8";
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
      ctx.fillStyle = "rgba(90, 160, 255, 0.10)";
      ctx.strokeStyle = "rgba(90, 160, 255, 0.5)";
      ctx.lineWidth = 1 * dpr;
      ctx.beginPath();
      ctx.moveTo(px, py);
      ctx.arc(px, py, r, a0, a1);
      ctx.closePath();
      ctx.fill();
      ctx.stroke();
      ctx.fillStyle = "#5aa0ff";
      ctx.fillRect(px - 6 * dpr, py - 6 * dpr, 12 * dpr, 12 * dpr);
      ctx.fillStyle = "#dfe7f2";
      ctx.fillText(s.id, px, py + 20 * dpr);
    }
    for (const overlay of this.overlays) overlay.draw(ctx, { w, h, scale, toPx, dpr });
    // trail, oldest faintest
    const n = this.trail.length;
    for (let i = 1; i < n; i++) {
      const [ax, ay] = toPx(this.trail[i - 1][0], this.trail[i - 1][1]);
      const [bx, by] = toPx(this.trail[i][0], this.trail[i][1]);
      ctx.strokeStyle = `rgba(255, 170, 60, ${(0.6 * i) / n})`;
      ctx.lineWidth = 2 * dpr;
      ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
    }
    // target: cylinder to scale plus the 1-sigma circle
    const p = this.position;
    this.markerPx = null;
    if (p && p.valid && p.x_mm !== null) {
      const [tx, ty] = toPx(p.x_mm, p.y_mm);
      if (p.sigma_mm) {
        ctx.strokeStyle = "rgba(255, 120, 80, 0.9)";
        ctx.setLineDash([4 * dpr, 4 * dpr]);
        ctx.lineWidth = 1.5 * dpr;
        ctx.beginPath();
        ctx.arc(tx, ty, Math.max(3, p.sigma_mm * scale), 0, 2 * Math.PI);
        ctx.stroke();
        ctx.setLineDash([]);
      }
      const r = Math.max(4 * dpr, (this.rig.target_radius_mm || 50) * scale);
      const inside = tx >= 0 && ty >= 0 && tx <= w && ty <= h;
      ctx.fillStyle = p.degraded ? "#ffb347" : "#ff5a36";
      ctx.strokeStyle = ctx.fillStyle;
      ctx.beginPath();
      if (inside) {
        ctx.arc(tx, ty, r, 0, 2 * Math.PI);
        ctx.fill();
      } else { // beyond the drawn area: a hollow marker on the edge, toward the target
        const cx = Math.min(Math.max(tx, r + 2), w - r - 2);
        const cy = Math.min(Math.max(ty, r + 2), h - r - 2);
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
  }
}
