// /api/health polled every few seconds while the page is visible, handed to the views that
// need what the WebSocket does not carry (MQTT, the rig learner's words, the recording,
// the 3D view's viewers). One poller, however many views.

const POLL_MS = 5000;

export class HealthPoller {
  constructor() {
    this.listeners = [];
    this.latest = null;
    this.timer = null;
  }

  onHealth(fn) {
    this.listeners.push(fn);
    if (this.latest) fn(this.latest);
  }

  start() {
    this.poll();
    document.addEventListener("visibilitychange", () => { if (!document.hidden) this.poll(); });
  }

  async poll() {
    clearTimeout(this.timer);
    try {
      const res = await fetch("/api/health", { cache: "no-store" });
      this.latest = await res.json();
      for (const fn of this.listeners) fn(this.latest);
    } catch {
      // the connection banner already says the server is unreachable
    }
    this.timer = setTimeout(() => { if (!document.hidden) this.poll(); }, POLL_MS);
  }
}
