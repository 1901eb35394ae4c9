// Pure reducers from /ws/live messages to store state; unit-tested with node --test.

/** Apply one server message to the drones map, returning a new map (or the same one if unchanged). */
export function applyMessage(drones, message, receivedAtMs) {
  switch (message.type) {
    case "snapshot": {
      const next = new Map();
      for (const drone of message.data.drones) next.set(drone.id, { ...drone, receivedAtMs });
      return next;
    }
    case "drone": {
      const next = new Map(drones);
      next.set(message.data.id, { ...message.data, receivedAtMs });
      return next;
    }
    case "link": {
      const current = drones.get(message.data.drone);
      if (!current) return drones;
      const next = new Map(drones);
      next.set(current.id, { ...current, link: message.data.link });
      return next;
    }
    default:
      return drones;
  }
}

/** Heartbeat age now: the age the server reported plus the time since we received it. */
export function heartbeatAgeNow(drone, nowMs) {
  if (drone.heartbeat_age_s === null || drone.heartbeat_age_s === undefined) return null;
  return drone.heartbeat_age_s + Math.max(0, nowMs - drone.receivedAtMs) / 1000;
}

/** A short label for the link: "ok 0.4 s" or "LOST 6 s". */
export function linkLabel(drone, nowMs) {
  const age = heartbeatAgeNow(drone, nowMs);
  const ageText = age === null ? "never" : `${age.toFixed(age < 10 ? 1 : 0)} s`;
  return drone.link === "lost" ? `LOST ${ageText}` : `ok ${ageText}`;
}
