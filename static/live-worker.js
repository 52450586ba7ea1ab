// The dashboard's WebSocket, off the page's main thread (a classic Worker: no imports).
//
// Why a worker: the page's main thread also runs everything else (an embedded 3D view with
// software WebGL can keep it busy for hundreds of milliseconds at a time). Messages that
// wait for a busy main thread queue up, and a page that then handles them in order shows
// the past as live: the issue measured 2-23 s. Here each message is read as it arrives,
// only the newest frame is kept, and the page is handed one frame at a time, when it asks
// (it asks again as soon as one has arrived): frames can be skipped, never queued.
//
// To the page: {kind: "hello"|"event"|"frame"|"link", ...}
//   link: {state: "connecting"|"live"|"stale"|"down", silentMs, retryAt, attempt, reason}
// From the page: {kind: "start", path, maxHz}, {kind: "want"} (send the next newer frame),
//   {kind: "reconnect"} (now, e.g. the tab became visible again).

const BACKOFF_FIRST_MS = 250;
const BACKOFF_MAX_MS = 3000; // a restarted server is found again within 3 s
const STALE_MIN_MS = 700;    // no message this long: the data on screen is not live
const CHECK_MS = 100;

let path = "/ws";
let maxHz = null;
let socket = null;
let attempt = 0;
let retryTimer = null;
let state = "connecting";
let lastMessageAt = 0;
const gaps = [];            // recent gaps between messages, ms (their median sets "stale")
let latest = null;          // newest frame not yet handed over
let wanted = false;         // the page asked for a frame and has not got one since

const now = () => performance.timeOrigin + performance.now(); // ms, comparable across threads

function setLink(next, extra = {}) {
  state = next;
  postMessage({ kind: "link", state: next, attempt, ...extra });
}

function staleAfterMs() {
  if (gaps.length < 3) return 1600; // until the pace is known: a 1 s heartbeat is normal
  const sorted = [...gaps].sort((a, b) => a - b);
  return Math.max(STALE_MIN_MS, 1.6 * sorted[Math.floor(sorted.length / 2)]);
}

function deliver() {
  if (!wanted || latest === null) return;
  wanted = false;
  const frame = latest;
  latest = null;
  postMessage({ kind: "frame", msg: frame.msg, arrivedAt: frame.arrivedAt,
    skipped: frame.skipped });
}

function connect() {
  clearTimeout(retryTimer);
  retryTimer = null;
  const url = new URL(path, self.location.href);
  url.protocol = url.protocol === "https:" ? "wss:" : "ws:";
  setLink("connecting");
  let ws;
  try {
    ws = new WebSocket(url.href);
  } catch (err) {
    scheduleRetry(String(err));
    return;
  }
  socket = ws;
  let skipped = 0;
  ws.onopen = () => {
    attempt = 0;
    gaps.length = 0;
    lastMessageAt = now();
    if (maxHz) ws.send(JSON.stringify({ type: "subscribe", max_hz: maxHz }));
  };
  ws.onmessage = (event) => {
    const at = now();
    if (lastMessageAt) {
      gaps.push(at - lastMessageAt);
      if (gaps.length > 9) gaps.shift();
    }
    lastMessageAt = at;
    let msg;
    try { msg = JSON.parse(event.data); } catch { return; }
    if (state !== "live") setLink("live");
    if (msg.type === "frame") {
      if (latest !== null) skipped += 1; // replaced before the page took it
      latest = { msg, arrivedAt: at, skipped };
      deliver();
    } else if (msg.type === "hello") {
      postMessage({ kind: "hello", msg });
    } else {
      postMessage({ kind: "event", msg }); // job, zone, zones, rig ...: rare, all kept
    }
  };
  ws.onclose = (event) => {
    if (socket !== ws) return;
    socket = null;
    scheduleRetry(event.reason || "");
  };
  ws.onerror = () => ws.close();
}

function scheduleRetry(reason) {
  attempt += 1;
  const base = Math.min(BACKOFF_MAX_MS, BACKOFF_FIRST_MS * 2 ** (attempt - 1));
  const delay = Math.round(base * (0.8 + 0.4 * Math.random())); // spread reconnects out
  setLink("down", { retryAt: now() + delay, reason });
  retryTimer = setTimeout(connect, delay);
}

setInterval(() => {
  if (socket === null || socket.readyState !== WebSocket.OPEN || !lastMessageAt) return;
  const silent = now() - lastMessageAt;
  if (state === "live" && silent > staleAfterMs()) setLink("stale", { silentMs: silent });
  else if (state === "stale") postMessage({ kind: "link", state: "stale", attempt,
    silentMs: silent });
}, CHECK_MS);

onmessage = (event) => {
  const cmd = event.data || {};
  if (cmd.kind === "start") {
    path = cmd.path || path;
    maxHz = cmd.maxHz || null;
    connect();
  } else if (cmd.kind === "want") {
    wanted = true;
    deliver();
  } else if (cmd.kind === "reconnect" && socket === null) {
    attempt = Math.max(0, attempt - 1);
    connect();
  }
};
