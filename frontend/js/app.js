// Entry point: the session decides what is shown; one store, one WebSocket; components re-render
// from the store; actions come up as namespaced events and are turned into REST calls here.
import { api, request } from "./api.js";
import "./components/alert-banner.js";
import "./components/drone-list.js";
import "./components/hud.js";
import "./components/live-feed.js";
import "./components/login-form.js";
import "./components/map-view.js";
import "./components/sightings-list.js";
import "./components/tuning-panel.js";
import { connectLive } from "./live-socket.js";
import { acknowledge, raiseAlert } from "./logic/alerts.js";
import { RateMeter } from "./logic/frames.js";
import { applyMessage } from "./logic/live-messages.js";
import { changeOutcome, gainSet, PID_AXES, PID_STREAM, restoreChanges } from "./logic/params.js";
import { formatLatLon, formatPosition, mergeSighting, mergeSightings } from "./logic/sightings.js";
import { measureStep, stepMetrics } from "./logic/step-metrics.js";
import { Store } from "./store.js";

const SCREENS = ["live", "map", "sightings", "tuning"];
const ROLE_RANK = { viewer: 0, operator: 1, engineer: 2 };
const GAIN_SETS_KEY = "searchlight.gain-sets";
const STEP_SETTLE_MS = 800; // recorded after the step's end, so settling is seen

const store = new Store();
const $ = (selector) => document.querySelector(selector);
const seenSightings = new Set();
const frameRates = new Map();
let socket = null;
let tuning = null;
let tuningDrone = null;
let view = { step: { state: "idle" }, setMessage: "", plotAxis: "roll" };

function role() {
  return store.state.session?.operator?.role ?? null;
}

function can(needed) {
  const r = role();
  return r !== null && ROLE_RANK[r] >= ROLE_RANK[needed];
}

function screen() {
  const wanted = location.hash.replace("#", "");
  return SCREENS.includes(wanted) ? wanted : "live";
}

// --- rendering -------------------------------------------------------------------------------

let renderQueued = false;
function render() {
  if (renderQueued) return;
  renderQueued = true;
  requestAnimationFrame(() => {
    renderQueued = false;
    renderNow();
  });
}

function renderNow() {
  const s = store.state;
  const now = Date.now();
  const loggedIn = Boolean(s.session?.operator);
  const current = loggedIn ? screen() : "login";
  for (const id of ["login", ...SCREENS]) $(`#screen-${id}`).hidden = id !== current;
  for (const a of document.querySelectorAll(".tabs a")) {
    a.toggleAttribute("aria-current", a.dataset.screen === current);
    if (a.dataset.needs) a.hidden = !can(a.dataset.needs);
  }
  $(".tabs").hidden = !loggedIn;
  const connection = $("#connection");
  connection.dataset.state = s.connection;
  connection.textContent = s.connection === "open" ? "ground station connected" : s.connection;
  const op = s.session?.operator;
  $("#who").textContent = op
    ? `${op.username} (${op.role})${s.session.auth === "open-localhost" ? " · open demo mode" : ""}`
    : "";
  $("#logout").hidden = !op || s.session.auth === "open-localhost";
  if (!loggedIn) return;

  const drone = s.selectedDrone === null ? null : (s.drones.get(s.selectedDrone) ?? null);
  $("sl-drone-list").update(s.drones, now, s.selectedDrone);
  $("sl-hud").update(drone, now);
  $("sl-live-feed").update(s.selectedDrone === null ? null : (s.frames.get(s.selectedDrone) ?? null), now);
  $("sl-alert-banner").update(s.alerts);
  const newCount = [...s.sightings.values()].filter((x) => x.status === "new").length;
  $("#new-count").textContent = newCount ? String(newCount) : "";
  $("sl-sightings-list").update(s.sightings, s.selectedSighting, [...s.drones.keys()], can("operator"));
  $("sl-map-view").update(s.map, current === "map");
  renderMapSide(s);

  const forbidden = $("#screen-tuning .forbidden");
  forbidden.hidden = can("engineer");
  if (can("engineer")) {
    if (!tuning) {
      tuning = document.createElement("sl-tuning-panel");
      $("#screen-tuning").append(tuning);
    }
    if (current === "tuning" && drone && tuningDrone !== drone.id) openTuning(drone.id);
    tuning.update({
      drone,
      params: s.params,
      paramStatus: s.paramStatus,
      series: drone ? store.seriesFor(`${drone.id}:${tuning.plotAxis}`) : null,
      step: view.step,
      gainSets: loadGainSets(),
      setMessage: view.setMessage,
    });
  }
}

