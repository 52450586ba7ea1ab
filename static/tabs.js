// The dashboard's pages as tabs (Live, Zones, History, Recordings, Calibrate, Settings):
// one visible at a time, chosen by the address's #hash so a reload or a bookmark keeps it.
// Modules hear `onShow(name)` to draw or load when their page becomes visible.

export class Tabs {
  constructor(nav, pages, fallback = "live") {
    this.nav = nav;
    this.pages = pages; // name -> section element
    this.fallback = fallback;
    this.current = null;
    this.listeners = [];
    for (const button of nav.querySelectorAll("[data-tab]")) {
      button.addEventListener("click", () => { location.hash = button.dataset.tab; });
    }
    window.addEventListener("hashchange", () => this.show(this.fromHash()));
  }

  fromHash() {
    const name = location.hash.slice(1);
    return name in this.pages ? name : this.fallback;
  }

  onShow(fn) {
    this.listeners.push(fn);
  }

  start() {
    this.show(this.fromHash());
  }

  show(name) {
    if (name === this.current) return;
    this.current = name;
    for (const [key, page] of Object.entries(this.pages)) page.hidden = key !== name;
    for (const button of this.nav.querySelectorAll("[data-tab]")) {
      const on = button.dataset.tab === name;
      button.setAttribute("aria-selected", String(on));
      button.classList.toggle("active", on);
    }
    document.body.dataset.tab = name;
    for (const fn of this.listeners) fn(name);
  }
}
