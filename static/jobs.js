// Jobs on the dashboard: start one (POST answers 202 with the job), then follow it through
// the WebSocket's `job` messages (sent on every change), one progress line per job.
// The dashboard only calls `start(path, body)` and passes WebSocket messages to `onMessage`.

import { headers } from "./auth.js";

const LABELS = { background: "Background capture", recording: "Recording",
  "calibration-capture": "Calibration spot", "calibration-fit": "Calibration fit" };
const TERMINAL = new Set(["done", "failed", "cancelled"]);
const KEEP_FINISHED = 3;

function describe(job) {
  if (job.state === "failed" || job.state === "cancelled") {
    return job.error ? job.error.detail : job.state;
  }
  if (job.state === "done") {
    const r = job.result || {};
    if (job.kind === "background") return `saved for ${(r.sensors || []).join(", ")}`;
    if (job.kind === "recording") return `${r.frames} frames in ${r.file} (${r.stopped_by})`;
    return job.message || "done";
  }
  return job.message || job.state;
}

export class JobsView {
  constructor(container, { say = () => {}, kinds = null } = {}) {
    this.container = container;
    this.say = say;
    this.kinds = kinds; // only these kinds (null: all)
    this.rows = new Map();
  }

  headers() {
    return headers({ "Content-Type": "application/json" });
  }

  // Start a job; a 409 that names the job already running shows that one instead.
  async start(path, body) {
    let res, data;
    try {
      res = await fetch(path, { method: "POST", headers: this.headers(),
        body: body ? JSON.stringify(body) : undefined });
      data = await res.json().catch(() => ({}));
    } catch (err) {
      this.say(`request failed: ${err}`, true);
      return null;
    }
    if (res.status === 401) {
      window.dispatchEvent(new CustomEvent("login-needed", { detail: data.detail }));
      this.say("this needs the write token: log in first (Settings)", true);
      return null;
    }
    if (res.status === 202) {
      this.onMessage({ type: "job", ...data });
      return data;
    }
    if (data.job) {  // 409: one of its kind runs already; show that one
      this.onMessage({ type: "job", ...data.job });
      this.say(`${LABELS[data.job.kind] || data.job.kind} is already running: its progress is `
        + "below", true);
    } else {
      this.say(`${res.status}: ${data.detail || data.error || res.statusText}`, true);
    }
    return null;
  }

  async cancel(id) {
    const res = await fetch(`/api/jobs/${id}`, { method: "DELETE", headers: this.headers() });
    if (!res.ok) {
      const data = await res.json().catch(() => ({}));
      this.say(`${res.status}: ${data.detail || res.statusText}`, true);
    }
  }

  onMessage(msg) {
    if (msg.type !== "job" || (this.kinds && !this.kinds.includes(msg.kind))) return;
    const known = this.rows.get(msg.id);
    // messages may cross a poll or a reconnect: never show a job going back
    if (known && (TERMINAL.has(known.job.state) || msg.progress < known.job.progress)) return;
    const row = known ? known.row : this.makeRow(msg);
    this.rows.set(msg.id, { row, job: msg });
    this.update(row, msg);
    this.trim();
  }

  makeRow(job) {
    const row = document.createElement("div");
    row.className = "job";
    row.dataset.id = job.id;
    row.dataset.kind = job.kind;
    row.innerHTML = `<span class="job-kind"></span><progress max="1" value="0"></progress>
      <span class="job-text"></span><button type="button" class="job-cancel"
      title="cancel">Cancel</button>`;
    row.querySelector(".job-kind").textContent = LABELS[job.kind] || job.kind;
    row.querySelector(".job-cancel").addEventListener("click", () => this.cancel(job.id));
    this.container.prepend(row);
    return row;
  }

  update(row, job) {
    row.dataset.state = job.state;
    row.dataset.progress = String(job.progress);
    const bar = row.querySelector("progress");
    bar.value = job.progress;
    bar.title = `${Math.round(job.progress * 100)} %`;
    row.querySelector(".job-text").textContent = describe(job);
    row.querySelector(".job-cancel").hidden = TERMINAL.has(job.state);
  }

  trim() {
    const finished = [...this.rows.values()].filter((r) => TERMINAL.has(r.job.state));
    finished.slice(0, Math.max(0, finished.length - KEEP_FINISHED)).forEach(({ row, job }) => {
      row.remove();
      this.rows.delete(job.id);
    });
  }
}
