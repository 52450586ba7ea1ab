// History view: where the target spent its time (heatmap on the floor plan), how long each
// zone was occupied (bars, and per hour), a timeline of zone events, and CSV downloads.
//
// Hook: new HistoryView(panelElement, FloorPlanClass) then view.setRig(rig) on "hello",
// view.setZones(zones) when the zones change and view.onZoneEvent() on "zone" messages.

import { el } from "./dom.js";
import { palette } from "./theme.js";

const RANGES = [["hour", "Last hour", 3600], ["day", "Last day", 86400], ["week", "Last week", 604800]];
const CELL_MM = { hour: 50, day: 50, week: 100 };
const REFRESH_MS = 15000;
const EVENT_PAGES = 10; // at most 10 000 events per range

function duration(s) {
  if (s < 10) return `${s.toFixed(1)} s`;
  if (s < 90) return `${Math.round(s)} s`;
  if (s < 5400) return `${Math.round(s / 60)} min`;
  return `${(s / 3600).toFixed(1)} h`;
}

function heat(share) { // transparent blue -> orange -> red
  const t = Math.min(1, Math.max(0, share));
  const r = Math.round(60 + 195 * Math.min(1, t * 1.6));
  const g = Math.round(120 + 80 * Math.sin(Math.PI * t) - 60 * t);
  const b = Math.round(200 * (1 - t));
  return `rgba(${r}, ${g}, ${b}, ${0.25 + 0.65 * t})`;
}

export class HistoryView {
  constructor(panel, FloorPlan) {
    this.panel = panel;
    this.range = "hour";
    this.cells = [];
    this.cellMm = CELL_MM.hour;
    this.zones = [];
    this.visible = () => true; // the dashboard says when its page is on screen
    this.build(FloorPlan);
    this.timer = setInterval(() => {
      if (!document.hidden && this.visible()) this.refresh();
    }, REFRESH_MS);
    this.pending = null;
  }

  build(FloorPlan) {
    this.buttons = RANGES.map(([key, label]) => el("button", { type: "button", "data-range": key,
      onclick: () => { this.range = key; this.refresh(); } }, label));
    this.csvPositions = el("a", { id: "csv-positions", download: "" }, "positions");
    this.csvEvents = el("a", { id: "csv-events", download: "" }, "events");
    this.canvas = el("canvas", { id: "history-heatmap", class: "history-heat",
      "aria-label": "time spent per floor cell" });
    this.legend = el("p", { class: "hint", id: "history-legend" });
    this.bars = el("div", { id: "history-occupancy", class: "occupancy" });
    this.timeline = el("canvas", { id: "history-timeline", class: "timeline",
      "aria-label": "zone occupancy over time" });
    this.events = el("ol", { id: "history-events", class: "events" });
    this.note = el("p", { class: "hint", role: "status" });
    this.panel.append(
      el("h2", {}, "History"),
      el("div", { class: "history-tools" }, ...this.buttons,
        el("button", { type: "button", onclick: () => this.refresh() }, "Refresh"),
        el("span", { class: "csv" }, "CSV: ", this.csvPositions, " · ", this.csvEvents)),
      el("div", { class: "history-grid" },
        el("figure", {}, this.canvas, this.legend),
        el("div", {}, el("h3", {}, "Occupied"), this.bars)),
      el("h3", {}, "Timeline"), this.timeline, this.events, this.note);
    this.plan = new FloorPlan(this.canvas);
    this.plan.overlays.push({ draw: (ctx, view) => this.drawCells(ctx, view) });
    window.addEventListener("resize", () => { this.plan.draw(); this.drawTimeline(); });
  }

  setRig(rig) {
    this.plan.setRig(rig);
    this.refresh();
  }

  setZones(zones) {
    this.zones = zones;
    this.plan.draw();
  }

  onZoneEvent() { // new events reach the database within about a second
    clearTimeout(this.pending);
    this.pending = setTimeout(() => { if (this.visible()) this.refresh(); }, 1500);
  }

  span() {
    const seconds = RANGES.find(([key]) => key === this.range)[2];
    const until = Date.now() / 1000;
    return { since: until - seconds, until };
  }

  async getJson(path, params) {
    const res = await fetch(`${path}?${new URLSearchParams(params)}`);
    const body = await res.json().catch(() => ({}));
    if (!res.ok) throw new Error(body.detail || `${res.status} ${res.statusText}`);
    return body;
  }

  async refresh() {
    if (!this.plan.rig) return;
    for (const b of this.buttons) b.classList.toggle("active", b.dataset.range === this.range);
    const { since, until } = this.span();
    this.cellMm = CELL_MM[this.range];
    const range = { since: since.toFixed(3), until: until.toFixed(3) };
    this.csvPositions.href = `/api/history/export?${new URLSearchParams({ ...range, what: "positions" })}`;
    this.csvEvents.href = `/api/history/export?${new URLSearchParams({ ...range, what: "events" })}`;
    try {
      const [heatmap, occupancy, events] = await Promise.all([
        this.getJson("/api/history/heatmap", { ...range, cell_mm: this.cellMm }),
        this.getJson("/api/history/occupancy", range),
        this.allEvents(range)]);
      this.cells = heatmap.cells;
      this.canvas.dataset.cells = String(heatmap.cells.length);
      this.canvas.dataset.totalS = String(heatmap.total_s);
      const peak = Math.max(0, ...heatmap.cells.map((c) => c.seconds));
      this.legend.textContent = heatmap.cells.length
        ? `${duration(heatmap.total_s)} tracked; brightest ${this.cellMm} mm cell: ${duration(peak)}`
        : "no positions recorded in this range";
      this.plan.draw();
      this.renderBars(occupancy.zones);
      this.eventList = events;
      this.renderEvents(events);
      this.drawTimeline();
      this.note.textContent = `updated ${new Date().toLocaleTimeString()}`;
      this.note.classList.remove("error");
    } catch (err) {
      this.note.textContent = `history: ${err.message}`;
      this.note.classList.add("error");
    }
  }

