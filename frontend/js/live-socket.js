// The one WebSocket to the ground station, with throttled reconnect (1 s doubling to 10 s).
import { applyMessage } from "./logic/live-messages.js";

const MIN_RETRY_MS = 1000;
const MAX_RETRY_MS = 10000;

export function connectLive(store, url = defaultUrl()) {
  let retryMs = MIN_RETRY_MS;

  function open() {
    store.update({ connection: "connecting" });
    const socket = new WebSocket(url);
    socket.addEventListener("open", () => {
      retryMs = MIN_RETRY_MS;
      store.update({ connection: "open" });
    });
    socket.addEventListener("message", (event) => {
      if (typeof event.data !== "string") return;
      let message;
      try {
        message = JSON.parse(event.data);
      } catch {
        console.warn("ignored a live message that is not JSON");
        return;
      }
      const drones = applyMessage(store.state.drones, message, Date.now());
      if (drones !== store.state.drones) store.update({ drones });
    });
    socket.addEventListener("close", () => {
      store.update({ connection: "closed" });
      setTimeout(open, retryMs);
      retryMs = Math.min(retryMs * 2, MAX_RETRY_MS);
    });
  }

  open();
}

function defaultUrl() {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  return `${scheme}//${location.host}/ws/live`;
}
