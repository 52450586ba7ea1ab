// The calibration wizard: it shows on the floor plan where to put the target, captures each
// spot (a job with progress), fits the calibration (a job), shows the residuals and the
// error at each spot before, after and when that spot is left out of the fit, and applies
// the result only when the user accepts it. A fit the server finds implausible is shown
// with its reasons and cannot be applied.

import { el } from "./dom.js";
import { api } from "./auth.js";
import { JobsView } from "./jobs.js";
import { palette } from "./theme.js";

const CAPTURE = "calibration-capture";
const FIT = "calibration-fit";

function mm(v) {
  return v === null || v === undefined ? "–" : `${Math.round(v)} mm`;
}

export class CalibrationWizard {
  constructor(panel, plan) {
    this.panel = panel;
    this.plan = plan;
    this.state = null;
    this.position = null;
    this.busy = false;
    plan.overlays.push({ draw: (ctx, view) => this.drawSpots(ctx, view) });
    this.build();
  }

  build() {
    this.applied = el("div", { class: "applied", id: "calib-applied" });
    this.body = el("div", { id: "calib-body" });
    const jobs = el("div", { class: "jobs", id: "calib-jobs", "aria-live": "polite" });
    this.jobs = new JobsView(jobs, { kinds: [CAPTURE, FIT], say: (t, e) => this.say(t, e) });
    this.message = el("p", { class: "form-status", role: "status", id: "calib-message" });
    this.results = el("div", { id: "calib-results" });
    this.panel.append(el("h2", {}, "Calibration"),
      el("p", { class: "hint" }, "Corrects each sensor's distances (offset and scale) and "
        + "aim (yaw), the distance between the sensors and the target's radius, from the "
        + "target put on a few marked spots. You need the target (the 10 cm cylinder) and "
        + "about two minutes; mark the spots on the floor first (positions in mm from the "
        + "left sensor, x toward the right sensor, y into the frame)."),
      this.applied, this.body, jobs, this.message, this.results);
  }

  setRig(rig) {
    this.plan.setRig(rig);
  }

  say(text, isError = false) {
    this.message.textContent = text;
    this.message.classList.toggle("error", isError);
  }

  async show() {
    await this.load();
    this.plan.draw();
  }

  draw() {
    this.plan.draw();
  }

  async load() {
    const res = await api("GET", "/api/calibration");
    if (res.ok) this.render(res.data);
  }

  onFrame(msg) {
    this.position = msg.position;
    this.plan.update(msg.position, msg.trail_mm);
    this.renderLive();
  }

  onMessage(msg) {
    this.jobs.onMessage(msg);
    if (msg.type !== "job" || ![CAPTURE, FIT].includes(msg.kind)) return;
    if (["done", "failed", "cancelled"].includes(msg.state)) {
      this.busy = false;
      if (msg.state === "done") this.say("");
      else this.say(`${msg.kind === FIT ? "fit" : "capture"} ${msg.state}: `
        + `${msg.error ? msg.error.detail : ""}`, true);
      this.load();
    }
  }

  // -- what the page shows ---------------------------------------------------------------

  currentStep() {
    const s = this.state && this.state.session;
    if (!s) return null;
    if (!s.empty_pairs) return { kind: "empty" };
    const next = s.spots.find((p) => !p.pairs);
    return next ? { kind: "spot", spot: next } : { kind: "fit" };
  }

  render(state) {
    this.state = state;
    this.renderApplied();
    if (!state.available) {
      this.body.replaceChildren(el("p", {}, "Calibration from the dashboard is not available "
        + "during a replay: the replayed rig is the recording's. Calibrate a recording with "
        + "tof-tracker calibrate FILE --out CAL.toml."));
      this.results.replaceChildren();
      return;
    }
    const session = state.session;
    if (!session) {
      this.body.replaceChildren(el("div", { class: "wizard-actions" },
        el("button", { type: "button", class: "primary", id: "calib-start",
          onclick: () => this.start() }, "Start calibration")));
      this.results.replaceChildren();
      this.plan.draw();
      return;
    }
    const step = this.currentStep();
    this.instruction = el("p", { class: "instruction", id: "calib-instruction" });
    this.live = el("p", { class: "hint", id: "calib-live" });
    const rows = [el("li", { "data-spot": "empty", "data-done": String(session.empty_pairs > 0),
      class: step.kind === "empty" ? "current" : "" },
    el("span", { class: "what" }, "Empty frame (no target): teaches what the frame "
        + "and the floor look like"),
    session.empty_pairs ? el("span", { class: "done" }, `✓ ${session.empty_pairs} pairs`) : "",
    this.captureButton(null, session.empty_pairs ? "Again" : "Capture"))];
    for (const spot of session.spots) {
      const current = step.kind === "spot" && step.spot.label === spot.label;
      rows.push(el("li", { "data-spot": spot.label, "data-done": String(spot.pairs > 0),
        class: current ? "current" : "" },
      el("span", { class: "what" }, `${spot.label}: x ${spot.x_mm} mm, y ${spot.y_mm} mm`),
      spot.pairs ? el("span", { class: "done" }, `✓ ${spot.pairs} pairs`) : "",
      this.captureButton(spot.label, spot.pairs ? "Again" : "Capture")));
    }
    const fit = el("button", { type: "button", id: "calib-fit", class: step.kind === "fit"
      ? "primary" : "", onclick: () => this.fit(), disabled: session.ready ? null : "" },
    "Run calibration");
    this.body.replaceChildren(this.instruction, this.live, el("ol", { class: "steps" }, ...rows),
      el("div", { class: "wizard-actions" }, fit,
        el("button", { type: "button", id: "calib-restart", onclick: () => this.start() },
          "Start over")),
      session.missing ? el("p", { class: "hint" }, session.missing) : "");
    this.body.dataset.step = step.kind === "spot" ? step.spot.label : step.kind;
    this.renderInstruction(step);
    this.renderLive();
    this.renderResults(session.fit);
    this.plan.draw();
  }

