// Zone editor on the floor plan: draw a polygon by clicking, drag its corners, name it, pick
// its kind, delete it, save (PUT /api/zones), export/import a JSON backup. Zones are drawn
// live in their state (occupied, held, empty); hovering one shows why it is in that state.
//
// Hook: new ZoneEditor(floorPlan, panelElement, { token: () => "...", onZones }) then
// editor.onFrame(msg) for every "frame" message and editor.onMessage(msg) for "zone" and
// "zones" messages.

import { el } from "./dom.js";
import { palette } from "./theme.js";
import { zoneStateWords } from "./words.js";

const KIND_LABEL = { presence: "presence", entry: "entry (gate)", exclusion: "exclusion" };
const SNAP_MM = 5;
const CLOSE_PX = 12; // a click this close to the first corner closes the outline
const GRAB_PX = 10;
const FORMAT = "tof-tracker-zones";

const COLOURS = {
  occupied: { fill: "rgba(62, 207, 142, 0.35)", line: "#3ecf8e" },
  held: { fill: "rgba(255, 179, 71, 0.30)", line: "#ffb347" },
  empty: { fill: "rgba(143, 160, 184, 0.10)", line: "#8fa0b8" },
  exclusion: { fill: "rgba(255, 90, 95, 0.16)", line: "#ff5a5f" },
  entry: { fill: "rgba(122, 167, 255, 0.14)", line: "#7aa7ff" },
};

function snap(v) { return Math.round(v / SNAP_MM) * SNAP_MM; }

function insidePolygon([x, y], pts) { // even-odd rule
  let inside = false;
  for (let i = 0, j = pts.length - 1; i < pts.length; j = i++) {
    const [xi, yi] = pts[i];
    const [xj, yj] = pts[j];
    if ((yi > y) !== (yj > y) && x < xi + ((y - yi) * (xj - xi)) / (yj - yi)) inside = !inside;
  }
  return inside;
}

function centroid(pts) {
  const n = pts.length;
  return [pts.reduce((s, p) => s + p[0], 0) / n, pts.reduce((s, p) => s + p[1], 0) / n];
}

function editable(z) { // the fields PUT /api/zones takes
  return { id: z.id, name: z.name, kind: z.kind, points_mm: z.points_mm.map((p) => [p[0], p[1]]),
    margin_mm: z.margin_mm, hold_s: z.hold_s };
}

export class ZoneEditor {
  constructor(plan, panel, { token = () => "", onZones = () => {} } = {}) {
    this.plan = plan;
    this.panel = panel;
    this.token = token;
    this.onZones = onZones; // told the running zones whenever they are (re)loaded
    this.draft = [];        // zones as edited (what Save sends)
    this.live = new Map();  // id -> { state, tracks, held, reason, since }
    this.dirty = false;
    this.selected = null;   // index into draft
    this.drawing = null;    // corners of the outline being drawn, or null
    this.pointer = null;    // [x, y] mm under the pointer while drawing
    this.drag = null;       // { zone, corner }
    this.hover = null;
    plan.overlays.push(this);
    this.buildPanel();
    this.bindCanvas();
    this.load();
  }

  // -- server --------------------------------------------------------------------------

  async load() {
    const res = await fetch("/api/zones");
    if (!res.ok) return;
    this.adopt(await res.json());
  }

  adopt(body) {
    // the broadcast of this page's own save reloads the same list: keep "saved N zones"
    const echo = body.saved_at && body.saved_at === this.ownSaveAt;
    this.draft = body.zones.map(editable);
    for (const z of body.zones) this.live.set(z.id, z);
    this.dirty = false;
    this.selected = null;
    this.onZones(body.zones);
    const when = body.saved_at ? ` (saved ${new Date(body.saved_at * 1000).toLocaleString()})` : "";
    if (!echo) this.status(`${body.zones.length} zone${body.zones.length === 1 ? "" : "s"}, from the ${
      { config: "config file", saved: "dashboard", api: "dashboard" }[body.source]}${when}`);
    this.render();
  }

