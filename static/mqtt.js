// MQTT status line in the header: polls /api/health (the WebSocket does not carry it).

const POLL_MS = 5000;
const LABELS = {
  connected: "connected", connecting: "connecting…", reconnecting: "reconnecting…",
  unreachable: "broker unreachable", auth_failed: "login refused", tls_failed: "TLS failed",
  stopped: "stopped",
};

function show(el, mqtt) {
  if (!mqtt || !mqtt.enabled) {
    el.hidden = true;
    return;
  }
  el.hidden = false;
  el.dataset.state = mqtt.state;
  el.className = `mqtt ${mqtt.state === "connected" ? "ok" : mqtt.state.endsWith("ing") ? "warn" : "bad"}`;
  el.textContent = `MQTT: ${LABELS[mqtt.state] || mqtt.state}`;
  el.title = [`broker ${mqtt.broker}${mqtt.tls ? " (TLS)" : ""}`, `topics ${mqtt.topic_root}/…`,
    mqtt.last_error ? `last error: ${mqtt.last_error}` : "",
    mqtt.retry_in_s != null ? `next attempt in ${Math.round(mqtt.retry_in_s)} s` : "",
  ].filter(Boolean).join("\n");
}

async function poll(el) {
  try {
    const res = await fetch("/api/health", { cache: "no-store" });
    const mqtt = (await res.json()).mqtt;
    show(el, mqtt);
    if (mqtt && !mqtt.enabled) return; // off until the service restarts with mqtt.host set
  } catch (err) {
    // the WebSocket status already says the server is unreachable
  }
  setTimeout(() => poll(el), POLL_MS);
}

const el = document.getElementById("mqtt");
if (el) poll(el);
