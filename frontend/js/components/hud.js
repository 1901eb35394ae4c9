// The selected drone's head-up display: horizon from roll/pitch, heading, height, climb rate,
// armed state, link quality and heartbeat age, battery, position.
import { headingDeg, horizonTransform } from "../logic/horizon.js";
import { altitudeM, batteryText, ClimbRate, linkQuality } from "../logic/hud.js";
import { heartbeatAgeNow } from "../logic/live-messages.js";
import { formatLatLon } from "../logic/sightings.js";

export class Hud extends HTMLElement {
  #climb = new Map();

  connectedCallback() {
    if (this.childElementCount) return;
    this.innerHTML = `
      <svg class="horizon big" viewBox="0 0 200 200" role="img" aria-label="artificial horizon">
        <rect class="ground" x="-200" y="100" width="600" height="400"></rect>
        <path class="marker" d="M50 100 H85 M115 100 H150 M100 95 V105"></path>
        <text class="heading-text" x="100" y="24" text-anchor="middle" data-field="heading-tape">–</text>
      </svg>
      <dl class="hud-fields">
        <dt>Heading</dt><dd data-field="heading">–</dd>
        <dt>Height</dt><dd data-field="altitude">–</dd>
        <dt>Climb</dt><dd data-field="climb">–</dd>
        <dt>Armed</dt><dd data-field="armed">–</dd>
        <dt>Link</dt><dd data-field="link">–</dd>
        <dt>Battery</dt><dd data-field="battery">–</dd>
        <dt>Position</dt><dd data-field="position">–</dd>
      </dl>`;
  }

  /** Idempotent: render the given drone (or nothing selected). */
  update(drone, nowMs = Date.now()) {
    if (!this.childElementCount) return;
    this.dataset.drone = drone ? String(drone.id) : "";
    if (!drone) {
      for (const dd of this.querySelectorAll("dd")) dd.textContent = "–";
      return;
    }
    const att = drone.attitude;
    const heading = drone.position?.heading_deg ?? (att ? headingDeg(att.yaw_deg) : null);
    this.querySelector(".ground").setAttribute(
      "transform",
      horizonTransform(att?.roll_deg ?? 0, att?.pitch_deg ?? 0),
    );
    const headingText = heading === null ? "–" : `${heading.toFixed(0)}°`;
    this.#field("heading-tape", headingText);
    this.#field("heading", headingText);
    const alt = altitudeM(drone);
    this.#field("altitude", alt === null ? "–" : `${alt.toFixed(2)} m`);
    let climb = this.#climb.get(drone.id);
    if (!climb) this.#climb.set(drone.id, (climb = new ClimbRate()));
    const rate = climb.update(alt, drone.receivedAtMs ?? nowMs);
    this.#field("climb", rate === null ? "–" : `${rate >= 0 ? "+" : ""}${rate.toFixed(2)} m/s`);
    const armed = this.querySelector('[data-field="armed"]');
    armed.textContent = drone.armed ? "ARMED" : "disarmed";
    armed.dataset.state = drone.armed ? "armed" : "safe";
    const age = heartbeatAgeNow(drone, nowMs);
    const quality = linkQuality(drone, age);
    const link = this.querySelector('[data-field="link"]');
    link.textContent = `${quality} · heartbeat ${age === null ? "never" : `${age.toFixed(1)} s`}`;
    link.dataset.state = quality;
    this.#field("battery", batteryText(drone.battery));
    const p = drone.position;
    this.#field("position", p ? formatLatLon(p.lat_deg, p.lon_deg) : "no fix");
  }

  #field(name, text) {
    const el = this.querySelector(`[data-field="${name}"]`);
    if (el.textContent !== text) el.textContent = text;
  }
}

customElements.define("sl-hud", Hud);
