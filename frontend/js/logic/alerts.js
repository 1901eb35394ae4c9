// New-sighting alerts: which sightings still need acknowledging. Pure; unit-tested.

/** Add an alert for a sighting first seen with status "new"; returns the same list if nothing changes. */
export function raiseAlert(alerts, seenIds, sighting) {
  if (seenIds.has(sighting.id)) return alerts;
  seenIds.add(sighting.id);
  if (sighting.status !== "new") return alerts;
  return [...alerts, { id: sighting.id, drone: sighting.drone_id, score: sighting.score, time: sighting.time }];
}

export function acknowledge(alerts, id = null) {
  return id === null ? [] : alerts.filter((a) => a.id !== id);
}
