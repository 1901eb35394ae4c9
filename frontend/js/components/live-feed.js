// One drone's annotated video: the latest JPEG with its detection boxes and scores drawn over it
// (toggleable), the frame's age and the frame rate; stale video is marked.
import { boxShapes, frameAgeS, isStale } from "../logic/frames.js";

export class LiveFeed extends HTMLElement {
  #frame = null;
  #drawnId = null;

  connectedCallback() {
    if (this.childElementCount) return;
    this.innerHTML = `
      <div class="feed-stage">
        <img class="feed-image" alt="live camera frame">
        <canvas class="feed-boxes" aria-hidden="true"></canvas>
        <div class="feed-stale" hidden>STALE VIDEO</div>
        <p class="feed-empty">No video yet.</p>
      </div>
      <div class="feed-bar">
        <label><input type="checkbox" class="toggle-boxes" checked> boxes</label>
        <span data-field="count">0 frames</span>
        <span data-field="fps">– fps</span>
        <span data-field="age">age –</span>
        <span data-field="detections">–</span>
      </div>`;
    this.querySelector(".toggle-boxes").addEventListener("change", () => {
      this.#drawnId = null;
      this.update(this.#frame);
    });
  }

  /** `frame`: {meta, url, count, fps} for the selected drone, or null. Idempotent. */
  update(frame, nowMs = Date.now()) {
    if (!this.childElementCount) return;
    this.#frame = frame;
    const img = this.querySelector(".feed-image");
    this.querySelector(".feed-empty").hidden = Boolean(frame);
    if (!frame) {
      img.removeAttribute("src");
      this.dataset.frameCount = "0";
      return;
    }
    const { meta } = frame;
    if (img.getAttribute("src") !== frame.url && frame.url) img.src = frame.url;
    this.dataset.frameCount = String(frame.count);
    this.dataset.frameId = String(meta.frame_id);
    const stale = isStale(meta, nowMs);
    this.toggleAttribute("data-stale", stale);
    this.querySelector(".feed-stale").hidden = !stale;
    this.#field("count", `${frame.count} frames`);
    this.#field("fps", `${frame.fps.toFixed(1)} fps`);
    this.#field("age", `age ${frameAgeS(meta, nowMs).toFixed(1)} s`);
    const n = meta.detections.length;
    this.#field("detections", n ? `${n} person${n > 1 ? "s" : ""}` : "no detection");
    if (this.#drawnId !== meta.frame_id) this.#draw(meta);
  }

  #draw(meta) {
    this.#drawnId = meta.frame_id;
    const canvas = this.querySelector(".feed-boxes");
    canvas.width = meta.width;
    canvas.height = meta.height;
    const ctx = canvas.getContext("2d");
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    const show = this.querySelector(".toggle-boxes").checked;
    const shapes = show ? boxShapes(meta.detections) : [];
    this.dataset.boxes = String(shapes.length);
    const line = Math.max(2, meta.width / 200);
    ctx.lineWidth = line;
    ctx.font = `bold ${Math.max(14, meta.width / 32)}px system-ui, sans-serif`;
    for (const b of shapes) {
      ctx.strokeStyle = "#ffe600";
      ctx.strokeRect(b.x, b.y, b.w, b.h);
      const textW = ctx.measureText(b.label).width + 8;
      const textH = Math.max(18, meta.width / 26);
      ctx.fillStyle = "#ffe600";
      ctx.fillRect(b.x - line / 2, Math.max(0, b.y - textH), textW, textH);
      ctx.fillStyle = "#000";
      ctx.fillText(b.label, b.x + 4, Math.max(textH - 4, b.y - 4));
    }
  }

  #field(name, text) {
    const el = this.querySelector(`[data-field="${name}"]`);
    if (el.textContent !== text) el.textContent = text;
  }
}

customElements.define("sl-live-feed", LiveFeed);