  async allEvents(range) {
    let since = range.since;
    const out = [];
    for (let page = 0; page < EVENT_PAGES && since !== null; page++) {
      const body = await this.getJson("/api/history", { since, until: range.until, what: "events",
        limit: 1000 });
      out.push(...body.events);
      since = body.next_since;
    }
    return out;
  }

  drawCells(ctx, { toPx, scale }) {
    const peak = Math.max(0, ...this.cells.map((c) => c.seconds));
    if (!peak) return;
    const side = this.cellMm * scale;
    for (const c of this.cells) {
      const [px, py] = toPx(c.x_mm, c.y_mm + this.cellMm);
      ctx.fillStyle = heat(c.seconds / peak);
      ctx.fillRect(px, py, side + 0.5, side + 0.5);
    }
    ctx.strokeStyle = palette().fg;
    ctx.globalAlpha = 0.6;
    ctx.lineWidth = 1;
    for (const z of this.zones) {
      ctx.beginPath();
      z.points_mm.forEach(([x, y], i) => {
        const [px, py] = toPx(x, y);
        if (i === 0) ctx.moveTo(px, py); else ctx.lineTo(px, py);
      });
      ctx.closePath();
      ctx.stroke();
    }
    ctx.globalAlpha = 1;
  }

  renderBars(zones) {
    const rows = zones.map((z) => {
      const hours = z.hours.slice(-48).map((h) => el("span", {
        class: "hour", style: `height: ${Math.max(1, Math.round(h.share * 100))}%`,
        title: `${new Date(h.start * 1000).toLocaleString()}: ${Math.round(h.share * 100)}% occupied`,
      }));
      return el("div", { class: "occ-row", "data-zone-id": z.id, "data-share": String(z.share) },
        el("span", { class: "occ-name" }, z.name),
        el("span", { class: "occ-bar" }, el("span", { style: `width: ${(z.share * 100).toFixed(1)}%` })),
        el("span", { class: "occ-value" }, `${duration(z.occupied_s)} (${Math.round(z.share * 100)}%)`),
        el("span", { class: "occ-hours", title: "per hour" }, ...hours));
    });
    this.bars.replaceChildren(...(rows.length ? rows : [el("p", { class: "hint" }, "no zones")]));
  }

  renderEvents(events) {
    const names = new Map(this.zones.map((z) => [z.id, z.name || z.id]));
    const latest = events.slice(-100).reverse();
    this.events.replaceChildren(...latest.map((e) => el("li", { "data-event": e.event,
      "data-zone-id": e.zone, title: e.reason },
    el("time", {}, new Date(e.t * 1000).toLocaleString()), " ",
    el("strong", {}, names.get(e.zone) || e.zone), ` ${e.event}`,
    e.track !== null ? ` (track ${e.track})` : "", el("span", { class: "why" }, ` ${e.reason}`))));
    if (!latest.length) this.events.append(el("li", { class: "hint" }, "no zone events in this range"));
  }

  drawTimeline() { // one lane per zone: occupied intervals over the range
    const canvas = this.timeline;
    const events = this.eventList || [];
    const ids = [...new Set([...this.zones.map((z) => z.id), ...events.map((e) => e.zone)])];
    const dpr = window.devicePixelRatio || 1;
    const lane = 18 * dpr;
    const rect = canvas.getBoundingClientRect();
    canvas.width = Math.max(100, Math.round(rect.width * dpr));
    canvas.height = Math.max(lane, ids.length * lane) + 16 * dpr;
    const ctx = canvas.getContext("2d");
    const { since, until } = this.span();
    const label = 110 * dpr;
    const x = (t) => label + ((t - since) / (until - since)) * (canvas.width - label - 4 * dpr);
    ctx.font = `${Math.round(11 * dpr)}px system-ui, sans-serif`;
    const pal = palette();
    ids.forEach((id, i) => {
      const y = i * lane;
      const zone = this.zones.find((z) => z.id === id);
      ctx.fillStyle = pal.muted;
      ctx.fillText((zone && zone.name) || id, 2 * dpr, y + lane * 0.7);
      ctx.fillStyle = pal["heat-empty"];
      ctx.fillRect(label, y + 3 * dpr, canvas.width - label, lane - 6 * dpr);
      let start = null;
      ctx.fillStyle = pal.ok;
      for (const e of events.filter((ev) => ev.zone === id)) {
        if (e.event === "occupied") start = e.t;
        if (e.event === "cleared") {
          ctx.fillRect(x(start ?? since), y + 3 * dpr, Math.max(2 * dpr, x(e.t) - x(start ?? since)), lane - 6 * dpr);
          start = null;
        }
      }
      if (start !== null) ctx.fillRect(x(start), y + 3 * dpr, Math.max(2 * dpr, x(until) - x(start)), lane - 6 * dpr);
    });
    ctx.fillStyle = pal.muted;
    const y = canvas.height - 3 * dpr;
    ctx.textAlign = "left";
    ctx.fillText(new Date(since * 1000).toLocaleString(), label, y);
    ctx.textAlign = "right";
    ctx.fillText("now", canvas.width - 2 * dpr, y);
    ctx.textAlign = "left";
  }
}
