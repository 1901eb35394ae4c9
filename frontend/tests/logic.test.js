import assert from "node:assert/strict";
import { test } from "node:test";

import { acknowledge, raiseAlert } from "../js/logic/alerts.js";
import { boxShapes, isStale, parseFrame, RateMeter } from "../js/logic/frames.js";
import { altitudeM, batteryText, ClimbRate, linkQuality } from "../js/logic/hud.js";
import { changeOutcome, DEFINITIONS, LOOPS, restoreChanges, sliderStep } from "../js/logic/params.js";
import { RollingSeries, toPixelY, valueRange } from "../js/logic/series.js";
import {
  exportUrl,
  formatPosition,
  mergeSighting,
  moveSelection,
  reviewAction,
  visibleSightings,
} from "../js/logic/sightings.js";
import { measureStep, stepMetrics } from "../js/logic/step-metrics.js";

function frameBuffer(header, jpeg = [0xff, 0xd8, 0xff, 0xd9]) {
  const json = new TextEncoder().encode(JSON.stringify(header));
  const buf = new ArrayBuffer(4 + json.length + jpeg.length);
  new DataView(buf).setUint32(0, json.length, false);
  new Uint8Array(buf, 4).set(json);
  new Uint8Array(buf, 4 + json.length).set(jpeg);
  return buf;
}

test("a binary frame splits into its FrameMeta header and the JPEG", () => {
  const meta = { type: "frame", drone_id: 2, frame_id: 7, capture_time: 100, width: 640, height: 480, detections: [] };
  const frame = parseFrame(frameBuffer(meta));
  assert.equal(frame.meta.frame_id, 7);
  assert.deepEqual([...frame.jpeg], [0xff, 0xd8, 0xff, 0xd9]);
});

test("truncated, oversized or foreign binary messages are refused", () => {
  assert.equal(parseFrame(new ArrayBuffer(2)), null);
  const buf = frameBuffer({ type: "frame", drone_id: 1 });
  new DataView(buf).setUint32(0, 10_000, false);
  assert.equal(parseFrame(buf), null);
  assert.equal(parseFrame(frameBuffer({ type: "sighting_snapshot", sighting_id: "x" })), null);
});

test("frame rate over a window, staleness after 2 s, boxes with scores", () => {
  const meter = new RateMeter(2000);
  for (let t = 0; t <= 1000; t += 200) meter.tick(t);
  assert.equal(meter.rate(1000), 5);
  assert.equal(meter.rate(10_000), 0);
  assert.equal(isStale({ capture_time: 100 }, 101_000), false);
  assert.equal(isStale({ capture_time: 100 }, 102_500), true);
  const [box] = boxShapes([{ x1: 10, y1: 20, x2: 50, y2: 100, score: 0.87, label: "person" }]);
  assert.deepEqual(box, { x: 10, y: 20, w: 40, h: 80, label: "person 87%" });
});

test("step metrics match the Python definitions on a first-order response", () => {
  const t = [];
  const y = [];
  for (let k = 0; k <= 300; k++) {
    t.push(k / 100);
    y.push(k / 100 < 0.5 ? 0 : 1 - Math.exp(-(k / 100 - 0.5) / 0.2));
  }
  const m = stepMetrics(t, y, 0.5, 0, 1);
  assert.ok(Math.abs(m.rise_s - 0.2 * Math.log(9)) < 0.02, m.rise_s);
  assert.equal(m.overshoot_pct, 0);
  assert.ok(Math.abs(m.settle_s - 0.2 * Math.log(20)) < 0.02, m.settle_s);
});

test("a step is found in desired/achieved samples and measured until it ends", () => {
  const samples = [];
  for (let k = 0; k < 100; k++) {
    const t = k * 0.04;
    const desired = t >= 1 && t < 3 ? 0.5 : 0;
    const achieved = t < 1 ? 0 : t < 3 ? 0.5 * (1 - Math.exp(-(t - 1) / 0.1)) * 1.0 : 0;
    samples.push({ t, desired, achieved });
  }
  const m = measureStep(samples, 0, 0.5);
  assert.ok(m && m.rise_s > 0.1 && m.rise_s < 0.3, JSON.stringify(m));
  assert.equal(measureStep(samples, 0, 2), null); // no step that large
});

test("rolling series keeps 10 s and reports its rate", () => {
  const s = new RollingSeries(10);
  for (let k = 0; k <= 500; k++) s.push({ t: k * 0.04, v: k });
  assert.equal(s.total, 501);
  assert.ok(s.items[0].t >= 10);
  assert.ok(Math.abs(s.rateHz() - 25) < 0.01);
  assert.deepEqual(valueRange([], ["v"]), [-1, 1]);
  assert.equal(toPixelY(1, [0, 1], 100), 0);
});

