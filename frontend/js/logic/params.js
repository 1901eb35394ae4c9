// The tuning screen's model: which parameters each loop has, their ranges (from the agent's own
// parameter table, generated), and the state of each change. Pure; unit-tested.
import { PARAMETERS, PID_AXES } from "../generated/messages.js";

export { PID_AXES };

export const DEFINITIONS = new Map(PARAMETERS.map((p) => [p.id, p]));

export const LOOPS = [
  { id: "angle", title: "Roll / pitch angle", params: ["ANG_RLL_P", "ANG_PIT_P"] },
  { id: "roll-rate", title: "Roll rate", params: ["RLL_RATE_P", "RLL_RATE_I", "RLL_RATE_D"] },
  { id: "pitch-rate", title: "Pitch rate", params: ["PIT_RATE_P", "PIT_RATE_I", "PIT_RATE_D"] },
  { id: "yaw-rate", title: "Yaw rate", params: ["YAW_RATE_P", "YAW_RATE_I", "YAW_RATE_D"] },
  { id: "altitude", title: "Altitude", params: ["ALT_P", "ALT_I", "ALT_D"] },
  { id: "filter", title: "Attitude filter", params: ["FLT_TAU"] },
];

/** The PID_TUNING telemetry the tuning screen asks for: every axis, fast enough for a 20 Hz plot. */
export const PID_STREAM = { GCS_PID_MASK: 15, SR_PID_HZ: 30 };

/** Slider step: a hundredth of the range, rounded to 1, 2 or 5 × a power of ten. */
export function sliderStep(def) {
  if (def.type === "int") return 1;
  const raw = (def.maximum - def.minimum) / 100;
  const exp = Math.floor(Math.log10(raw));
  const base = raw / 10 ** exp;
  const nice = base < 1.5 ? 1 : base < 3.5 ? 2 : base < 7.5 ? 5 : 10;
  return nice * 10 ** exp;
}

/**
 * The state of one parameter's change, from what the bridge answered:
 * 200 → applied (the drone's value), 422 → refused (its reason; the old value stays),
 * 504 → no answer (old value stays). Anything else is an error with the server's message.
 */
export function changeOutcome(status, body, oldValue) {
  if (status === 200) return { state: "applied", value: body.value, reason: null };
  const reason = body?.message ?? body?.detail ?? `HTTP ${status}`;
  if (status === 422) return { state: "refused", value: oldValue, reason };
  if (status === 504) return { state: "timeout", value: oldValue, reason };
  return { state: "error", value: oldValue, reason };
}

/** A gain set: only the tuning parameters' values, by name. */
export function gainSet(values) {
  const out = {};
  for (const loop of LOOPS) for (const name of loop.params) if (values.has(name)) out[name] = values.get(name);
  return out;
}

/** The changes that restoring `saved` needs, given the current values: [[name, value], ...]. */
export function restoreChanges(saved, values) {
  return Object.entries(saved).filter(([name, v]) => DEFINITIONS.has(name) && values.get(name) !== v);
}