  async save() {
    const headers = { "Content-Type": "application/json" };
    if (this.token()) headers.Authorization = `Bearer ${this.token()}`;
    let res;
    let body;
    try {
      res = await fetch("/api/zones", { method: "PUT", headers,
        body: JSON.stringify({ zones: this.draft.map(editable) }) });
      body = await res.json().catch(() => ({}));
    } catch (err) {
      this.status(`not saved: ${err}`, true);
      return;
    }
    if (!res.ok) { // point at the zone the server names ("zones.2..." / "zone 'desk'")
      const field = Object.keys(body.fields || {})[0] || "";
      const m = /^zones\.(\d+)/.exec(field);
      if (m && this.draft[Number(m[1])]) { this.selected = Number(m[1]); this.render(); }
      this.status(`not saved (${res.status}): ${body.detail || res.statusText}; the running `
        + "zones are unchanged", true);
      return;
    }
    this.ownSaveAt = body.saved_at;
    this.adopt(body);
    const time = new Date((body.saved_at || Date.now() / 1000) * 1000).toLocaleTimeString();
    this.status(`saved ${body.zones.length} zone${body.zones.length === 1 ? "" : "s"} on the `
      + `server at ${time}`);
  }

  onFrame(msg) {
    if (!msg.zones) return;
    let changed = false;
    for (const z of msg.zones) {
      const old = this.live.get(z.id) || {};
      if (old.state !== z.state || String(old.tracks) !== String(z.tracks)) changed = true;
      this.live.set(z.id, { ...old, ...z });
    }
    if (changed) this.renderStates();
  }

  onMessage(msg) {
    if (msg.type === "zone") {
      const old = this.live.get(msg.id) || {};
      this.live.set(msg.id, { ...old, ...msg, since: msg.t });
      this.renderStates();
    } else if (msg.type === "zones" && !this.dirty) {
      this.load(); // saved from another browser
    }
  }

  // -- panel ---------------------------------------------------------------------------

  buildPanel() {
    this.list = el("div", { class: "zone-list" });
    this.message = el("p", { class: "zone-status", role: "status" });
    this.fileInput = el("input", { type: "file", accept: "application/json,.json", hidden: "" });
    this.fileInput.addEventListener("change", () => this.importFile());
    this.drawButton = el("button", { type: "button", id: "zone-draw", onclick: () => this.startDrawing() },
      "Draw zone");
    this.saveButton = el("button", { type: "button", id: "zone-save", onclick: () => this.save() }, "Save");
    this.panel.append(
      el("h2", {}, "Zones ", el("small", {}, "(on the floor plan)")),
      el("div", { class: "zone-tools" }, this.drawButton, this.saveButton,
        el("button", { type: "button", id: "zone-revert", onclick: () => this.load() }, "Revert"),
        el("button", { type: "button", id: "zone-export", onclick: () => this.exportFile() }, "Export"),
        el("button", { type: "button", id: "zone-import", onclick: () => this.fileInput.click() }, "Import"),
        this.fileInput),
      el("p", { class: "hint" }, "Draw: click the corners on the floor plan, then click the first "
        + "corner again (or double-click, or Enter); Esc cancels. Drag a corner to move it. "
        + "Changes apply when saved."),
      this.list, this.message);
  }

  status(text, isError = false) {
    this.message.textContent = text;
    this.message.classList.toggle("error", isError);
  }

  touch() {
    this.dirty = true;
    this.status("unsaved changes: Save applies them");
    this.render();
  }

  render() {
    this.list.replaceChildren(...this.draft.map((z, i) => this.row(z, i)));
    if (!this.draft.length) this.list.append(el("p", { class: "hint" }, "No zones yet."));
    this.saveButton.classList.toggle("attention", this.dirty);
    this.renderStates();
  }

