// The settings page: every setting `PUT /api/config` accepts, built from the API's own
// schema (so a setting added on the server appears here), checked in the page as it is
// typed, and saved with the server's answer next to the field it is about. Below, the
// login (the write token) and the settings that need a restart, read-only.

import { el } from "./dom.js";
import { api, logIn, logOut, loginRequired, onAuthChange, token } from "./auth.js";

const LABELS = {
  resolution: "Zones per sensor",
  ranging_hz: "Ranging rate",
  integration_time_ms: "Integration time",
  estimator: "Estimator",
  target_radius_mm: "Target radius",
};
const UNITS = { ranging_hz: "Hz", integration_time_ms: "ms", target_radius_mm: "mm" };
const CHOICES = {
  resolution: { 16: "16 (4 × 4, up to 60 Hz)", 64: "64 (8 × 8, up to 15 Hz)" },
  estimator: { best: "best (most accurate)", paper: "paper (the paper's method)",
    "paper-program": "paper-program (the paper's program as it ran)" },
};
// what the schema cannot say: combinations the chip refuses (the server checks them too)
const RULES = [
  (v) => (Number(v.resolution) === 64 && Number(v.ranging_hz) > 15
    ? ["ranging_hz", "at 8 × 8 zones the chip ranges at most 15 Hz"] : null),
];

function plainSchema(prop) { // ConfigPatch fields are "X or null": keep the X
  const options = prop.anyOf || [prop];
  return { ...options.find((o) => o.type !== "null"), description: prop.description };
}

export function problemWith(schema, raw) {
  if (raw === "" || raw === null || raw === undefined) return "needs a value";
  if (schema.enum) return schema.enum.map(String).includes(String(raw)) ? null
    : `choose one of ${schema.enum.join(", ")}`;
  if (schema.type === "integer" || schema.type === "number") {
    const v = Number(raw);
    if (!Number.isFinite(v)) return "must be a number";
    if (schema.type === "integer" && !Number.isInteger(v)) return "must be a whole number";
    if (schema.minimum !== undefined && v < schema.minimum) return `at least ${schema.minimum}`;
    if (schema.exclusiveMinimum !== undefined && v <= schema.exclusiveMinimum) {
      return `more than ${schema.exclusiveMinimum}`;
    }
    if (schema.maximum !== undefined && v > schema.maximum) return `at most ${schema.maximum}`;
  }
  return null;
}

export class SettingsView {
  constructor(panel, { onSaved = () => {} } = {}) {
    this.panel = panel;
    this.onSaved = onSaved;
    this.fields = new Map(); // name -> { schema, input, error }
    this.current = {};
    this.loaded = false;
    this.build();
    onAuthChange(() => this.renderLogin());
  }

  build() {
    this.form = el("form", { class: "settings-form", novalidate: "" });
    this.form.addEventListener("submit", (e) => { e.preventDefault(); this.save(); });
    this.status = el("p", { class: "form-status", role: "status", id: "settings-status" });
    this.saveButton = el("button", { type: "submit", id: "settings-save" }, "Save");
    this.resetButton = el("button", { type: "button", onclick: () => this.fill() }, "Undo changes");
    this.restartList = el("dl", { class: "restart-list" });
    this.loginBox = el("div", { class: "login-box", id: "login-box" });
    this.panel.append(
      el("h2", {}, "Settings"),
      el("p", { class: "hint" }, "These apply at once, without a restart. The server checks "
        + "every change again; a refused one leaves the running settings as they were."),
      this.form,
      this.status,
      el("h2", {}, "Write token"),
      this.loginBox,
      el("details", { class: "restart" }, el("summary", {}, "Settings that need a restart"),
        el("p", { class: "hint" }, "Change these in the configuration file (tof-tracker "
          + "config show says which one) or the environment, then restart the service."),
        this.restartList));
    this.renderLogin();
  }

  async load() {
    const [spec, config] = await Promise.all([
      fetch("/openapi.json").then((r) => r.json()),
      fetch("/api/config").then((r) => r.json())]);
    const op = Object.values(spec.paths["/api/config"] || {}).find(
      (o) => o.operationId === "updateConfig");
    const schema = op.requestBody.content["application/json"].schema;
    this.current = config;
    if (!this.loaded) this.buildFields(schema.properties || {});
    this.loaded = true;
    this.fill();
    this.renderRestart(config, schema.properties || {});
  }