function renderMapSide(s) {
  const list = $("#map-drones");
  const rows = [...s.drones.values()].map((d) => {
    const p = d.position;
    return `drone ${d.id}: ${p ? formatLatLon(p.lat_deg, p.lon_deg) : "no fix"}`;
  });
  if ([...list.children].map((li) => li.textContent).join("\n") !== rows.join("\n")) {
    list.replaceChildren(...rows.map((text) => Object.assign(document.createElement("li"), { textContent: text })));
  }
  const selected = s.selectedSighting ? s.sightings.get(s.selectedSighting) : null;
  $("#map-selected").textContent = selected
    ? `${selected.id} · drone ${selected.drone_id} · ${selected.status} · ${formatPosition(selected.position)}`
    : "none";
}

// --- live data -------------------------------------------------------------------------------

function onMessage(message) {
  const s = store.state;
  switch (message.type) {
    case "snapshot":
    case "drone":
    case "link": {
      const drones = applyMessage(s.drones, message, Date.now());
      if (drones === s.drones) return;
      const change = { drones };
      if (s.selectedDrone === null || !drones.has(s.selectedDrone)) {
        change.selectedDrone = drones.size ? Math.min(...drones.keys()) : null;
      }
      if (message.type === "drone" && message.data.attitude) {
        store.seriesFor(`${message.data.id}:attitude`).push({
          t: performance.now() / 1000,
          roll: message.data.attitude.roll_deg,
          pitch: message.data.attitude.pitch_deg,
        });
      }
      store.update(change);
      return;
    }
    case "sighting": {
      const sighting = message.data;
      store.update({
        sightings: mergeSighting(s.sightings, sighting),
        alerts: raiseAlert(s.alerts, seenSightings, sighting),
      });
      return;
    }
    case "param_value": {
      const { drone, name, value } = message.data;
      if (drone !== tuningDrone) return;
      const params = new Map(s.params);
      params.set(name, value);
      store.update({ params });
      return;
    }
    case "pid": {
      const d = message.data;
      const axis = PID_AXES[String(d.axis)];
      if (!axis) return;
      store.seriesFor(`${d.drone}:${axis}`).push({
        t: performance.now() / 1000,
        desired: d.desired,
        achieved: d.achieved,
        p: d.p,
        i: d.i,
        d: d.d,
      });
      return;
    }
    case "map_select": {
      const id = message.data.sighting_id;
      if (id && id !== s.selectedSighting) store.update({ selectedSighting: id });
      return;
    }
    case "error":
      console.warn("the station did not understand a message:", message.data.message);
      return;
    default:
  }
}

function onFrame({ meta, jpeg }) {
  const s = store.state;
  const id = meta.drone_id;
  let meter = frameRates.get(id);
  if (!meter) frameRates.set(id, (meter = new RateMeter()));
  const now = Date.now();
  meter.tick(now);
  const previous = s.frames.get(id);
  // The video pauses while the page is hidden or another drone is shown: count, do not decode.
  let url = previous?.url ?? null;
  if (!document.hidden && id === s.selectedDrone) {
    if (url) URL.revokeObjectURL(url);
    url = URL.createObjectURL(new Blob([jpeg], { type: "image/jpeg" }));
  }
  const frames = new Map(s.frames);
  frames.set(id, { meta, url, count: (previous?.count ?? 0) + 1, fps: meter.rate(now), receivedAtMs: now });
  store.update({ frames });
}

