// Dashboard wiring: the live connection in, the pages out (live view, zones, history,
// recordings, calibration, settings), buttons to the REST API.

import { Live } from "./ws.js";
import { Heatmap, drawLegend } from "./heatmap.js";
import { FloorPlan } from "./floorplan.js";
import { ZoneEditor } from "./zones.js";
import { HistoryView } from "./history.js";
import { JobsView } from "./jobs.js";
import { Tabs } from "./tabs.js";
import { View3D } from "./view3d.js";
import { HealthPoller } from "./health.js";
import { SettingsView } from "./settings.js";
import { RecordingsView } from "./recordings.js";
import { ReplayView } from "./replay.js";
import { CalibrationWizard } from "./calibrate.js";
import { api, onAuthChange, loginRequired, refresh as refreshAuth, token } from "./auth.js";
import { onThemeChange } from "./theme.js";
import { showMqtt } from "./mqtt.js";
import { LINK_SHORT, linkWords, positionStatus, sensorDetail, sensorName, sensorState } from "./words.js";

const $ = (id) => document.getElementById(id);
const tabs = new Tabs($("tabs"), {
  live: $("page-live"), zones: $("page-zones"), history: $("page-history"),
  recordings: $("page-recordings"), calibrate: $("page-calibrate"), settings: $("page-settings"),
});
const plan = new FloorPlan($("floorplan"));
const zonePlan = new FloorPlan($("zone-plan"));
const heatmaps = [new Heatmap($("heat-0"), $("tooltip")), new Heatmap($("heat-1"), $("tooltip"))];
const health = new HealthPoller();
const history = new HistoryView($("history-panel"), FloorPlan);
history.visible = () => tabs.current === "history"; // no queries for a page out of sight
const zones = new ZoneEditor(zonePlan, $("zones-panel"), { token,
  onZones: (list) => history.setZones(list) });
plan.overlays.push({ draw: (ctx, view) => zones.draw(ctx, view) }); // zones on the live plan too
const jobs = new JobsView($("jobs"), { kinds: ["background"], say });
const recordings = new RecordingsView($("recordings-panel"));
const settings = new SettingsView($("settings-panel"), { onSaved: (config) => {
  $("estimator").value = config.estimator;
} });
const replay = new ReplayView($("replay-panel"));
const wizard = new CalibrationWizard($("wizard-panel"), new FloorPlan($("calib-plan")));
const view3d = new View3D({ panel: $("view3d-panel"), toggle: $("toggle3d"), frame: $("iframe3d"),
  popout: $("full3d"), note: $("no3d"), softNote: $("soft3d"), hint: $("hint3d") });

let sensorIds = [];
let latest = null;
let link = { state: "connecting", attempt: 0 };
let paused = false;

function say(text, isError = false) {
  const el = $("message");
  el.textContent = text;
  el.classList.toggle("error", isError);
}

// -- controls ------------------------------------------------------------------------------

$("estimator").addEventListener("change", async (e) => {
  const res = await api("PUT", "/api/config", { estimator: e.target.value });
  if (res.ok) say(`estimator: ${res.data.estimator}`);
  else say(`estimator not changed: ${res.detail}`, true);
});
$("pause").addEventListener("click", async () => {
  const res = await api("POST", paused ? "/api/resume" : "/api/pause");
  if (res.ok) say(res.data.paused ? "paused" : "running");
  else say(`not changed: ${res.detail}`, true);
});
$("background").addEventListener("click", async () => {
  if (await jobs.start("/api/background")) say("capturing the empty scene: keep the frame empty");
});
$("login").addEventListener("click", () => {
  location.hash = "settings";
  setTimeout(() => { const input = $("token-input"); if (input) input.focus(); }, 50);
});
window.addEventListener("login-needed", () => {
  $("login").hidden = false;
  $("login").classList.add("attention");
});
onAuthChange(({ required, loggedIn }) => {
  $("login").hidden = !required;
  $("login").textContent = loggedIn ? "Logged in" : "Log in";
  $("login").classList.toggle("attention", Boolean(required && !loggedIn));
});

// -- hello, frames, events -----------------------------------------------------------------

function setBadge(mode) {
  const badge = $("badge");
  badge.hidden = mode === "real";
  badge.textContent = mode === "sim" ? "SIMULATED" : mode === "replay" ? "REPLAY" : "";
  badge.title = mode === "sim" ? "positions come from the simulator, not from real sensors"
    : mode === "replay" ? "playing a recording, not live sensors" : "";
  badge.classList.toggle("replay", mode === "replay");
}

function setRig(rig) {
  for (const p of [plan, zonePlan]) p.setRig(rig);
  history.setRig(rig);
  wizard.setRig(rig);
  sensorIds = rig.sensors.map((s) => s.id);
  sensorIds.slice(0, 2).forEach((id, i) => { $(`cap-${i}`).textContent = sensorName(id); });
}

function onHello(hello) {
  setBadge(hello.mode);
  document.body.dataset.mode = hello.mode;
  setRig(hello.rig);
  $("estimator").value = hello.estimator;
  view3d.setPort(hello.viser_port);
  if (hello.mode === "replay") replay.start(() => tabs.current === "live");
}

function fmt(v, unit = " mm") {
  return v === null || v === undefined ? "–" : `${Math.round(v)}${unit}`;
}

