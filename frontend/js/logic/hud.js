// Numbers for the head-up display: climb rate, link quality, battery. Pure; unit-tested.

/** Climb rate (m/s) from successive altitude readings, smoothed; call with each new reading. */
export class ClimbRate {
  #last = null;
  value = null;

  constructor(smoothing = 0.3) {
    this.smoothing = smoothing;
  }

  update(altitudeM, tMs) {
    if (!Number.isFinite(altitudeM)) return this.value;
    if (this.#last && tMs > this.#last.tMs) {
      const rate = (altitudeM - this.#last.alt) / ((tMs - this.#last.tMs) / 1000);
      this.value = this.value === null ? rate : this.value + this.smoothing * (rate - this.value);
    }
    if (!this.#last || tMs > this.#last.tMs) this.#last = { alt: altitudeM, tMs };
    return this.value;
  }
}

/** Link quality from the heartbeat age: "good" under 1.5 s, "weak" up to the timeout, else "lost". */
export function linkQuality(drone, heartbeatAgeS) {
  if (drone.link === "lost" || heartbeatAgeS === null) return "lost";
  return heartbeatAgeS < 1.5 ? "good" : "weak";
}

export function batteryText(battery) {
  if (!battery) return "–";
  const parts = [];
  if (Number.isFinite(battery.voltage_v)) parts.push(`${battery.voltage_v.toFixed(1)} V`);
  if (Number.isFinite(battery.remaining_pct)) parts.push(`${Math.round(battery.remaining_pct)} %`);
  return parts.join(" · ") || "–";
}

/** Altitude above ground from the ultrasonic estimate, else the GPS relative altitude. */
export function altitudeM(drone) {
  if (Number.isFinite(drone.distance_m)) return drone.distance_m;
  return drone.position?.relative_alt_m ?? null;
}
