// Replay controls, shown when the service plays a recording (serve --replay FILE): pause and
// play, a position bar to seek, and the speed. GET /api/replay is read twice a second while
// the controls are on screen; a change is a PUT /api/replay.

import { el } from "./dom.js";
import { api } from "./auth.js";

const POLL_MS = 500;
const SPEEDS = [0.25, 0.5, 1, 2, 5, 10];

function clock(s) {
  const m = Math.floor(s / 60);
  return `${m}:${(s - 60 * m).toFixed(1).padStart(4, "0")}`;
}

export class ReplayView {
  constructor(panel) {
    this.panel = panel;
    this.state = null;
    this.seeking = false;
    this.timer = null;
    this.visible = () => true;
    this.build();
  }

  build() {
    this.file = el("span", { class: "replay-file", id: "replay-file" });
    this.play = el("button", { type: "button", id: "replay-play", onclick: () => this.toggle() },
      "Pause");
    this.bar = el("input", { type: "range", id: "replay-seek", min: "0", max: "1", step: "0.1",
      value: "0", "aria-label": "position in the recording" });
    this.bar.addEventListener("input", () => { this.seeking = true; this.showTime(Number(this.bar.value)); });
    this.bar.addEventListener("change", () => this.seek(Number(this.bar.value)));
    this.time = el("span", { class: "replay-time", id: "replay-time" }, "–");
    this.speed = el("select", { id: "replay-speed", "aria-label": "replay speed" },
      ...SPEEDS.map((s) => el("option", { value: String(s) }, `${s}×`)));
    this.speed.addEventListener("change", () => this.put({ speed: Number(this.speed.value) }));
    this.message = el("p", { class: "form-status", role: "status", id: "replay-message" });
    this.panel.append(el("h2", {}, "Replay ", this.file),
      el("div", { class: "replay-tools" }, this.play, this.bar, this.time,
        el("label", {}, "Speed", this.speed)), this.message);
  }

  start(visible) {
    this.visible = visible;
    this.poll(); // the panel shows with the first state: never blank
  }

  async poll() {
    clearTimeout(this.timer);
    if (this.visible() && !document.hidden) {
      const res = await api("GET", "/api/replay");
      if (res.ok) this.show(res.data);
    }
    this.timer = setTimeout(() => this.poll(), POLL_MS);
  }

  show(state) {
    this.state = state;
    this.panel.hidden = false;
    this.file.textContent = state.file;
    this.play.textContent = state.paused ? "Play" : state.ended ? "Play again" : "Pause";
    this.bar.max = String(state.duration_s);
    if (!this.seeking) {
      this.bar.value = String(state.position_s);
      this.showTime(state.position_s);
    }
    if (!SPEEDS.includes(state.speed)) {
      this.speed.append(el("option", { value: String(state.speed) }, `${state.speed}×`));
    }
    this.speed.value = String(state.speed);
    this.panel.dataset.paused = String(state.paused);
    this.panel.dataset.position = String(state.position_s);
    this.panel.dataset.speed = String(state.speed);
  }

  showTime(s) {
    this.time.textContent = `${clock(s)} / ${clock(this.state ? this.state.duration_s : 0)}`;
  }

  toggle() {
    if (!this.state) return;
    if (this.state.ended && !this.state.paused) this.seek(0);
    else this.put({ paused: !this.state.paused });
  }

  seek(position) {
    this.seeking = false;
    this.put({ position_s: position });
  }

  async put(patch) {
    const res = await api("PUT", "/api/replay", patch);
    if (res.ok) {
      this.show(res.data);
      this.message.textContent = "";
      this.message.classList.remove("error");
    } else {
      this.message.textContent = `not changed: ${res.detail}`;
      this.message.classList.add("error");
    }
  }
}
