// Recordings: start and stop one (a `recording` job, its progress line here), and the list
// of recordings on the server to download or delete. The files are the project's recording
// format: `tof-tracker evaluate FILE` or `serve --replay FILE` read them.

import { el } from "./dom.js";
import { api, headers } from "./auth.js";
import { JobsView } from "./jobs.js";

function size(bytes) {
  if (bytes < 1e3) return `${bytes} B`;
  if (bytes < 1e6) return `${(bytes / 1e3).toFixed(1)} kB`;
  return `${(bytes / 1e6).toFixed(1)} MB`;
}

export class RecordingsView {
  constructor(panel) {
    this.panel = panel;
    this.active = null;
    this.build();
  }

  build() {
    this.name = el("input", { id: "rec-name", maxlength: "100", placeholder: "rec-<time>.jsonl",
      "aria-label": "file name (optional)" });
    this.seconds = el("input", { id: "rec-seconds", type: "number", min: "1", max: "86400",
      step: "1", placeholder: "until stopped", "aria-label": "stop after (seconds, optional)" });
    this.startButton = el("button", { type: "button", id: "rec-start", onclick: () => this.start() },
      "Start recording");
    this.stopButton = el("button", { type: "button", id: "rec-stop", onclick: () => this.stop() },
      "Stop");
    this.message = el("p", { class: "form-status", role: "status", id: "rec-message" });
    this.list = el("div", { class: "rec-list", id: "rec-list" });
    this.usage = el("p", { class: "hint", id: "rec-usage" });
    const jobs = el("div", { class: "jobs", id: "rec-jobs", "aria-live": "polite" });
    this.jobs = new JobsView(jobs, { kinds: ["recording"], say: (t, e) => this.say(t, e) });
    this.panel.append(
      el("h2", {}, "Recordings"),
      el("p", { class: "hint" }, "A recording keeps every sensor frame, to replay it "
        + "(tof-tracker serve --replay FILE) or score it (tof-tracker evaluate FILE)."),
      el("div", { class: "rec-tools" },
        el("label", {}, "Name", this.name),
        el("label", {}, "Stop after", this.seconds, "s"),
        this.startButton, this.stopButton),
      jobs, this.message, this.list, this.usage);
  }

  say(text, isError = false) {
    this.message.textContent = text;
    this.message.classList.toggle("error", isError);
  }

  async start() {
    const body = {};
    if (this.name.value.trim()) body.name = this.name.value.trim();
    if (this.seconds.value) body.seconds = Number(this.seconds.value);
    const job = await this.jobs.start("/api/recording/start", body);
    if (job) this.say(`recording to ${job.params.name}`);
    this.refresh();
  }

  async stop() {
    const res = await api("POST", "/api/recording/stop");
    if (!res.ok) this.say(`not stopped: ${res.detail}`, true);
    else this.say(`stopped: ${res.data.result ? res.data.result.file : ""}`);
    this.refresh();
  }

  onMessage(msg) {
    this.jobs.onMessage(msg);
    if (msg.type !== "job" || msg.kind !== "recording") return;
    // the list follows the recording: its file appears, grows and ends (at most once a
    // second while it runs, at once when it ends)
    const ended = ["done", "failed", "cancelled"].includes(msg.state);
    if (ended || Date.now() - (this.listedAt || 0) > 1000) this.refresh();
  }

  async refresh() {
    this.listedAt = Date.now();
    const res = await fetch("/api/recordings", { headers: headers() });
    if (!res.ok) return;
    const body = await res.json();
    this.active = body.active_job;
    this.stopButton.disabled = !body.active_job;
    this.startButton.disabled = Boolean(body.active_job);
    this.usage.textContent = `${size(body.used_bytes)} of ${size(body.max_bytes)} used `
      + "(a recording stops by itself at the limit)";
    if (!body.recordings.length) {
      this.list.replaceChildren(el("p", { class: "hint" }, "No recordings yet."));
      return;
    }
    this.list.replaceChildren(...body.recordings.map((r) => el("div", {
      class: "rec-row", "data-name": r.name, "data-recording": String(r.recording) },
    el("span", { class: "rec-file" }, r.name),
    el("span", { class: "rec-meta" }, `${size(r.bytes)} · ${new Date(r.modified * 1000)
      .toLocaleString()}${r.recording ? " · recording now" : ""}`),
    r.recording ? el("span", { class: "hint" }, "download once stopped")
      : el("a", { href: r.url, download: r.name, class: "button", "aria-label": `download ${r.name}` },
        "Download"),
    el("button", { type: "button", class: "rec-delete", disabled: r.recording ? "" : null,
      "aria-label": `delete ${r.name}`, onclick: () => this.remove(r.name) }, "Delete"))));
  }

  async remove(name) {
    if (!window.confirm(`Delete ${name}? This cannot be undone.`)) return;
    const res = await api("DELETE", `/api/recordings/${encodeURIComponent(name)}`);
    this.say(res.ok ? `deleted ${name}` : `not deleted: ${res.detail}`, !res.ok);
    this.refresh();
  }
}