// --- actions ---------------------------------------------------------------------------------

async function loadSightings() {
  try {
    const page = await api("/api/sightings?limit=500");
    for (const x of page.items) seenSightings.add(x.id);
    store.update({ sightings: mergeSightings(store.state.sightings, page.items) });
  } catch (e) {
    console.warn("sightings", e);
  }
}

async function loadMap() {
  try {
    store.update({ map: await api("/api/map") });
  } catch (e) {
    store.update({ map: { available: false, url: null, reason: e.message } });
  }
}

async function openTuning(droneId) {
  tuningDrone = droneId;
  store.update({ params: new Map(), paramStatus: new Map() });
  try {
    const list = await api(`/api/drones/${droneId}/params`);
    const params = new Map(list.map((p) => [p.name, p.value]));
    store.update({ params });
    // The plot needs PID_TUNING on every axis, at least 20 Hz: ask the drone for it.
    for (const [name, value] of Object.entries(PID_STREAM)) {
      if ((params.get(name) ?? 0) < value) await setParam(name, value);
    }
  } catch (e) {
    view.setMessage = `Could not read the parameters: ${e.message}`;
    tuningDrone = null;
    render();
  }
}

async function setParam(name, value) {
  const droneId = tuningDrone;
  if (droneId === null) return;
  const old = store.state.params.get(name);
  const pending = new Map(store.state.paramStatus);
  pending.set(name, { state: "pending", reason: null });
  store.update({ paramStatus: pending });
  let outcome;
  try {
    const { status, body } = await request(`/api/drones/${droneId}/params/${name}`, {
      method: "PUT",
      body: { value },
    });
    outcome = changeOutcome(status, body, old);
  } catch (e) {
    outcome = { state: "error", value: old, reason: e.message };
  }
  const params = new Map(store.state.params);
  if (outcome.value !== undefined && outcome.value !== null) params.set(name, outcome.value);
  const statuses = new Map(store.state.paramStatus);
  statuses.set(name, { state: outcome.state, reason: outcome.reason });
  store.update({ params, paramStatus: statuses });
}

async function runStep({ axis, size }) {
  const droneId = tuningDrone ?? store.state.selectedDrone;
  if (droneId === null) return;
  view.step = { state: "running", message: `step ${axis} ${size}…` };
  render();
  const since = performance.now() / 1000;
  const { status, body } = await request(`/api/drones/${droneId}/commands/step-test`, {
    method: "POST",
    body: { axis, size_deg: size, duration_s: 2 },
  });
  if (status !== 200) {
    view.step = { state: "refused", message: body?.message ?? body?.detail ?? `HTTP ${status}` };
    render();
    return;
  }
  await new Promise((resolve) => setTimeout(resolve, 2000 + STEP_SETTLE_MS));
  const metrics = axis === "yaw" ? yawStep(droneId, since, size) : angleStep(droneId, axis, since, size);
  view.step = metrics
    ? { state: "done", metrics, message: `${axis} step of ${size}: measured` }
    : { state: "no-data", message: "no samples of the step arrived (is PID_TUNING streaming?)" };
  render();
}

function yawStep(droneId, since, sizeDegS) {
  const samples = store.seriesFor(`${droneId}:yaw`).items;
  return measureStep(samples, since, (sizeDegS * Math.PI) / 180);
}

function angleStep(droneId, axis, since, sizeDeg) {
  // Roll and pitch steps are angle steps: measured on the attitude, from where it was at the command.
  const samples = store.seriesFor(`${droneId}:attitude`).items.filter((x) => x.t >= since - 0.2);
  if (samples.length < 5) return null;
  const initial = samples[0][axis];
  return stepMetrics(
    samples.map((x) => x.t),
    samples.map((x) => x[axis]),
    since,
    initial,
    initial + sizeDeg,
  );
}