  row(z, i) {
    const name = el("input", { value: z.name || z.id, "aria-label": "zone name", maxlength: "64" });
    name.addEventListener("input", () => { z.name = name.value; this.dirty = true; this.plan.draw(); });
    name.addEventListener("change", () => this.touch());
    const kind = el("select", { "aria-label": "zone kind" },
      ...Object.entries(KIND_LABEL).map(([k, label]) => el("option", { value: k }, label)));
    kind.value = z.kind;
    kind.addEventListener("change", () => { z.kind = kind.value; this.touch(); });
    const number = (key, label, step) => {
      const input = el("input", { type: "number", min: "0", step, value: String(z[key]),
        "aria-label": label, title: label, class: "num" });
      input.addEventListener("change", () => { z[key] = Number(input.value); this.touch(); });
      return input;
    };
    const row = el("div", { class: "zone-row", "data-zone-id": z.id },
      el("span", { class: "zone-swatch" }), name, kind,
      el("label", {}, "margin", number("margin_mm", "margin (mm)", "5"), "mm"),
      el("label", {}, "hold", number("hold_s", "hold (s)", "0.5"), "s"),
      el("button", { type: "button", class: "zone-delete", "aria-label": `delete ${z.id}`,
        onclick: () => this.remove(i) }, "Delete"),
      el("span", { class: "zone-reason" }));
    row.addEventListener("click", (e) => {
      if (e.target.closest("input, select, button")) return;
      this.selected = i; this.render(); this.plan.draw();
    });
    row.classList.toggle("selected", i === this.selected);
    return row;
  }

  renderStates() {
    for (const row of this.list.querySelectorAll(".zone-row")) {
      const live = this.live.get(row.dataset.zoneId);
      const z = this.draft.find((d) => d.id === row.dataset.zoneId);
      const state = z && z.kind === "exclusion" ? "exclusion" : live ? live.state : "unsaved";
      row.dataset.state = live ? live.state : "unsaved";
      row.querySelector(".zone-swatch").style.background =
        (COLOURS[state] || COLOURS.empty).line;
      const reason = live && live.reason ? live.reason : this.dirty ? "not saved yet" : "";
      row.querySelector(".zone-reason").textContent = live
        ? `${zoneStateWords(live.state)}${live.tracks && live.tracks.length
          ? ` (track ${live.tracks.join(", ")})` : ""}`
        : "not saved yet";
      row.title = reason;
    }
    this.plan.draw();
  }

  remove(i) {
    this.draft.splice(i, 1);
    this.selected = null;
    this.touch();
  }

  newId() {
    for (let n = this.draft.length + 1; ; n++) {
      if (!this.draft.some((z) => z.id === `zone-${n}`)) return `zone-${n}`;
    }
  }

