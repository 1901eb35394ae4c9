// All drones heard by the ground station, one card each, in system-id order; a card click selects.
import "./drone-card.js";

export class DroneList extends HTMLElement {
  update(drones, nowMs = Date.now(), selectedId = null) {
    if (drones.size === 0) {
      if (!this.querySelector(".empty")) this.innerHTML = `<p class="empty">No drone heard yet.</p>`;
      return;
    }
    this.querySelector(".empty")?.remove();
    const ids = [...drones.keys()].sort((a, b) => a - b);
    for (const id of ids) {
      let card = this.querySelector(`sl-drone-card[data-drone-id="${id}"]`);
      if (!card) {
        card = document.createElement("sl-drone-card");
        card.dataset.droneId = id;
        this.append(card);
      }
      card.update(drones.get(id), nowMs);
      card.toggleAttribute("data-selected", id === selectedId);
    }
  }
}

customElements.define("sl-drone-list", DroneList);
