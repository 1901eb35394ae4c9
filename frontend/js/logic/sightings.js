// Sightings: merging live updates, filtering, keyboard review and export links. Pure; unit-tested.
import { REVIEW_STATUSES } from "../generated/messages.js";

export { REVIEW_STATUSES };

/** Merge one sighting (from REST or /ws/live) into a Map by id; returns a new Map. */
export function mergeSighting(sightings, sighting) {
  const next = new Map(sightings);
  next.set(sighting.id, sighting);
  return next;
}

export function mergeSightings(sightings, list) {
  const next = new Map(sightings);
  for (const s of list) next.set(s.id, s);
  return next;
}

/** Newest first, filtered by status (a Set, empty = all), drone id and minimum score. */
export function visibleSightings(sightings, filters = {}) {
  const { statuses = new Set(), drone = null, minScore = 0 } = filters;
  return [...sightings.values()]
    .filter((s) => statuses.size === 0 || statuses.has(s.status))
    .filter((s) => drone === null || s.drone_id === drone)
    .filter((s) => s.score >= minScore)
    .sort((a, b) => Date.parse(b.time) - Date.parse(a.time) || (a.id < b.id ? -1 : 1));
}

const KEYS = {
  c: { status: "confirmed" },
  d: { status: "dismissed" },
  f: { status: "found" },
  u: { status: "new" },
  n: { note: true },
  j: { move: 1 },
  ArrowDown: { move: 1 },
  k: { move: -1 },
  ArrowUp: { move: -1 },
};

/** What a key press asks for in the review list, or null. */
export function reviewAction(key) {
  return KEYS[key] ?? null;
}

/** The id `step` rows away from `currentId` in `ids` (clamped); the first when nothing is selected. */
export function moveSelection(ids, currentId, step) {
  if (ids.length === 0) return null;
  const at = ids.indexOf(currentId);
  if (at < 0) return ids[0];
  return ids[Math.max(0, Math.min(ids.length - 1, at + step))];
}

/** The export URL for a format, with the list's filters. */
export function exportUrl(format, filters = {}) {
  const q = new URLSearchParams({ format });
  for (const status of filters.statuses ?? []) q.append("status", status);
  if (filters.drone !== null && filters.drone !== undefined) q.set("drone", String(filters.drone));
  if (filters.minScore) q.set("min_score", String(filters.minScore));
  return `/api/sightings/export?${q}`;
}

/** "52.123456° N, 1.234567° W" (or metres from home when there is no fix). */
export function formatPosition(position) {
  if (!position) return "–";
  if (Number.isFinite(position.lat_deg) && Number.isFinite(position.lon_deg)) {
    return formatLatLon(position.lat_deg, position.lon_deg);
  }
  if (Number.isFinite(position.north_m) && Number.isFinite(position.east_m)) {
    return `${position.north_m.toFixed(1)} m N, ${position.east_m.toFixed(1)} m E of home`;
  }
  return "–";
}

export function formatLatLon(lat, lon) {
  const ns = lat >= 0 ? "N" : "S";
  const ew = lon >= 0 ? "E" : "W";
  return `${Math.abs(lat).toFixed(6)}° ${ns}, ${Math.abs(lon).toFixed(6)}° ${ew}`;
}
