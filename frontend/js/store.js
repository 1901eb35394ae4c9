// A small store: the WebSocket writes, components read. State is replaced, never mutated in place.
export class Store extends EventTarget {
  #state = { connection: "connecting", drones: new Map() };

  get state() {
    return this.#state;
  }

  update(change) {
    this.#state = { ...this.#state, ...change };
    this.dispatchEvent(new CustomEvent("store:change", { detail: this.#state }));
  }
}
