// The detection map: the station's viser scene in an iframe (it serves its own client, offline),
// or a plain message when the map is not running.
export class MapView extends HTMLElement {
  connectedCallback() {
    if (this.childElementCount) return;
    this.innerHTML = `
      <p class="map-status"></p>
      <iframe class="map-frame" title="detection map" hidden></iframe>`;
  }

  /** `info`: GET /api/map's answer (or null while unknown). Idempotent; loads the iframe once. */
  update(info, visible) {
    if (!this.childElementCount) return;
    const frame = this.querySelector(".map-frame");
    const status = this.querySelector(".map-status");
    this.dataset.available = String(Boolean(info?.available));
    if (!info) {
      status.textContent = "Asking the ground station for the map…";
      return;
    }
    if (!info.available) {
      status.textContent = `Map unavailable: ${info.reason ?? "not running"}.`;
      frame.hidden = true;
      return;
    }
    status.textContent = "Drag to orbit, scroll to zoom; “Top-down view” in the scene's panel resets the camera. Click a pin to select its sighting.";
    // Load on first show only: the scene is a WebGL page, no need to run it while hidden.
    if (visible && !frame.getAttribute("src")) frame.src = info.url;
    frame.hidden = false;
  }
}

customElements.define("sl-map-view", MapView);