function renderChips(msg) {
  const live = link.state === "live";
  $("sensors").replaceChildren(...Object.entries(msg ? msg.health : {}).map(([id, h]) => {
    const chip = document.createElement("span");
    chip.className = `chip ${live ? h.state : "unknown"}`;
    chip.dataset.sensor = id;
    chip.dataset.state = live ? h.state : "unknown";
    chip.textContent = `${sensorName(id)}: ${live ? sensorState(h) : "no connection"}`;
    chip.title = live ? sensorDetail(id, h) : "No live data from the tracker: this sensor's "
      + "state is unknown.";
    return chip;
  }));
}

function renderWarnings(msg) {
  const warnings = [...new Set(Object.values(msg.health).map((h) => h.warning).filter(Boolean))];
  $("driver-warning").textContent = warnings.join(" ");
  $("driver-warning").hidden = warnings.length === 0;
}

function draw(msg) {
  latest = msg;
  const p = msg.position;
  zones.onFrame(msg);
  renderChips(msg);
  renderWarnings(msg);
  paused = p.paused;
  $("pause").textContent = paused ? "Resume" : "Pause";
  if (tabs.current === "live") {
    plan.update(p, msg.trail_mm);
    sensorIds.slice(0, 2).forEach((id, i) => heatmaps[i].update(msg.sensors[id]));
    $("x").textContent = fmt(p.x_mm);
    $("y").textContent = fmt(p.y_mm);
    $("sigma").textContent = fmt(p.sigma_mm);
    const status = positionStatus(p, msg.health);
    $("status").textContent = status.text;
    $("status-why").textContent = status.why ? `${status.why[0].toUpperCase()}${status.why.slice(1)}.`
      : "";
    $("status-why").hidden = !status.why;
    $("x").dataset.seq = String(p.seq);
    if (document.activeElement !== $("estimator")) $("estimator").value = p.estimator;
  } else if (tabs.current === "zones") {
    zonePlan.update(p, msg.trail_mm);
  } else if (tabs.current === "calibrate") {
    wizard.onFrame(msg);
  }
}

function onMessage(msg) {
  jobs.onMessage(msg);
  recordings.onMessage(msg);
  wizard.onMessage(msg);
  zones.onMessage(msg);
  if (msg.type === "zone") history.onZoneEvent();
  if (msg.type === "rig") setRig(msg.rig);
}

function onLink(next) {
  link = next;
  const state = next.state === "connecting" && next.attempt ? "down" : next.state;
  document.body.dataset.link = state;
  $("conn").textContent = LINK_SHORT[state] || state;
  if (state !== "live") { // the last values stay, greyed; the status says they are not live
    $("status").textContent = "Not live";
    $("status-why").hidden = true;
  }
  renderBanner();
  if (latest) renderChips(latest);
}

function renderBanner() {
  const text = linkWords(link, performance.timeOrigin + performance.now());
  $("banner").hidden = !text;
  if (text) $("banner").textContent = text;
}
setInterval(() => { if (link.state === "down") renderBanner(); }, 250); // the countdown

// -- what the page itself measures ---------------------------------------------------------

const live = new Live("/ws", { onHello, onFrame: draw, onLink, onMessage,
  maxHz: Number(new URLSearchParams(location.search).get("max_hz")) || null });
setInterval(() => {
  const s = live.stats();
  // only while frames arrive: a stale or lost link has no current latency to show
  const server = link.state === "live" && latest && typeof latest.server_latency_ms === "number"
    ? latest.server_latency_ms : null;
  $("fps").textContent = `${s.drawnPerS.toFixed(1)} fps`;
  $("fps").title = `frames this page drew per second (measured here); ${s.skipped} frames `
    + "skipped so far because a newer one had arrived";
  $("latency").textContent = server === null ? "server latency – ms"
    : `server latency ${Math.round(server)} ms`;
  $("latency").title = "measured by the server on its own clock: from reading the newest "
    + `sensor frame to sending it${s.ageMs !== null ? `; drawn here ${Math.round(s.ageMs)} ms `
      + "after it was read" : ""}`;
}, 500);

// -- pages ---------------------------------------------------------------------------------

tabs.onShow((name) => {
  view3d.setTabShown(name === "live");
  if (name === "settings") settings.load();
  if (name === "recordings") recordings.refresh();
  if (name === "history") history.refresh();
  if (name === "calibrate") wizard.show();
  const redraw = { live: () => { plan.draw(); heatmaps.forEach((h) => h.draw()); },
    zones: () => zonePlan.draw() }[name];
  if (redraw) requestAnimationFrame(redraw);
  if (latest) requestAnimationFrame(() => draw(latest));
});

health.onHealth((h) => {
  const rig = h.rig;
  const words = rig && rig.messages ? rig.messages : [];
  $("rig").hidden = !words.length;
  $("rig").textContent = words.length ? `Rig (${rig.state}): ${words.join(" · ")}` : "";
  showMqtt($("mqtt"), h.mqtt);
});

function redrawAll() {
  drawLegend($("legend"));
  plan.draw();
  zonePlan.draw();
  heatmaps.forEach((h) => h.draw());
  wizard.draw();
}
window.addEventListener("resize", redrawAll);
onThemeChange(redrawAll);
drawLegend($("legend"));
tabs.start();
health.start();
refreshAuth().then(() => { if (loginRequired() === false) $("login").hidden = true; });

window.tofTracker = { plan, zonePlan, zones, history, live, view3d, tabs, settings, wizard,
  recordings, replay }; // for scripts and the browser tests
