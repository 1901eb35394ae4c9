// Step-response metrics, the same definitions as drone_agent/control/tuning.py. Pure; unit-tested.

/**
 * rise_s: 10 % → 90 % of the step; overshoot_pct: peak beyond the final value, % of the step;
 * settle_s: from the step until the response stays within `band` of the target. A response that
 * never rises or settles reports the window length.
 */
export function stepMetrics(timeS, response, tStepS, initial, target, band = 0.05) {
  const t = [];
  const frac = [];
  const size = target - initial;
  for (let k = 0; k < timeS.length; k++) {
    if (timeS[k] < tStepS) continue;
    t.push(timeS[k] - tStepS);
    frac.push(size === 0 ? 0 : (response[k] - initial) / size);
  }
  if (t.length === 0 || size === 0) return { rise_s: 0, overshoot_pct: 0, settle_s: 0 };
  const windowS = t[t.length - 1];
  const i10 = frac.findIndex((f) => f >= 0.1);
  const i90 = frac.findIndex((f) => f >= 0.9);
  const rise = i10 >= 0 && i90 >= 0 ? t[i90] - t[i10] : windowS;
  const overshoot = Math.max(0, Math.max(...frac) - 1) * 100;
  let lastOutside = -1;
  for (let k = 0; k < frac.length; k++) if (Math.abs(frac[k] - 1) > band) lastOutside = k;
  let settle;
  if (lastOutside < 0) settle = 0;
  else if (lastOutside === frac.length - 1) settle = windowS;
  else settle = t[lastOutside + 1];
  return { rise_s: rise, overshoot_pct: overshoot, settle_s: settle };
}

/**
 * Find the step in recorded samples ({t, desired, achieved}) taken after `sinceS`: the largest jump
 * of the desired value between neighbours, measured until the step ends (the next opposite jump).
 * Returns the metrics, or null when no step of at least half `expectedSize` is there.
 */
export function measureStep(samples, sinceS, expectedSize) {
  const s = samples.filter((x) => x.t >= sinceS);
  let best = -1;
  let bestJump = 0;
  for (let k = 1; k < s.length; k++) {
    const jump = s[k].desired - s[k - 1].desired;
    if (Math.abs(jump) > Math.abs(bestJump)) {
      bestJump = jump;
      best = k;
    }
  }
  if (best < 0 || Math.abs(bestJump) < Math.abs(expectedSize) / 2) return null;
  let end = s.length;
  for (let k = best + 1; k < s.length; k++) {
    const jump = s[k].desired - s[k - 1].desired;
    if (Math.sign(jump) === -Math.sign(bestJump) && Math.abs(jump) > Math.abs(bestJump) / 2) {
      end = k;
      break;
    }
  }
  const held = s.slice(best, end);
  const initial = s[best - 1].achieved;
  const target = initial + bestJump;
  const m = stepMetrics(
    held.map((x) => x.t),
    held.map((x) => x.achieved),
    s[best].t,
    initial,
    target,
  );
  return { ...m, size: bestJump };
}