  buildFields(props) {
    const actions = el("div", { class: "form-actions" }, this.saveButton, this.resetButton);
    for (const [name, prop] of Object.entries(props)) {
      const schema = plainSchema(prop);
      const id = `setting-${name}`;
      let input;
      if (schema.enum) {
        input = el("select", { id, name },
          ...schema.enum.map((v) => el("option", { value: String(v) },
            (CHOICES[name] && CHOICES[name][v]) || String(v))));
      } else {
        const attrs = { id, name, type: "number", inputmode: "decimal" };
        if (schema.minimum !== undefined) attrs.min = String(schema.minimum);
        if (schema.maximum !== undefined) attrs.max = String(schema.maximum);
        attrs.step = schema.type === "integer" ? "1" : "any";
        input = el("input", attrs);
      }
      const error = el("span", { class: "field-error", id: `${id}-error`, "aria-live": "polite" });
      input.setAttribute("aria-describedby", `${id}-error ${id}-hint`);
      input.addEventListener("input", () => this.validate());
      input.addEventListener("change", () => this.validate());
      const label = LABELS[name] || schema.title || name;
      this.form.append(el("div", { class: "field", "data-field": name },
        el("label", { for: id }, label),
        el("div", { class: "field-input" }, input, el("span", { class: "unit" }, UNITS[name] || "")),
        error,
        el("p", { class: "hint", id: `${id}-hint` }, schema.description || "")));
      this.fields.set(name, { schema, input, error });
    }
    this.form.append(actions); // inside the form: Enter in a field saves too
  }

  fill() {
    for (const [name, f] of this.fields) {
      const v = this.current[name];
      f.input.value = v === null || v === undefined ? "" : String(v);
      f.error.textContent = "";
    }
    this.validate();
    this.say("");
  }

  values() {
    const out = {};
    for (const [name, f] of this.fields) out[name] = f.input.value;
    return out;
  }

  validate() {
    const values = this.values();
    const problems = {};
    for (const [name, f] of this.fields) {
      const problem = problemWith(f.schema, values[name]);
      if (problem) problems[name] = problem;
    }
    for (const rule of RULES) {
      const hit = rule(values);
      if (hit && !problems[hit[0]]) problems[hit[0]] = hit[1];
    }
    for (const [name, f] of this.fields) this.showError(name, problems[name] || "", "page");
    this.saveButton.disabled = Object.keys(problems).length > 0 || !this.changes().length;
    return problems;
  }

  showError(name, text, source) {
    const f = this.fields.get(name);
    if (!f) return false;
    f.error.textContent = text;
    f.error.dataset.source = text ? source : "";
    f.input.setAttribute("aria-invalid", text ? "true" : "false");
    return true;
  }

  changes() {
    const out = [];
    for (const [name, f] of this.fields) {
      if (String(this.current[name]) !== f.input.value) out.push(name);
    }
    return out;
  }

  say(text, isError = false) {
    this.status.textContent = text;
    this.status.classList.toggle("error", isError);
  }

  async save() {
    if (Object.keys(this.validate()).length) return;
    const patch = {};
    for (const name of this.changes()) {
      const f = this.fields.get(name);
      patch[name] = f.schema.enum && typeof f.schema.enum[0] === "string" ? f.input.value
        : Number(f.input.value);
    }
    if (!Object.keys(patch).length) return;
    this.saveButton.disabled = true;
    this.say("saving…");
    const res = await api("PUT", "/api/config", patch);
    if (res.ok) {
      this.current = res.data;
      this.fill();
      this.say(`saved: ${Object.entries(patch).map(([k, v]) => `${LABELS[k] || k} ${v}`
      ).join(", ")}`);
      this.onSaved(res.data);
      return;
    }
    let placed = false;
    for (const [name, text] of Object.entries(res.fields)) {
      placed = this.showError(name, text, "server") || placed;
    }
    this.saveButton.disabled = false;
    this.say(res.status === 401 ? "not saved: log in with the write token first (below)"
      : `not saved: ${res.detail}${placed ? "" : ""}`, true);
  }

  renderRestart(config, live) {
    const rows = Object.entries(config).filter(([k]) => !(k in live)).sort(([a], [b]) => a.localeCompare(b));
    this.restartList.replaceChildren(...rows.flatMap(([k, v]) => [el("dt", {}, k),
      el("dd", {}, typeof v === "object" && v !== null ? JSON.stringify(v) : String(v))]));
  }

  renderLogin() {
    const required = loginRequired();
    const box = this.loginBox;
    if (required === false) {
      box.replaceChildren(el("p", { class: "hint" }, "This server needs no token: anyone on "
        + "the network can change settings (set auth_token in the configuration to require one)."));
      return;
    }
    if (token()) {
      box.replaceChildren(el("p", {}, "Logged in: changes are allowed until this browser tab is "
        + "closed. "), el("button", { type: "button", id: "logout", onclick: () => logOut() },
        "Log out"));
      return;
    }
    const input = el("input", { type: "password", id: "token-input", autocomplete: "current-password",
      "aria-label": "write token", placeholder: "the server's auth_token" });
    const message = el("span", { class: "field-error", id: "login-error", role: "status" });
    const user = el("input", { type: "text", autocomplete: "username", value: "tof-tracker",
      hidden: "", "aria-hidden": "true" }); // password managers want a user name
    const form = el("form", { class: "login-form" }, user, input,
      el("button", { type: "submit", id: "login-submit" }, "Log in"), message);
    form.addEventListener("submit", async (e) => {
      e.preventDefault();
      const out = await logIn(input.value.trim());
      message.textContent = out.ok ? "" : out.message;
    });
    box.replaceChildren(el("p", { class: "hint" }, "Changes need the server's write token. It "
      + "is remembered until this browser tab is closed."), form);
  }
}