  captureButton(label, text) {
    return el("button", { type: "button", class: "calib-capture", "data-spot": label || "empty",
      onclick: () => this.capture(label), disabled: this.busy ? "" : null }, text);
  }

  renderInstruction(step) {
    const n = this.state.session.spots.length + 2;
    if (step.kind === "empty") {
      this.instruction.textContent = `Step 1 of ${n}: take the target and anything else out `
        + "of the frame, then press Capture.";
    } else if (step.kind === "spot") {
      const i = this.state.session.spots.indexOf(step.spot) + 2;
      this.instruction.textContent = `Step ${i} of ${n}: stand the target on ${step.spot.label} `
        + `(its centre at x ${step.spot.x_mm} mm, y ${step.spot.y_mm} mm, shown on the plan), `
        + "step out of the frame, then press Capture.";
    } else {
      this.instruction.textContent = `Step ${n} of ${n}: every spot is captured. Run the `
        + "calibration: nothing changes until you apply its result.";
    }
  }

  renderLive() {
    if (!this.live) return;
    const step = this.currentStep();
    const p = this.position;
    if (!step || step.kind !== "spot") { this.live.textContent = ""; return; }
    if (!p || !p.valid || p.x_mm === null) {
      this.live.textContent = "The tracker sees no target yet.";
      return;
    }
    const off = Math.hypot(p.x_mm - step.spot.x_mm, p.y_mm - step.spot.y_mm);
    this.live.textContent = `The tracker now sees the target at x ${Math.round(p.x_mm)} mm, `
      + `y ${Math.round(p.y_mm)} mm: ${Math.round(off)} mm from ${step.spot.label} (before `
      + "calibration).";
  }

  renderApplied() {
    const a = this.state.applied;
    const when = a.applied_at ? ` at ${new Date(a.applied_at * 1000).toLocaleString()}` : "";
    const text = a.source === "dashboard" ? `In use: the calibration applied here${when} `
      + "(saved on the server, used after a restart too)."
      : a.source === "start" ? "In use: the calibration the service was started with."
        : "In use: no calibration (the configured rig as it is).";
    this.applied.replaceChildren(el("p", { "data-source": a.source }, text),
      a.source === "dashboard" ? el("button", { type: "button", id: "calib-undo",
        onclick: () => this.undo() }, "Stop using it") : "");
  }

