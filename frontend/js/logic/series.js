// A rolling time series for the live plots: fixed capacity, oldest dropped. Pure; unit-tested.

export class RollingSeries {
  #items = [];

  constructor(spanS = 10, capacity = 5000) {
    this.spanS = spanS;
    this.capacity = capacity;
    this.total = 0;
  }

  /** Add a sample {t (s), ...values}; samples older than the span (from the newest) are dropped. */
  push(sample) {
    this.#items.push(sample);
    this.total += 1;
    const cutoff = sample.t - this.spanS;
    let drop = 0;
    while (drop < this.#items.length && this.#items[drop].t < cutoff) drop++;
    if (this.#items.length - drop > this.capacity) drop = this.#items.length - this.capacity;
    if (drop) this.#items.splice(0, drop);
  }

  get items() {
    return this.#items;
  }

  /** Samples per second over the window held. */
  rateHz() {
    const n = this.#items.length;
    if (n < 2) return 0;
    const span = this.#items[n - 1].t - this.#items[0].t;
    return span > 0 ? (n - 1) / span : 0;
  }

  clear() {
    this.#items = [];
  }
}

/** The [min, max] of the given keys over the samples, padded so a flat line stays visible. */
export function valueRange(samples, keys) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const s of samples) {
    for (const k of keys) {
      const v = s[k];
      if (Number.isFinite(v)) {
        if (v < lo) lo = v;
        if (v > hi) hi = v;
      }
    }
  }
  if (!Number.isFinite(lo)) return [-1, 1];
  const pad = Math.max((hi - lo) * 0.1, 1e-3);
  return [lo - pad, hi + pad];
}

/** Map a value in [lo, hi] to a pixel row of a plot `height` tall (top is hi). */
export function toPixelY(value, [lo, hi], height) {
  return height - ((value - lo) / (hi - lo)) * height;
}