function loadGainSets() {
  try {
    return JSON.parse(localStorage.getItem(GAIN_SETS_KEY) ?? "{}");
  } catch {
    return {};
  }
}

function saveGainSet(name) {
  const sets = loadGainSets();
  sets[name] = gainSet(store.state.params);
  localStorage.setItem(GAIN_SETS_KEY, JSON.stringify(sets));
  view.setMessage = `saved “${name}” (${Object.keys(sets[name]).length} gains)`;
  render();
}

async function restoreGainSet(name) {
  const saved = loadGainSets()[name];
  if (!saved) return;
  const changes = restoreChanges(saved, store.state.params);
  view.setMessage = `restoring “${name}”: ${changes.length} changes…`;
  render();
  for (const [param, value] of changes) await setParam(param, value);
  const refused = changes.filter(([param]) => store.state.paramStatus.get(param)?.state !== "applied");
  view.setMessage = refused.length
    ? `restored “${name}” except ${refused.map(([p]) => p).join(", ")}`
    : `restored “${name}”`;
  render();
}

async function review({ id, change }) {
  try {
    const out = await api(`/api/sightings/${encodeURIComponent(id)}`, { method: "PATCH", body: change });
    store.update({ sightings: mergeSighting(store.state.sightings, out) });
  } catch (e) {
    console.warn("review", e);
  }
}

function selectSighting(id, show = false) {
  store.update({ selectedSighting: id, alerts: acknowledge(store.state.alerts, id) });
  if (show) location.hash = "#sightings";
  request("/api/map/select", { method: "POST", body: { sighting_id: id } }).catch(() => {});
}

async function loadSession() {
  try {
    store.update({ session: await api("/api/session") });
  } catch {
    store.update({ session: { auth: "accounts", operator: null } });
  }
  if (store.state.session.operator && !socket) start();
}

function start() {
  socket = connectLive({ onMessage, onFrame, onState: (connection) => store.update({ connection }) });
  watchedDrone = undefined;
  watchSelectedDrone();
  loadSightings();
  loadMap();
}

// Video only of the drone on screen: the others' would cross the field link for nothing.
let watchedDrone;
function watchSelectedDrone() {
  const id = store.state.selectedDrone;
  if (!socket || id === watchedDrone) return;
  watchedDrone = id;
  socket.watch(id === null ? [] : [id]);
}

async function login({ username, password }) {
  const { status, body } = await request("/api/auth/login", { method: "POST", body: { username, password } });
  if (status !== 200) {
    $("sl-login-form").update(body?.message ?? body?.detail ?? `login failed (HTTP ${status})`);
    return;
  }
  $("sl-login-form").update(null);
  await loadSession();
}

document.addEventListener("drone:select", (e) => store.update({ selectedDrone: e.detail.id }));
document.addEventListener("sighting:select", (e) => selectSighting(e.detail.id, e.detail.show));
document.addEventListener("sighting:review", (e) => review(e.detail));
document.addEventListener("sightings:filter", render);
document.addEventListener("alert:acknowledge", () => store.update({ alerts: acknowledge(store.state.alerts) }));
document.addEventListener("gain:change", (e) => setParam(e.detail.name, e.detail.value));
document.addEventListener("tuning:axis", render);
document.addEventListener("step:run", (e) => runStep(e.detail));
document.addEventListener("gains:save", (e) => saveGainSet(e.detail.name));
document.addEventListener("gains:restore", (e) => restoreGainSet(e.detail.name));
document.addEventListener("login:submit", (e) => login(e.detail));
$("#logout").addEventListener("click", async () => {
  await request("/api/auth/logout", { method: "POST" });
  socket?.close();
  socket = null;
  location.reload();
});
window.addEventListener("hashchange", render);
store.addEventListener("store:change", render);
store.addEventListener("store:change", watchSelectedDrone);
// Ages tick between messages, and a silent drone must visibly age.
setInterval(render, 250);

loadSession();
// Every handler is attached: forms may be used (tests wait for this before typing).
document.documentElement.dataset.ready = "true";