test("sightings: merge, filter newest first, keys, selection, export URL, position", () => {
  let m = new Map();
  m = mergeSighting(m, { id: "a", time: "2024-01-01T00:00:01Z", status: "new", drone_id: 1, score: 0.9 });
  m = mergeSighting(m, { id: "b", time: "2024-01-01T00:00:02Z", status: "dismissed", drone_id: 2, score: 0.5 });
  assert.deepEqual(visibleSightings(m).map((s) => s.id), ["b", "a"]);
  assert.deepEqual(visibleSightings(m, { statuses: new Set(["new"]) }).map((s) => s.id), ["a"]);
  assert.deepEqual(visibleSightings(m, { minScore: 0.6 }).map((s) => s.id), ["a"]);
  assert.deepEqual(reviewAction("c"), { status: "confirmed" });
  assert.equal(reviewAction("x"), null);
  assert.equal(moveSelection(["a", "b", "c"], "c", 1), "c");
  assert.equal(moveSelection(["a", "b"], null, 1), "a");
  assert.equal(
    exportUrl("kml", { statuses: new Set(["new", "found"]), drone: 2, minScore: 0.5 }),
    "/api/sightings/export?format=kml&status=new&status=found&drone=2&min_score=0.5",
  );
  assert.equal(formatPosition({ lat_deg: -33.5, lon_deg: 151.25 }), "33.500000° S, 151.250000° E");
  assert.equal(formatPosition({ lat_deg: null, lon_deg: null, north_m: 3, east_m: -4 }), "3.0 m N, -4.0 m E of home");
});

test("tuning: loops use the agent's parameters; outcomes keep the old value unless applied", () => {
  for (const loop of LOOPS) for (const name of loop.params) assert.ok(DEFINITIONS.has(name), name);
  assert.equal(sliderStep(DEFINITIONS.get("RLL_RATE_P")), 0.01);
  assert.equal(sliderStep({ type: "int", minimum: 0, maximum: 15 }), 1);
  assert.deepEqual(changeOutcome(200, { value: 0.2 }, 0.1), { state: "applied", value: 0.2, reason: null });
  assert.deepEqual(changeOutcome(422, { message: "outside [0, 1]" }, 0.1), {
    state: "refused",
    value: 0.1,
    reason: "outside [0, 1]",
  });
  assert.equal(changeOutcome(504, {}, 0.1).state, "timeout");
  const values = new Map([["RLL_RATE_P", 0.3], ["ALT_P", 0.4]]);
  assert.deepEqual(restoreChanges({ RLL_RATE_P: 0.2, ALT_P: 0.4, BOGUS: 1 }, values), [["RLL_RATE_P", 0.2]]);
});

test("HUD numbers: climb rate, link quality, battery, altitude source", () => {
  const climb = new ClimbRate(1);
  climb.update(1, 0);
  assert.equal(climb.update(2, 1000), 1);
  assert.equal(linkQuality({ link: "ok" }, 0.4), "good");
  assert.equal(linkQuality({ link: "ok" }, 2.0), "weak");
  assert.equal(linkQuality({ link: "lost" }, 0.1), "lost");
  assert.equal(batteryText({ voltage_v: 11.74, remaining_pct: 55.2 }), "11.7 V · 55 %");
  assert.equal(batteryText(null), "–");
  assert.equal(altitudeM({ distance_m: 1.2, position: { relative_alt_m: 5 } }), 1.2);
  assert.equal(altitudeM({ distance_m: null, position: { relative_alt_m: 5 } }), 5);
});

test("alerts: one per new sighting, acknowledged one or all", () => {
  const seen = new Set();
  let alerts = raiseAlert([], seen, { id: "a", status: "new", drone_id: 1, score: 0.9 });
  assert.equal(alerts.length, 1);
  assert.equal(raiseAlert(alerts, seen, { id: "a", status: "new" }), alerts);
  alerts = raiseAlert(alerts, seen, { id: "b", status: "confirmed" });
  assert.equal(alerts.length, 1);
  alerts = raiseAlert(alerts, seen, { id: "c", status: "new", drone_id: 1, score: 0.8 });
  assert.deepEqual(acknowledge(alerts, "a").map((a) => a.id), ["c"]);
  assert.deepEqual(acknowledge(alerts), []);
});
