// The 3D view (viser, on its own port) embedded only when asked for, and only while seen.
//
// A 3D view drawn in software (no usable GPU) can take most of a small machine's time, and
// the page's own drawing with it. So it is not loaded until the user opens it; and once
// open, it is unloaded (about:blank: its connection closes and the server stops drawing
// for it) whenever it cannot be seen: its page is not the current tab, the browser tab is
// hidden, or it is scrolled off-screen for more than a moment. Coming back loads it again.
// Drawn by the CPU (no usable GPU), it is embedded at half resolution.
// `frame.dataset.state`: "closed", "loaded" or "unloaded" (open but not drawing).

import { isDark, onThemeChange } from "./theme.js";

const OFFSCREEN_GRACE_MS = 1500; // scrolling past it briefly does not reload it
const SOFTWARE_DPR = 0.5;        // a quarter of the pixels when WebGL is drawn by the CPU
const SOFTWARE_RENDERERS = /swiftshader|llvmpipe|softpipe|software|basic render/i;

// True when this browser draws WebGL on the CPU (no usable GPU): each 3D frame then costs
// the whole machine (the page's own drawing waits for it), so the embedded view is drawn
// at half resolution; "open in its own window" stays at full resolution.
export function softwareWebGL() {
  try {
    const gl = document.createElement("canvas").getContext("webgl");
    if (!gl) return true;
    const info = gl.getExtension("WEBGL_debug_renderer_info");
    const name = info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER);
    gl.getExtension("WEBGL_lose_context")?.loseContext();
    return SOFTWARE_RENDERERS.test(String(name));
  } catch {
    return true;
  }
}

export class View3D {
  constructor({ panel, toggle, frame, popout, note, softNote, hint }) {
    this.panel = panel;
    this.toggle = toggle;
    this.frame = frame;
    this.popout = popout;
    this.note = note;
    this.url = null;
    this.open = sessionStorage.getItem("tof-tracker-3d") === "open";
    this.onScreen = false;
    this.tabShown = true;
    this.timer = null;
    this.software = softwareWebGL();
    panel.dataset.software = String(this.software);
    this.softNote = softNote;
    this.hint = hint;
    toggle.addEventListener("click", () => this.setOpen(!this.open));
    new IntersectionObserver((entries) => {
      this.onScreen = entries[entries.length - 1].isIntersecting;
      this.update();
    }).observe(frame);
    document.addEventListener("visibilitychange", () => this.update());
    onThemeChange(() => this.update());
    this.setState("closed");
  }

  // From the hello: the viser port, or null when the server runs without 3D.
  setPort(port) {
    if (!port) {
      this.url = null;
      this.panel.dataset.available = "no";
      this.toggle.hidden = true;
      this.popout.hidden = true;
      this.frame.hidden = true;
      this.note.hidden = false;
      if (this.hint) this.hint.hidden = true;
      this.unload("closed");
      return;
    }
    const base = `${location.protocol}//${location.hostname}:${port}/?hideViserLogo`;
    this.url = this.software ? `${base}&fixedDpr=${SOFTWARE_DPR}` : base;
    this.panel.dataset.available = "yes";
    this.popout.href = base;
    this.popout.hidden = false;
    this.toggle.hidden = false;
    this.note.hidden = true;
    if (this.softNote) this.softNote.hidden = !this.software;
    this.update();
  }

  setTabShown(shown) {
    this.tabShown = shown;
    this.update();
  }

  setOpen(open) {
    this.open = open;
    sessionStorage.setItem("tof-tracker-3d", open ? "open" : "closed");
    this.update();
    if (open) this.frame.scrollIntoView({ block: "nearest", behavior: "smooth" });
  }

  visible() {
    return this.open && this.tabShown && !document.hidden && this.onScreen;
  }

  update() {
    this.toggle.textContent = this.open ? "Hide 3D view" : "Show 3D view";
    this.toggle.setAttribute("aria-expanded", String(this.open));
    this.frame.hidden = !this.open || !this.url;
    if (!this.url || !this.open) {
      this.unload("closed");
      return;
    }
    clearTimeout(this.timer);
    if (this.visible()) {
      const url = isDark() ? `${this.url}&darkMode` : this.url; // the page's theme
      if (this.frame.dataset.state !== "loaded" || this.frame.src !== url) {
        this.frame.src = url;
        this.setState("loaded");
      }
    } else if (this.frame.dataset.state === "loaded") {
      // a hidden tab or tab switch unloads at once; off-screen waits a moment
      const wait = !this.tabShown || document.hidden ? 0 : OFFSCREEN_GRACE_MS;
      this.timer = setTimeout(() => { if (!this.visible()) this.unload("unloaded"); }, wait);
    }
  }

  unload(state) {
    clearTimeout(this.timer);
    if (this.frame.dataset.state === "loaded") this.frame.src = "about:blank";
    this.setState(state);
  }

  setState(state) {
    this.frame.dataset.state = state;
    this.panel.dataset.state = state;
  }
}