  exportFile() {
    const data = { format: FORMAT, version: 1, exported_at: Date.now() / 1000,
      zones: this.draft.map(editable) };
    const url = URL.createObjectURL(new Blob([JSON.stringify(data, null, 2)],
      { type: "application/json" }));
    const a = el("a", { href: url, download: `zones-${new Date().toISOString().slice(0, 10)}.json` });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 1000);
  }

  async importFile() {
    const file = this.fileInput.files[0];
    this.fileInput.value = "";
    if (!file) return;
    let data;
    try { data = JSON.parse(await file.text()); } catch (err) {
      this.status(`${file.name}: not JSON (${err.message})`, true);
      return;
    }
    const zones = Array.isArray(data) ? data : data && data.zones;
    if (!Array.isArray(zones)) {
      this.status(`${file.name}: no "zones" list in it (export a file from here to see the format)`, true);
      return;
    }
    this.draft = zones.map((z) => ({ margin_mm: 50, hold_s: 2, ...z }));
    this.selected = null;
    this.touch();
    this.status(`imported ${zones.length} zone${zones.length === 1 ? "" : "s"} from ${file.name}: `
      + "review them, then Save (the server checks them)");
  }

  // -- drawing and dragging on the floor plan ------------------------------------------

  startDrawing() {
    this.drawing = [];
    this.selected = null;
    this.plan.canvas.classList.add("drawing");
    this.drawButton.disabled = true;
    this.status("click the zone's corners on the floor plan");
    this.plan.draw();
  }

  finishDrawing() {
    const pts = this.drawing;
    this.drawing = null;
    this.pointer = null;
    this.plan.canvas.classList.remove("drawing");
    this.drawButton.disabled = false;
    if (!pts || pts.length < 3) {
      this.status("drawing cancelled: a zone needs at least 3 corners");
      this.plan.draw();
      return;
    }
    const id = this.newId();
    this.draft.push({ id, name: `Zone ${id.slice(5)}`, kind: "presence", points_mm: pts,
      margin_mm: 50, hold_s: 2 });
    this.selected = this.draft.length - 1;
    this.touch();
  }

  cancelDrawing() {
    this.drawing = [];
    this.finishDrawing();
  }

  worldAt(event) {
    const rect = this.plan.canvas.getBoundingClientRect();
    return this.plan.toWorld(event.clientX - rect.left, event.clientY - rect.top);
  }

  cornerNear(event) {
    const rect = this.plan.canvas.getBoundingClientRect();
    const cx = event.clientX - rect.left;
    const cy = event.clientY - rect.top;
    const order = this.selected === null ? [...this.draft.keys()]
      : [this.selected, ...[...this.draft.keys()].filter((i) => i !== this.selected)];
    for (const zi of order) {
      const pts = this.draft[zi].points_mm;
      for (let ci = 0; ci < pts.length; ci++) {
        const [px, py] = this.plan.toCss(pts[ci][0], pts[ci][1]);
        if (Math.hypot(px - cx, py - cy) <= GRAB_PX) return { zone: zi, corner: ci };
      }
    }
    return null;
  }

  zoneAt(world) {
    for (let i = this.draft.length - 1; i >= 0; i--) {
      if (insidePolygon(world, this.draft[i].points_mm)) return i;
    }
    return null;
  }

  bindCanvas() {
    const canvas = this.plan.canvas;
    this.tip = el("div", { class: "zone-tip", hidden: "" });
    canvas.parentElement.style.position = "relative";
    canvas.parentElement.append(this.tip);
    canvas.addEventListener("pointerdown", (e) => this.onDown(e));
    canvas.addEventListener("pointermove", (e) => this.onMove(e));
    canvas.addEventListener("pointerup", () => { if (this.drag) { this.drag = null; this.touch(); } });
    canvas.addEventListener("pointerleave", () => { this.tip.hidden = true; });
    canvas.addEventListener("dblclick", (e) => { if (this.drawing) { e.preventDefault(); this.finishDrawing(); } });
    window.addEventListener("keydown", (e) => {
      if (!this.drawing) return;
      if (e.key === "Enter") this.finishDrawing();
      else if (e.key === "Escape") this.cancelDrawing();
    });
  }

  onDown(e) {
    if (this.drawing) {
      const pts = this.drawing;
      if (pts.length >= 3) {
        const [fx, fy] = this.plan.toCss(pts[0][0], pts[0][1]);
        const rect = this.plan.canvas.getBoundingClientRect();
        if (Math.hypot(fx - (e.clientX - rect.left), fy - (e.clientY - rect.top)) <= CLOSE_PX) {
          this.finishDrawing();
          return;
        }
      }
      const [x, y] = this.worldAt(e);
      const last = pts[pts.length - 1];
      if (!last || last[0] !== snap(x) || last[1] !== snap(y)) pts.push([snap(x), snap(y)]);
      this.status(`${pts.length} corner${pts.length === 1 ? "" : "s"}; click the first one to close`);
      this.plan.draw();
      return;
    }
    const grab = this.cornerNear(e);
    if (grab) {
      this.drag = grab;
      this.selected = grab.zone;
      this.plan.canvas.setPointerCapture(e.pointerId);
      this.render();
      return;
    }
    const hit = this.zoneAt(this.worldAt(e));
    if (hit !== this.selected) { this.selected = hit; this.render(); }
  }

  onMove(e) {
    const world = this.worldAt(e);
    if (this.drawing) {
      this.pointer = world;
      this.plan.draw();
      return;
    }
    if (this.drag) {
      this.draft[this.drag.zone].points_mm[this.drag.corner] = [snap(world[0]), snap(world[1])];
      this.dirty = true;
      this.plan.draw();
      return;
    }
    const hit = this.zoneAt(world);
    if (hit === null) { this.tip.hidden = true; return; }
    const z = this.draft[hit];
    const live = this.live.get(z.id);
    const rect = this.plan.canvas.getBoundingClientRect();
    this.tip.textContent = `${z.name || z.id} · ${KIND_LABEL[z.kind] || z.kind} zone · ${
      live ? zoneStateWords(live.state) : "not saved yet"}`
      + (live && live.reason ? `\n${live.reason}` : "")
      + (live && live.since ? `\nsince ${new Date(live.since * 1000).toLocaleTimeString()}` : "");
    this.tip.style.left = `${e.clientX - rect.left + 14}px`;
    this.tip.style.top = `${e.clientY - rect.top + 14}px`;
    this.tip.hidden = false;
  }

  // -- overlay: called by the floor plan on every redraw -------------------------------

  draw(ctx, { toPx, dpr }) {
    const fg = palette().fg;
    const path = (pts) => {
      ctx.beginPath();
      pts.forEach(([x, y], i) => {
        const [px, py] = toPx(x, y);
        if (i === 0) ctx.moveTo(px, py); else ctx.lineTo(px, py);
      });
    };
    this.draft.forEach((z, i) => {
      const live = this.live.get(z.id);
      const key = z.kind === "exclusion" ? "exclusion"
        : live && live.state !== "empty" ? live.state : z.kind === "entry" ? "entry" : "empty";
      const colour = COLOURS[key];
      path(z.points_mm);
      ctx.closePath();
      ctx.fillStyle = colour.fill;
      ctx.fill();
      ctx.strokeStyle = colour.line;
      ctx.lineWidth = (i === this.selected ? 3 : 1.5) * dpr;
      ctx.setLineDash(!live || this.dirty ? [5 * dpr, 4 * dpr] : key === "held" ? [2 * dpr, 3 * dpr] : []);
      ctx.stroke();
      ctx.setLineDash([]);
      const [cx, cy] = toPx(...centroid(z.points_mm));
      ctx.fillStyle = fg;
      ctx.font = `${Math.round(12 * dpr)}px system-ui, sans-serif`;
      ctx.textAlign = "center";
      ctx.fillText(z.name || z.id, cx, cy);
      if (live && key !== "empty" && key !== "entry") {
        ctx.fillStyle = colour.line;
        ctx.fillText(key === "exclusion" ? "excluded" : zoneStateWords(live.state).split(" (")[0],
          cx, cy + 14 * dpr);
      }
      if (i === this.selected) {
        ctx.fillStyle = fg;
        for (const [x, y] of z.points_mm) {
          const [px, py] = toPx(x, y);
          ctx.fillRect(px - 4 * dpr, py - 4 * dpr, 8 * dpr, 8 * dpr);
        }
      }
    });
    if (this.drawing) {
      const pts = this.pointer ? [...this.drawing, this.pointer] : this.drawing;
      if (pts.length) {
        path(pts);
        ctx.strokeStyle = fg;
        ctx.lineWidth = 1.5 * dpr;
        ctx.setLineDash([4 * dpr, 4 * dpr]);
        ctx.stroke();
        ctx.setLineDash([]);
        ctx.fillStyle = fg;
        for (const [x, y] of this.drawing) {
          const [px, py] = toPx(x, y);
          ctx.fillRect(px - 3 * dpr, py - 3 * dpr, 6 * dpr, 6 * dpr);
        }
      }
    }
  }
}
