// Everything the dashboard says about states and reasons, in words a user understands.
// One place, so the header, the banners and the tooltips never disagree.

export function sensorName(id) {
  return `${id} sensor`;
}

function capital(text) {
  return text ? text[0].toUpperCase() + text.slice(1) : text;
}

function seconds(s) {
  if (s === null || s === undefined) return "";
  if (s < 1) return "under a second";
  return `${Math.round(s)} s`;
}

// One sensor's state, short ("not answering, retrying in 4 s") and long (the tooltip).
export function sensorState(h) {
  switch (h.state) {
    case "ok": return "delivering";
    case "starting": return "starting up";
    case "paused": return "paused";
    case "failed": return "stopped: needs attention";
    case "retrying":
      return h.retry_in_s !== null && h.retry_in_s !== undefined && h.retry_in_s > 0
        ? `not answering, retrying in ${seconds(h.retry_in_s)}` : "not answering, retrying now";
    default: return h.state;
  }
}

export function sensorDetail(id, h) {
  const lines = [`${capital(sensorName(id))}: ${sensorState(h)}.`];
  if (h.state === "ok" && typeof h.last_frame_age_s === "number") {
    lines.push(`Last frame ${Math.round(h.last_frame_age_s * 1000)} ms ago.`);
  }
  if (typeof h.frames === "number") {
    lines.push(`${h.frames} frames so far${h.errors ? `, ${h.errors} faults` : ", no faults"}.`);
  }
  if (h.last_error) lines.push(`Last fault: ${h.last_error}`);
  if (h.state === "failed") lines.push("Check the wiring and the log, then restart the service.");
  if (h.warning) lines.push(h.warning);
  return lines.join("\n");
}

const FLAG_WORDS = {
  single_sensor: "one sensor only: position less accurate",
  ambient_degraded: "strong ambient light (sunlight?): position less reliable",
  multiple_targets: "more than one object in view: following one of them",
  gated: "a sudden jump: showing the raw reading until the track confirms it",
  stale: "position from an older frame",
  no_triangle: "the two sensors' distances do not meet: no position",
  division_by_zero: "the two sensors' distances do not meet: no position",
  out_of_frame: "the target is outside the tracked area",
  no_frames: "no frames from the sensors",
  pipeline_error: "tracking failed on this frame (the server log says why)",
};

// The position line: "Tracking" / "No target in view" / why it is less good.
export function positionStatus(p, health) {
  const ids = Object.keys(health || {});
  const down = ids.filter((id) => health[id].state !== "ok");
  if (p.paused) return { text: "Paused", why: "Ranging is paused: Resume starts it again." };
  if (ids.length && down.length === ids.length) {
    return { text: "No sensor delivering",
      why: down.map((id) => `${capital(sensorName(id))}: ${sensorState(health[id])}`).join("; ") };
  }
  const why = [];
  if (down.length) {
    why.push(`one sensor only (${down.map(sensorName).join(", ")} ${
      sensorState(health[down[0]])}): position less accurate`);
  }
  for (const flag of p.flags || []) {
    const words = FLAG_WORDS[flag];
    if (words && !(flag === "single_sensor" && down.length) && !why.includes(words)) why.push(words);
  }
  if (!p.valid) return { text: "No target in view", why: why.join("; ") };
  return { text: why.length ? "Tracking, less accurate" : "Tracking", why: why.join("; ") };
}

// The connection banner, from the worker's link state.
export function linkWords(link, nowMs) {
  if (link.state === "live") return null;
  if (link.state === "stale") {
    return `No data from the tracker for ${(link.silentMs / 1000).toFixed(1)} s: the values `
      + "shown are the last ones received, not live.";
  }
  if (link.state === "connecting") {
    return link.attempt ? "Connection to the tracker lost: reconnecting now…"
      : "Connecting to the tracker…";
  }
  const left = Math.max(0, Math.ceil((link.retryAt - nowMs) / 1000));
  return `Connection to the tracker lost: the values shown are the last ones received. `
    + (left > 0 ? `Reconnecting in ${left} s.` : "Reconnecting now…");
}

export const LINK_SHORT = { live: "Live", stale: "No data", down: "Disconnected",
  connecting: "Connecting…" };

const STATUS_WORDS = {
  0: "no new reading", 1: "signal too weak", 2: "reading failed a phase check",
  3: "reading too uncertain", 4: "reading inconsistent", 5: "valid reading",
  6: "valid reading (no wrap-around check)", 7: "reading inconsistent", 8: "signal too weak",
  9: "valid reading (two targets merged)", 10: "no target seen before", 11: "reading inconsistent",
  12: "reading blurred by motion", 13: "reading inconsistent", 14: "reading filtered out",
  255: "nothing detected",
};

const REASON_WORDS = {
  used: "used for the position",
  status: "not usable",
  sigma: "too uncertain to use",
  background: "part of the empty scene (the frame or the floor)",
  outlier: "does not agree with the other zones: left out",
  out_of_frame: "points outside the tracked area",
  unused: "not needed by this estimator",
  missing: "no frame from this sensor",
};

export function zoneStatusWords(code) {
  return STATUS_WORDS[code] || `reading not usable (chip status ${code})`;
}

export function zoneReasonWords(reason) {
  return REASON_WORDS[reason] || reason;
}

// A heatmap zone's tooltip: where it is, what it read, and what the tracker made of it.
export function zoneDetail(sensorId, n, row, col, k, g) {
  const where = `${capital(sensorName(sensorId))}, zone ${k} (row ${row + 1} from the top, `
    + `column ${col + 1} from its left)`;
  const found = g.nb_target_detected[k] > 0;
  const reading = found ? `${g.distance_mm[k]} mm, ${zoneStatusWords(g.target_status[k])}`
    : "nothing detected";
  const sigma = found && g.range_sigma_mm ? ` (± ${g.range_sigma_mm[k]} mm)` : "";
  const reason = g.reasons && g.reasons[k] ? zoneReasonWords(g.reasons[k]) : "";
  return `${where}: ${reading}${sigma}${reason ? `; ${reason}` : ""}.`;
}

export function zoneStateWords(state) {
  return { occupied: "occupied", held: "held (target lost inside, waiting)", empty: "empty",
    waiting: "waiting" }[state] || state;
}
