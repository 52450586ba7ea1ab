// Dashboard wiring: WebSocket in, floor plan + heatmaps + readout out, buttons to the REST API.

import { Live } from "./ws.js";
import { Heatmap, drawLegend } from "./heatmap.js";
import { FloorPlan } from "./floorplan.js";
import { ZoneEditor } from "./zones.js";
import { HistoryView } from "./history.js";
import { JobsView } from "./jobs.js";

const $ = (id) => document.getElementById(id);
const plan = new FloorPlan($("floorplan"));
const heatmaps = [new Heatmap($("heat-0"), $("tooltip")), new Heatmap($("heat-1"), $("tooltip"))];
let sensorIds = [];
let latest = null;
let drawPending = false;
let paused = false;
const arrivals = [];

const tokenInput = $("token");
tokenInput.value = localStorage.getItem("tof-tracker-token") || "";
tokenInput.addEventListener("change", () => localStorage.setItem("tof-tracker-token", tokenInput.value));
const history = new HistoryView($("history-panel"), FloorPlan);
const zones = new ZoneEditor(plan, $("zones-panel"), { token: () => tokenInput.value,
  onZones: (list) => history.setZones(list) });
window.tofTracker = { plan, zones, history }; // for scripts and the browser tests

function say(text, isError = false) {
  const el = $("message");
  el.textContent = text;
  el.classList.toggle("error", isError);
}

async function send(method, path, body) {
  const headers = { "Content-Type": "application/json" };
  if (tokenInput.value) headers.Authorization = `Bearer ${tokenInput.value}`;
  try {
    const res = await fetch(path, { method, headers, body: body ? JSON.stringify(body) : undefined });
    const data = await res.json().catch(() => ({}));
    if (!res.ok) {
      say(`${res.status}: ${data.detail || data.error || res.statusText}`, true);
      return null;
    }
    return data;
  } catch (err) {
    say(`request failed: ${err}`, true);
    return null;
  }
}

$("estimator").addEventListener("change", async (e) => {
  const data = await send("PUT", "/api/config", { estimator: e.target.value });
  if (data) say(`estimator: ${data.estimator}`);
});
$("pause").addEventListener("click", async () => {
  const data = await send("POST", paused ? "/api/resume" : "/api/pause");
  if (data) say(data.paused ? "paused" : "running");
});
const jobs = new JobsView($("jobs"), { token: () => tokenInput.value, say });
$("background").addEventListener("click", async () => {
  if (await jobs.start("/api/background")) say("capturing the empty scene: keep the frame empty");
});

function setBadge(mode) {
  const badge = $("badge");
  badge.hidden = mode === "real";
  badge.textContent = mode === "sim" ? "SIMULATED" : mode === "replay" ? "REPLAY" : "";
  badge.classList.toggle("replay", mode === "replay");
}

function onHello(hello) {
  setBadge(hello.mode);
  plan.setRig(hello.rig);
  history.setRig(hello.rig);
  sensorIds = hello.rig.sensors.map((s) => s.id);
  sensorIds.slice(0, 2).forEach((id, i) => { $(`cap-${i}`).textContent = id; });
  $("estimator").value = hello.estimator;
  const frame3d = $("iframe3d");
  if (hello.viser_port) {
    const url = `${location.protocol}//${location.hostname}:${hello.viser_port}/?hideViserLogo`;
    if (frame3d.src !== url) frame3d.src = url;
    $("full3d").href = url;
    frame3d.hidden = false;
    $("no3d").hidden = true;
  } else {
    frame3d.hidden = true;
    $("full3d").hidden = true;
    $("no3d").hidden = false;
  }
}

function fmt(v, unit = " mm") {
  return v === null || v === undefined ? "–" : `${Math.round(v)}${unit}`;
}

function draw() {
  drawPending = false;
  const msg = latest;
  if (!msg) return;
  const p = msg.position;
  zones.onFrame(msg);
  plan.update(p, msg.trail_mm);
  sensorIds.slice(0, 2).forEach((id, i) => heatmaps[i].update(msg.sensors[id]));
  $("x").textContent = fmt(p.x_mm);
  $("y").textContent = fmt(p.y_mm);
  $("sigma").textContent = fmt(p.sigma_mm);
  $("status").textContent = p.paused ? "paused" : p.valid ? (p.degraded ? "degraded" : "tracking")
    : "no target";
  $("status").title = p.flags && p.flags.length ? `flags: ${p.flags.join(", ")}` : "";
  $("x").dataset.seq = String(p.seq);
  paused = p.paused;
  $("pause").textContent = paused ? "Resume" : "Pause";
  const chips = Object.entries(msg.health).map(([id, h]) => {
    const title = h.last_error ? ` title="${h.last_error.replace(/"/g, "'")}"` : "";
    return `<span class="chip ${h.state}"${title}>${id}: ${h.state}</span>`;
  });
  $("sensors").innerHTML = chips.join("");
  // a standing driver warning (e.g. the L5CX firmware on an L7CX): one line, loud
  const warnings = [...new Set(Object.values(msg.health).map((h) => h.warning).filter(Boolean))];
  $("driver-warning").textContent = warnings.join(" ");
  $("driver-warning").hidden = warnings.length === 0;
  // the server's snapshot rate over the last 2 s of its own timestamps (a page that fell
  // behind and catches up in a burst must not show a burst rate)
  while (arrivals.length && msg.server_time - arrivals[0][1] > 2) arrivals.shift();
  if (arrivals.length > 1) {
    const [s0, t0] = arrivals[0];
    const [s1, t1] = arrivals[arrivals.length - 1];
    $("fps").textContent = `${t1 > t0 ? ((s1 - s0) / (t1 - t0)).toFixed(1) : "–"} fps`;
  }
  const ageMs = Date.now() - msg.server_time * 1000;
  $("latency").textContent = `${Math.max(0, Math.round(ageMs))} ms`;
}

// What best's rig learner found about the rig, in words (/api/health "rig"), every 5 s.
async function pollRig() {
  try {
    const res = await fetch("/api/health");
    const rig = (await res.json()).rig;
    const words = rig && rig.messages ? rig.messages : [];
    $("rig").hidden = !words.length;
    $("rig").textContent = words.length ? `rig (${rig.state}): ${words.join(" · ")}` : "";
  } catch (err) {
    // the connection badge already says when the server is gone
  }
}
setInterval(pollRig, 5000);
pollRig();

function onFrame(msg) {
  latest = msg;
  arrivals.push([msg.seq, msg.server_time]);
  if (!drawPending) {
    drawPending = true;
    requestAnimationFrame(draw);
  }
}

function onState(state, code, reason) {
  const el = $("conn");
  el.classList.toggle("open", state === "open");
  el.textContent = state === "open" ? "live" : state === "connecting" ? "connecting…"
    : `reconnecting${code ? ` (${code}${reason ? `: ${reason}` : ""})` : ""}…`;
}

drawLegend($("legend"));
window.addEventListener("resize", () => {
  drawLegend($("legend"));
  plan.draw();
  heatmaps.forEach((h) => h.draw());
});
const maxHz = Number(new URLSearchParams(location.search).get("max_hz")) || null;
function onMessage(msg) {
  jobs.onMessage(msg);
  zones.onMessage(msg);
  if (msg.type === "zone") history.onZoneEvent();
}

new Live("/ws", { onHello, onFrame, onState, onMessage, maxHz }).connect();
