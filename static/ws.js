// The page's side of the live connection (static/live-worker.js holds the WebSocket).
//
// Frames are drawn at the display's pace: on each animation frame the page draws the
// newest frame it holds. The worker hands over one frame at a time (the next once this one
// has arrived) and keeps only the newest meanwhile. So a busy page skips frames but never shows old ones as live, and memory
// never grows. `stats()` gives what the page itself measured (frames drawn per second,
// the age of the drawn frame), for the header and the tests.

const WINDOW_MS = 2000;

export class Live {
  constructor(path, { onHello, onFrame, onLink, onMessage, maxHz = null } = {}) {
    this.onHello = onHello || (() => {});
    this.onFrame = onFrame || (() => {}); // (msg, info) once per animation frame at most
    this.onLink = onLink || (() => {});
    this.onMessage = onMessage || (() => {});
    this.pending = null;
    this.drawn = [];      // [epoch ms drawn, age ms] over the last WINDOW_MS
    this.skipped = 0;
    this.lastAgeMs = null;
    this.worker = new Worker("/static/live-worker.js");
    this.worker.onmessage = (event) => this.receive(event.data);
    this.worker.postMessage({ kind: "start", path, maxHz });
    this.worker.postMessage({ kind: "want" });
    this.tick = this.tick.bind(this);
    requestAnimationFrame(this.tick);
    document.addEventListener("visibilitychange", () => {
      if (!document.hidden) this.worker.postMessage({ kind: "reconnect" });
    });
    window.addEventListener("online", () => this.worker.postMessage({ kind: "reconnect" }));
  }

  receive(data) {
    if (data.kind === "frame") { // keep the newest and ask for the next at once: while the
      this.pending = data;       // display does not draw (a busy GPU), frames are replaced
      this.worker.postMessage({ kind: "want" }); // here, one at a time, never queued
    }
    else if (data.kind === "hello") this.onHello(data.msg);
    else if (data.kind === "event") this.onMessage(data.msg);
    else if (data.kind === "link") this.onLink(data);
  }

  tick() {
    requestAnimationFrame(this.tick);
    const frame = this.pending;
    if (frame === null) return;
    this.pending = null;
    this.onFrame(frame.msg);
    const at = performance.timeOrigin + performance.now();
    // from the sensor frame's read on the server to its drawing here: the server's own
    // share (it measures it on its clock) plus the time since it arrived in this page
    const pageMs = at - frame.arrivedAt;
    const serverMs = frame.msg.server_latency_ms;
    this.lastAgeMs = pageMs + (typeof serverMs === "number" ? serverMs : 0);
    this.skipped = frame.skipped;
    this.drawn.push([at, this.lastAgeMs, pageMs]);
    while (this.drawn.length && at - this.drawn[0][0] > WINDOW_MS) this.drawn.shift();
  }

  stats() {
    const at = performance.timeOrigin + performance.now();
    const recent = this.drawn.filter(([t]) => at - t <= WINDOW_MS);
    return {
      drawnPerS: recent.length / (WINDOW_MS / 1000),
      ageMs: this.lastAgeMs,
      maxAgeMs: recent.length ? Math.max(...recent.map((d) => d[1])) : null,
      pageMs: recent.length ? recent[recent.length - 1][2] : null,
      skipped: this.skipped,
    };
  }
}
