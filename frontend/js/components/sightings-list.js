// Sightings: filters, a keyboard-driven review list (j/k or arrows move, c confirm, d dismiss,
// f found, u back to new, n note) and export links. Emits sighting:select, sighting:review.
import {
  exportUrl,
  formatPosition,
  moveSelection,
  REVIEW_STATUSES,
  reviewAction,
  visibleSightings,
} from "../logic/sightings.js";

const FORMATS = [
  ["csv", "CSV"],
  ["geojson", "GeoJSON"],
  ["kml", "KML"],
  ["gpx", "GPX"],
];

export class SightingsList extends HTMLElement {
  #ids = [];
  #selected = null;
  #canReview = false;

  connectedCallback() {
    if (this.childElementCount) return;
    this.innerHTML = `
      <form class="filters" aria-label="filters">
        <fieldset class="status-filter"><legend>Status</legend>
          ${REVIEW_STATUSES.map((s) => `<label><input type="checkbox" name="status" value="${s}"> ${s}</label>`).join("")}
        </fieldset>
        <label>Drone <select name="drone"><option value="">all</option></select></label>
        <label>Min score <input type="number" name="min_score" min="0" max="1" step="0.05" value="0"></label>
      </form>
      <div class="exports">
        ${FORMATS.map(([f, label]) => `<a class="button" data-format="${f}" download="sightings.${f}">Export ${label}</a>`).join("")}
      </div>
      <p class="keys">Keys: <kbd>j</kbd>/<kbd>k</kbd> move · <kbd>c</kbd> confirm · <kbd>d</kbd> dismiss ·
        <kbd>f</kbd> found · <kbd>u</kbd> new · <kbd>n</kbd> note</p>
      <div class="note-editor" hidden>
        <label>Note <input type="text" class="note-input" maxlength="2000"></label>
        <button type="button" class="note-save">Save note</button>
      </div>
      <ol class="sighting-rows" tabindex="0" aria-label="sightings"></ol>
      <p class="empty">No sightings yet.</p>`;
    this.querySelector(".filters").addEventListener("input", () =>
      this.dispatchEvent(new CustomEvent("sightings:filter", { bubbles: true, detail: this.filters })),
    );
    this.querySelector(".filters").addEventListener("submit", (e) => e.preventDefault());
    const rows = this.querySelector(".sighting-rows");
    rows.addEventListener("click", (e) => {
      const row = e.target.closest("li[data-id]");
      if (row) this.#select(row.dataset.id);
    });
    rows.addEventListener("keydown", (e) => this.#key(e));
    this.querySelector(".note-save").addEventListener("click", () => this.#saveNote());
    this.querySelector(".note-input").addEventListener("keydown", (e) => {
      if (e.key === "Enter") this.#saveNote();
      if (e.key === "Escape") this.querySelector(".note-editor").hidden = true;
      e.stopPropagation();
    });
  }

  get filters() {
    const form = this.querySelector(".filters");
    const statuses = new Set([...form.querySelectorAll('[name="status"]:checked')].map((i) => i.value));
    const drone = form.drone.value === "" ? null : Number(form.drone.value);
    const minScore = Number(form.min_score.value) || 0;
    return { statuses, drone, minScore };
  }

  /** Idempotent: rows for the sightings that pass the filters, newest first. */
  update(sightings, selectedId, droneIds, canReview) {
    if (!this.childElementCount) return;
    this.#selected = selectedId;
    this.#canReview = canReview;
    this.#droneOptions(droneIds);
    const filters = this.filters;
    for (const a of this.querySelectorAll(".exports a")) a.href = exportUrl(a.dataset.format, filters);
    const visible = visibleSightings(sightings, filters);
    this.#ids = visible.map((s) => s.id);
    this.querySelector(".empty").hidden = visible.length > 0;
    const list = this.querySelector(".sighting-rows");
    const existing = new Map([...list.children].map((li) => [li.dataset.id, li]));
    let previous = null;
    for (const s of visible) {
      let li = existing.get(s.id);
      if (!li) li = this.#row(s);
      existing.delete(s.id);
      this.#fill(li, s);
      li.toggleAttribute("data-selected", s.id === selectedId);
      li.setAttribute("aria-selected", String(s.id === selectedId));
      const want = previous ? previous.nextSibling : list.firstChild;
      if (want !== li) list.insertBefore(li, want);
      previous = li;
    }
    for (const li of existing.values()) li.remove();
    this.dataset.count = String(visible.length);
  }

  #row(s) {
    const li = document.createElement("li");
    li.dataset.id = s.id;
    li.dataset.shownAt = String(Date.now());
    li.innerHTML = `
      <img class="thumb" alt="" loading="lazy" width="96" height="72">
      <span class="time"></span><span class="drone"></span><span class="score"></span>
      <span class="position"></span><span class="status badge"></span><span class="note"></span>`;
    return li;
  }

  #fill(li, s) {
    const thumb = li.querySelector(".thumb");
    const src = s.has_snapshot ? `/api/sightings/${encodeURIComponent(s.id)}/snapshot.jpg` : "";
    if (src && thumb.getAttribute("src") !== src) thumb.src = src;
    thumb.hidden = !src;
    li.dataset.status = s.status;
    li.dataset.time = s.time;
    set(li, ".time", new Date(s.time).toLocaleTimeString());
    set(li, ".drone", `drone ${s.drone_id}`);
    set(li, ".score", `${Math.round(s.score * 100)}%`);
    set(li, ".position", formatPosition(s.position));
    set(li, ".status", s.status);
    li.querySelector(".status").dataset.state = s.status;
    set(li, ".note", s.note ?? "");
  }

  #droneOptions(ids) {
    const select = this.querySelector('[name="drone"]');
    const have = new Set([...select.options].map((o) => o.value).filter(Boolean));
    for (const id of ids) {
      if (!have.has(String(id))) select.add(new Option(`drone ${id}`, String(id)));
    }
  }

  #select(id, scroll = false) {
    this.dispatchEvent(new CustomEvent("sighting:select", { bubbles: true, detail: { id } }));
    if (scroll) this.querySelector(`li[data-id="${CSS.escape(id)}"]`)?.scrollIntoView({ block: "nearest" });
  }

  #key(e) {
    const action = reviewAction(e.key);
    if (!action || e.ctrlKey || e.metaKey || e.altKey) return;
    e.preventDefault();
    if (action.move) {
      const next = moveSelection(this.#ids, this.#selected, action.move);
      if (next) this.#select(next, true);
      return;
    }
    if (!this.#selected || !this.#canReview) return;
    if (action.note) {
      const editor = this.querySelector(".note-editor");
      editor.hidden = false;
      const input = editor.querySelector(".note-input");
      input.value = this.querySelector(`li[data-id="${CSS.escape(this.#selected)}"] .note`)?.textContent ?? "";
      input.focus();
      return;
    }
    this.#review({ status: action.status });
  }

  #saveNote() {
    const editor = this.querySelector(".note-editor");
    editor.hidden = true;
    if (this.#selected) this.#review({ note: editor.querySelector(".note-input").value });
    this.querySelector(".sighting-rows").focus();
  }

  #review(change) {
    this.dispatchEvent(
      new CustomEvent("sighting:review", { bubbles: true, detail: { id: this.#selected, change } }),
    );
  }
}

function set(root, selector, text) {
  const el = root.querySelector(selector);
  if (el.textContent !== text) el.textContent = text;
}

customElements.define("sl-sightings-list", SightingsList);
