// Colours for the canvases, from the stylesheet's variables, so drawings follow the light or
// dark theme the system asks for (prefers-color-scheme) and change with it live.

let cached = null;
const listeners = [];

const NAMES = ["fg", "muted", "bg", "panel", "ok", "warn", "bad", "accent", "plan-floor",
  "plan-grid", "plan-board", "plan-open", "plan-fov", "plan-fov-line", "plan-sensor",
  "plan-target", "plan-trail", "heat-empty", "heat-cross", "heat-used", "axis"];

export function palette() {
  if (cached === null) {
    const style = getComputedStyle(document.documentElement);
    cached = {};
    for (const name of NAMES) cached[name] = style.getPropertyValue(`--${name}`).trim();
  }
  return cached;
}

// Call `redraw` whenever the theme changes.
export function onThemeChange(redraw) {
  listeners.push(redraw);
}

export function isDark() {
  return window.matchMedia("(prefers-color-scheme: dark)").matches;
}

window.matchMedia("(prefers-color-scheme: dark)").addEventListener("change", () => {
  cached = null;
  for (const redraw of listeners) redraw();
});
