// Live PID plot on a canvas (no chart library): desired vs achieved above, P/I/D below, the last
// 10 s of one axis. Redraws on animation frames while visible; reads the store's rolling series.
import { toPixelY, valueRange } from "../logic/series.js";

const COLOURS = { desired: "#ffe600", achieved: "#29d1ff", p: "#ff6b6b", i: "#7dff7a", d: "#d69bff" };

export class PidPlot extends HTMLElement {
  #series = null;
  #raf = null;

  connectedCallback() {
    if (!this.childElementCount) {
      this.innerHTML = `
        <canvas class="plot-top" width="800" height="200" aria-label="desired vs achieved"></canvas>
        <canvas class="plot-bottom" width="800" height="140" aria-label="P, I and D components"></canvas>
        <p class="plot-legend">
          ${Object.entries(COLOURS).map(([k, c]) => `<span style="color:${c}">■ ${k}</span>`).join(" ")}
          <span data-field="rate">0 Hz</span> <span data-field="samples">0 samples</span>
        </p>`;
    }
    this.#loop();
  }

  disconnectedCallback() {
    if (this.#raf !== null) cancelAnimationFrame(this.#raf);
    this.#raf = null;
  }

  /** The RollingSeries to draw (or null). */
  update(series) {
    this.#series = series;
  }

  #loop() {
    this.#raf = requestAnimationFrame(() => this.#loop());
    if (document.hidden || this.offsetParent === null) return;
    this.#draw();
  }

  #draw() {
    const samples = this.#series?.items ?? [];
    this.dataset.samples = String(this.#series?.total ?? 0);
    const rate = this.#series?.rateHz() ?? 0;
    this.dataset.rateHz = rate.toFixed(1);
    this.querySelector('[data-field="rate"]').textContent = `${rate.toFixed(1)} Hz`;
    this.querySelector('[data-field="samples"]').textContent = `${samples.length} samples in view`;
    const tEnd = samples.length ? samples[samples.length - 1].t : 0;
    plot(this.querySelector(".plot-top"), samples, ["desired", "achieved"], tEnd);
    plot(this.querySelector(".plot-bottom"), samples, ["p", "i", "d"], tEnd);
  }
}

function plot(canvas, samples, keys, tEnd, spanS = 10) {
  const ctx = canvas.getContext("2d");
  const { width, height } = canvas;
  ctx.fillStyle = "#000";
  ctx.fillRect(0, 0, width, height);
  const range = valueRange(samples, keys);
  ctx.strokeStyle = "#444";
  ctx.lineWidth = 1;
  for (let s = 0; s <= spanS; s += 1) {
    const x = (s / spanS) * width;
    ctx.beginPath();
    ctx.moveTo(x, 0);
    ctx.lineTo(x, height);
    ctx.stroke();
  }
  if (range[0] < 0 && range[1] > 0) {
    const y0 = toPixelY(0, range, height);
    ctx.strokeStyle = "#888";
    ctx.beginPath();
    ctx.moveTo(0, y0);
    ctx.lineTo(width, y0);
    ctx.stroke();
  }
  ctx.lineWidth = 2.5;
  for (const key of keys) {
    ctx.strokeStyle = COLOURS[key];
    ctx.beginPath();
    let started = false;
    for (const s of samples) {
      const x = ((s.t - (tEnd - spanS)) / spanS) * width;
      const y = toPixelY(s[key], range, height);
      if (started) ctx.lineTo(x, y);
      else ctx.moveTo(x, y);
      started = true;
    }
    ctx.stroke();
  }
  ctx.fillStyle = "#ddd";
  ctx.font = "14px system-ui, sans-serif";
  ctx.fillText(range[1].toPrecision(3), 4, 14);
  ctx.fillText(range[0].toPrecision(3), 4, height - 4);
}

customElements.define("sl-pid-plot", PidPlot);
