// WebSocket connection that reconnects by itself (exponential backoff, 0.5 s to 10 s).

export class Live {
  constructor(path, { onHello, onFrame, onState, onMessage, maxHz = null } = {}) {
    this.path = path;
    this.onHello = onHello || (() => {});
    this.onFrame = onFrame || (() => {});
    this.onState = onState || (() => {});
    this.onMessage = onMessage || (() => {}); // every other type (job, zone, zones, ...)
    this.maxHz = maxHz;
    this.delayMs = 500;
    this.socket = null;
    this.closedByUs = false;
  }

  url() {
    const scheme = location.protocol === "https:" ? "wss:" : "ws:";
    return `${scheme}//${location.host}${this.path}`;
  }

  connect() {
    this.onState("connecting");
    const socket = new WebSocket(this.url());
    this.socket = socket;
    socket.onopen = () => {
      this.delayMs = 500;
      this.onState("open");
      if (this.maxHz) socket.send(JSON.stringify({ type: "subscribe", max_hz: this.maxHz }));
    };
    socket.onmessage = (event) => {
      let msg;
      try { msg = JSON.parse(event.data); } catch { return; }
      if (msg.type === "hello") this.onHello(msg);
      else if (msg.type === "frame") this.onFrame(msg);
      else this.onMessage(msg);
    };
    socket.onclose = (event) => {
      this.socket = null;
      if (this.closedByUs) return;
      this.onState("closed", event.code, event.reason);
      setTimeout(() => this.connect(), this.delayMs);
      this.delayMs = Math.min(this.delayMs * 2, 10000);
    };
    socket.onerror = () => socket.close();
  }

  close() {
    this.closedByUs = true;
    if (this.socket) this.socket.close();
  }
}
