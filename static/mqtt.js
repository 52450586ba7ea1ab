// The MQTT line in the header, from /api/health's `mqtt` (the WebSocket does not carry it;
// static/health.js polls health for every view that needs it).

const LABELS = {
  connected: "connected", connecting: "connecting…", reconnecting: "reconnecting…",
  unreachable: "broker unreachable", auth_failed: "login refused", tls_failed: "TLS failed",
  stopped: "stopped",
};

export function showMqtt(el, mqtt) {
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
