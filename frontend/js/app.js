// Entry point: one store, one WebSocket, components that re-render from the store.
import "./components/drone-list.js";
import { connectLive } from "./live-socket.js";
import { Store } from "./store.js";

const store = new Store();
const list = document.querySelector("sl-drone-list");
const connection = document.getElementById("connection");

function render() {
  const { drones, connection: state } = store.state;
  connection.dataset.state = state;
  connection.textContent = state === "open" ? "ground station connected" : state;
  list.update(drones);
}

store.addEventListener("store:change", render);
// Ages tick between messages, and a silent drone must visibly age.
setInterval(render, 250);
render();
connectLive(store);
