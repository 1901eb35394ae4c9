// One gain: a slider and a number input over the range from the agent's parameter table, and the
// state of the last change (pending, applied, refused with the drone's reason, no answer).
// Emits gain:change {name, value}. The number input does not clamp: the drone is the judge.
import { DEFINITIONS, sliderStep } from "../logic/params.js";

export class GainControl extends HTMLElement {
  connectedCallback() {
    if (this.childElementCount) return;
    const def = DEFINITIONS.get(this.dataset.name);
    const step = sliderStep(def);
    this.innerHTML = `
      <label class="gain-label" for="gain-${def.id}">${def.id}<small>${def.unit}</small></label>
      <input type="range" class="gain-slider" id="gain-${def.id}" min="${def.minimum}" max="${def.maximum}" step="${step}"
        aria-label="${def.description}">
      <input type="number" class="gain-number" step="any" min="${def.minimum}" max="${def.maximum}" aria-label="${def.id} value">
      <span class="gain-state" data-state="unknown">–</span>
      <small class="gain-range">${def.minimum} … ${def.maximum}</small>`;
    const slider = this.querySelector(".gain-slider");
    const number = this.querySelector(".gain-number");
    slider.addEventListener("input", () => (number.value = slider.value));
    slider.addEventListener("change", () => this.#send(Number(slider.value)));
    number.addEventListener("change", () => {
      if (number.value !== "") this.#send(Number(number.value));
    });
  }

  /** `value`: the drone's current value; `status`: {state, reason} of the last change. Idempotent. */
  update(value, status) {
    if (!this.childElementCount) return;
    const slider = this.querySelector(".gain-slider");
    const number = this.querySelector(".gain-number");
    const pending = status?.state === "pending";
    // Never overwrite what the user is typing or dragging, nor a value still on its way.
    if (value !== undefined && !pending && document.activeElement !== number) {
      const text = formatValue(value);
      if (number.value !== text) number.value = text;
      if (document.activeElement !== slider) slider.value = String(value);
    }
    this.dataset.value = value === undefined ? "" : String(value);
    const state = this.querySelector(".gain-state");
    state.dataset.state = status?.state ?? "unknown";
    state.textContent = status ? label(status) : value === undefined ? "not read" : "";
    state.title = status?.reason ?? "";
    this.dataset.state = status?.state ?? "";
  }

  #send(value) {
    this.dispatchEvent(
      new CustomEvent("gain:change", { bubbles: true, detail: { name: this.dataset.name, value } }),
    );
  }
}

function label(status) {
  switch (status.state) {
    case "pending":
      return "pending…";
    case "applied":
      return "applied";
    case "refused":
      return `refused: ${status.reason}`;
    case "timeout":
      return "no answer from the drone";
    default:
      return status.reason ?? status.state;
  }
}

function formatValue(v) {
  return String(Number(v.toPrecision(6)));
}

customElements.define("sl-gain-control", GainControl);