  renderResults(fit) {
    if (!fit) { this.results.replaceChildren(); return; }
    const verdict = fit.accepted
      ? el("div", { class: "verdict accepted", "data-accepted": "true" },
        el("strong", {}, "The fit is plausible. "), `Zone residuals ${mm(fit.rms_before_mm)} → `
          + `${mm(fit.rms_after_mm)} (RMS); a spot left out of the fit is found within `
          + `${mm(fit.left_out_rms_mm)} (RMS). Apply it to use it from now on.`)
      : el("div", { class: "verdict refused", "data-accepted": "false" },
        el("strong", {}, "Refused: this fit is implausible and will not be applied. "),
        (fit.problems || []).join("; "), ". Check that the target stood on each spot as shown "
          + "(and nothing else was in the frame), then capture again.");
    const rows = fit.spots.map((s) => el("tr", { "data-spot": s.label },
      el("td", {}, s.label), el("td", {}, `${s.x_mm}, ${s.y_mm}`), el("td", {}, String(s.pairs)),
      el("td", {}, mm(s.error_before_mm)), el("td", {}, mm(s.error_after_mm)),
      el("td", { class: "left-out" }, mm(s.error_left_out_mm))));
    const table = el("div", { class: "table-wrap" }, el("table", { class: "results" },
      el("thead", {}, el("tr", {}, el("th", {}, "spot"), el("th", {}, "x, y (mm)"),
        el("th", {}, "pairs"), el("th", {}, "error before"), el("th", {}, "after"),
        el("th", { title: "the error at this spot with the calibration fitted without it" },
          "left out"))),
      el("tbody", {}, ...rows)));
    const cal = fit.calibration || {};
    const values = Object.entries(cal.sensors || {}).map(([id, c]) => el("li", {},
      `${id} sensor: distances × ${Number(c.scale).toFixed(4)} ${c.offset_mm >= 0 ? "+" : "−"} `
        + `${Math.abs(c.offset_mm).toFixed(1)} mm, aim ${c.yaw_deg >= 0 ? "+" : ""}`
        + `${Number(c.yaw_deg).toFixed(2)}°`));
    if (cal.baseline_mm) values.push(el("li", {}, `sensors ${cal.baseline_mm.toFixed(1)} mm apart`));
    if (cal.target_radius_mm) values.push(el("li", {}, `target radius ${cal.target_radius_mm.toFixed(1)} mm`));
    values.push(el("li", {}, `distances along the ${fit.distance_model === "axial"
      ? "sensor's axis" : "zone's ray"} (${fit.distance_model}) fit better`));
    const actions = fit.accepted
      ? [el("button", { type: "button", class: "primary", id: "calib-apply",
        onclick: () => this.apply(fit.fit_id) }, "Apply"),
      el("button", { type: "button", id: "calib-discard", onclick: () => this.start() },
        "Discard and start over")]
      : [el("button", { type: "button", id: "calib-discard", onclick: () => this.start() },
        "Start over")];
    this.results.replaceChildren(el("h3", {}, "Result"), verdict, table,
      el("h3", {}, "Fitted values"), el("ul", { class: "fitted" }, ...values),
      el("div", { class: "wizard-actions" }, ...actions));
  }

  // -- actions ---------------------------------------------------------------------------

  async start() {
    const res = await api("POST", "/api/calibration/session", {});
    if (!res.ok) { this.say(`not started: ${res.detail}`, true); return; }
    this.say("");
    this.render(res.data);
  }

  async capture(label) {
    this.busy = true;
    const job = await this.jobs.start("/api/calibration/capture", { spot: label });
    if (!job) { this.busy = false; return; }
    this.say(label ? `capturing ${label}: leave the target where it is` : "capturing the "
      + "empty frame: keep it empty");
    for (const b of this.body.querySelectorAll("button.calib-capture")) b.disabled = true;
  }

  async fit() {
    this.busy = true;
    const job = await this.jobs.start("/api/calibration/fit");
    if (!job) { this.busy = false; return; }
    this.say("fitting: this takes a few seconds");
  }

  async apply(fitId) {
    const res = await api("POST", "/api/calibration/apply", { fit_id: fitId });
    if (!res.ok) { this.say(`not applied: ${res.detail}`, true); return; }
    this.say("Applied: the tracker uses this calibration from now on.");
    this.render(res.data);
  }

  async undo() {
    const res = await api("DELETE", "/api/calibration/applied");
    if (!res.ok) { this.say(`not changed: ${res.detail}`, true); return; }
    this.say("The calibration applied here is no longer used.");
    this.render(res.data);
  }

  // -- the spots on the floor plan ---------------------------------------------------------

  drawSpots(ctx, { toPx, dpr, scale }) {
    const session = this.state && this.state.session;
    if (!session) return;
    const c = palette();
    const step = this.currentStep();
    const radius = ((this.plan.rig && this.plan.rig.target_radius_mm) || 50) * scale;
    ctx.font = `${Math.round(12 * dpr)}px system-ui, sans-serif`;
    ctx.textAlign = "left";
    for (const spot of session.spots) {
      const [px, py] = toPx(spot.x_mm, spot.y_mm);
      const current = step && step.kind === "spot" && step.spot.label === spot.label;
      ctx.strokeStyle = current ? c.accent : spot.pairs ? c.ok : c.muted;
      ctx.lineWidth = (current ? 3 : 1.5) * dpr;
      ctx.setLineDash(spot.pairs || current ? [] : [4 * dpr, 3 * dpr]);
      ctx.beginPath();
      ctx.arc(px, py, radius, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.setLineDash([]);
      ctx.beginPath(); // the cross marks the centre, where the cylinder's axis goes
      ctx.moveTo(px - radius * 0.6, py); ctx.lineTo(px + radius * 0.6, py);
      ctx.moveTo(px, py - radius * 0.6); ctx.lineTo(px, py + radius * 0.6);
      ctx.stroke();
      ctx.fillStyle = ctx.strokeStyle;
      ctx.fillText(`${spot.label}${spot.pairs ? " ✓" : ""}`, px + radius + 4 * dpr, py - 4 * dpr);
    }
  }
}
