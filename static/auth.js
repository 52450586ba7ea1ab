// The write token as a login: checked against the server (GET /api/auth) before it is kept,
// kept for this browser tab only (sessionStorage: closing the tab logs out), sent as
// `Authorization: Bearer ...` by `api()`. A write refused with 401 opens the login.

const KEY = "tof-tracker-token";
const listeners = [];
let required = null; // unknown until the server says

export function token() {
  return sessionStorage.getItem(KEY) || "";
}

export function loginRequired() {
  return required;
}

export function onAuthChange(fn) {
  listeners.push(fn);
}

function changed() {
  for (const fn of listeners) fn({ required, loggedIn: Boolean(token()) });
}

export function headers(extra = {}) {
  const out = { ...extra };
  if (token()) out.Authorization = `Bearer ${token()}`;
  return out;
}

// Ask the server whether writes need a token and whether `candidate` is right.
export async function check(candidate = token()) {
  const res = await fetch("/api/auth", { headers: candidate
    ? { Authorization: `Bearer ${candidate}` } : {} });
  const body = await res.json();
  required = body.required;
  return body;
}

export async function logIn(candidate) {
  const body = await check(candidate);
  if (!body.accepted) return { ok: false, message: "the server refused this token" };
  if (body.required) sessionStorage.setItem(KEY, candidate);
  changed();
  return { ok: true, message: body.required ? "logged in until this tab is closed"
    : "this server needs no token" };
}

export function logOut() {
  sessionStorage.removeItem(KEY);
  changed();
}

export async function refresh() {
  try {
    const body = await check();
    if (!body.accepted && token()) sessionStorage.removeItem(KEY); // token changed on the server
  } catch {
    return; // offline: keep what we have
  }
  changed();
}

// One request to the API: {ok, status, data, detail, fields}. `detail` is the server's own
// sentence (ErrorBody), `fields` its per-field problems (422).
export async function api(method, path, body) {
  let res;
  try {
    res = await fetch(path, { method, headers: headers({ "Content-Type": "application/json" }),
      body: body === undefined ? undefined : JSON.stringify(body) });
  } catch (err) {
    return { ok: false, status: 0, data: null, fields: {},
      detail: "the tracker is not reachable (no connection)" };
  }
  const data = res.status === 204 ? null : await res.json().catch(() => null);
  if (res.status === 401) {
    sessionStorage.removeItem(KEY);
    changed();
    window.dispatchEvent(new CustomEvent("login-needed", { detail: data && data.detail }));
  }
  return { ok: res.ok, status: res.status, data, fields: (data && data.fields) || {},
    detail: res.ok ? "" : (data && data.detail) || res.statusText, job: data && data.job };
}
