// The page of `hybridopt serve`: libraries, the reference at a speed (uPlot charts), the meshcat view, and jobs.
// Plain browser JavaScript against the service's own API; no build step. `window.gaitPage` exposes the state the
// browser test reads (the plotted reference's gait and a checksum of its numbers).
"use strict";

const $ = (sel) => document.querySelector(sel);
const page = { library: null, meta: null, reference: null, plotted: 0, checksum: null, job: null, viewGait: null };
window.gaitPage = page;
const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
  "#bcbd22", "#17becf"];
const charts = {};

async function api(path, options = {}) {
  const response = await fetch(path, options);
  const body = response.headers.get("content-type")?.includes("json") ? await response.json() : null;
  if (!response.ok) throw new Error(body?.detail ? JSON.stringify(body.detail) : `HTTP ${response.status}`);
  return body;
}

function cell(row, text, cls) {
  const td = row.insertCell();
  td.textContent = text;
  if (cls) td.className = cls;
  return td;
}

// ------------------------------------------------------------------------------------------------ libraries
async function loadLibraries(select) {
  const libs = await api("/libraries");
  const body = $("#libraries tbody");
  body.replaceChildren();
  for (const lib of libs) {
    const row = body.insertRow();
    row.dataset.library = lib.name;
    cell(row, lib.name);
    if (lib.error) { cell(row, lib.error, "bad"); continue; }
    cell(row, lib.robot);
    cell(row, lib.gaits);
    cell(row, `${lib.speed_min.toFixed(2)}–${lib.speed_max.toFixed(2)}`);
    const v = lib.verification;
    cell(row, v.state === "passed" ? `✓ ${v.passed}/${v.total}` : v.state === "pending" ? "checking…" :
      `✗ ${v.passed ?? 0}/${v.total ?? 0}`, v.state === "passed" ? "ok" : v.state === "pending" ? "muted" : "bad");
    row.addEventListener("click", () => selectLibrary(lib.name));
    if (lib.name === page.library) row.classList.add("selected");
  }
  const wanted = select ?? page.library ?? libs.find((l) => l.robot === "rabbit")?.name ?? libs[0]?.name;
  if (wanted && wanted !== page.library) await selectLibrary(wanted);
  if (libs.some((l) => l.verification?.state === "pending")) setTimeout(() => loadLibraries(), 3000);
}

async function selectLibrary(name) {
  page.library = name;
  for (const row of document.querySelectorAll("#libraries tbody tr")) {
    row.classList.toggle("selected", row.dataset.library === name);
  }
  page.meta = await api(`/libraries/${encodeURIComponent(name)}`);
  $("#library-name").textContent = `${name} (${page.meta.robot})`;
  const slider = $("#speed");
  slider.min = page.meta.speed_min;
  slider.max = page.meta.speed_max;
  slider.step = Math.max((page.meta.speed_max - page.meta.speed_min) / 200, 0.001);
  slider.value = (page.meta.speed_min + page.meta.speed_max) / 2;
  slider.disabled = false;
  for (const key of Object.keys(charts)) { charts[key].destroy(); delete charts[key]; }
  await updateReference();
  updateView();
}

// ------------------------------------------------------------------------------------------------ reference
let pending = null;
let inflight = false;

function scheduleReference() {
  $("#speed-value").textContent = Number($("#speed").value).toFixed(3);
  if (inflight) { pending = true; return; }
  updateReference();
}

async function updateReference() {
  if (!page.library) return;
  inflight = true;
  const speed = Number($("#speed").value);
  $("#speed-value").textContent = speed.toFixed(3);
  try {
    const query = new URLSearchParams({ speed, rate: 200, periods: 2, interpolate: $("#interpolate").checked });
    const ref = await api(`/libraries/${encodeURIComponent(page.library)}/reference?${query}`);
    page.reference = ref;
    drawReference(ref);
  } catch (err) {
    $("#reference-gait").textContent = `error: ${err.message}`;
  } finally {
    inflight = false;
    if (pending) { pending = null; updateReference(); }
  }
}

function chart(key, series, data, yRange) {
  const target = $(`#plot-${key}`);
  const width = Math.max(target.clientWidth || 600, 300);
  if (charts[key] && charts[key].series.length === series.length + 1) {
    charts[key].setData(data);
    return;
  }
  if (charts[key]) charts[key].destroy();
  const opts = {
    width, height: 190,
    scales: { x: { time: false }, ...(yRange ? { y: { range: yRange } } : {}) },
    axes: [{ label: "t (s)" }, {}],
    series: [{ label: "t" }, ...series.map((s, i) => ({ stroke: s.color ?? COLORS[i % COLORS.length],
      width: s.width ?? 1.5, dash: s.dash, label: s.label }))],
    legend: { live: false },
  };
  charts[key] = new uPlot(opts, data, target);
}

function columns(matrix, n) {
  const out = Array.from({ length: n }, () => new Array(matrix.length));
  matrix.forEach((row, k) => row.forEach((x, i) => { out[i][k] = x; }));
  return out;
}

function drawReference(ref) {
  const t = ref.t;
  const outputs = columns(ref.outputs, ref.output_names.length);
  chart("outputs", ref.output_names.map((label) => ({ label })), [t, ...outputs]);
  const limits = page.meta.effort_limit;
  const tau = columns(ref.tau, ref.joint_names.length);
  const ratio = limits ? tau.map((col, i) => col.map((x) => x / limits[i])) : tau;
  const ones = t.map(() => 1), minus = t.map(() => -1);
  chart("torques", [...ref.joint_names.map((label) => ({ label })),
    { label: "limit", color: "#b3261e", dash: [6, 4], width: 1 }, { label: "-limit", color: "#b3261e", dash: [6, 4], width: 1 }],
    [t, ...ratio, ones, minus], [-1.1, 1.1]);
  const forces = ref.contact_names.map((_, j) => ref.contact_force.map((f) => f[j][2]));
  chart("contacts", ref.contact_names.map((label) => ({ label })), [t, ...forces]);
  const shown = ref.interpolated ? `interpolated between ${ref.gaits.join(" and ")} (w = ${ref.weight.toFixed(3)})`
    : `nearest gait ${ref.gait}`;
  $("#reference-gait").textContent = `${shown}; step ${ref.step_duration.toFixed(3)} s, ${ref.step_length.toFixed(3)} m`;
  page.plotted += 1;
  page.checksum = ref.outputs.flat().reduce((a, b) => a + b, 0);
  document.body.dataset.plotted = page.plotted;
}

// ------------------------------------------------------------------------------------------------ 3-D view
function updateView() {
  if (!page.meta) return;
  const speed = Number($("#speed").value);
  const nearest = page.meta.gait_list.reduce((best, g) =>
    Math.abs(g.speed - speed) < Math.abs(best.speed - speed) ? g : best);
  if (nearest.name === page.viewGait && page.viewLibrary === page.library) return;
  page.viewGait = nearest.name;
  page.viewLibrary = page.library;
  $("#view-gait").textContent = `${page.library} / ${nearest.name} (${nearest.speed.toFixed(3)} m/s)`;
  $("#view").src = `/libraries/${encodeURIComponent(page.library)}/gaits/${encodeURIComponent(nearest.name)}/view`;
}

// ------------------------------------------------------------------------------------------------ jobs
function showRow(row) {
  const tr = $("#job-rows tbody").insertRow();
  const fmt = (x, d) => (x === null || x === undefined ? "-" : typeof x === "number" ? x.toPrecision(d) : x);
  for (const [value, digits] of [[row.speed.toFixed(3)], [row.status], [row.iterations], [fmt(row.time_s, 3)],
    [fmt(row.objective, 6)], [fmt(row.max_violation, 2)], [fmt(row.step_length, 4)], [fmt(row.step_duration, 4)]]) {
    cell(tr, digits ? value : String(value));
  }
}

function showState(job) {
  page.job = job;
  const status = $("#job-status");
  status.dataset.state = job.state;
  let text = `job ${job.id}: ${job.state}`;
  if (job.published) text += ` — published ${job.published}`;
  if (job.error) text += ` — ${job.error}`;
  if (job.failures?.length) text += `; failed: ${job.failures.map((f) => f.constraint ?? `${f.gait}: ${f.checks.join(", ")}`).join("; ")}`;
  status.textContent = text;
  status.className = job.state === "succeeded" ? "ok" : ["failed", "cancelled", "interrupted"].includes(job.state) ? "bad" : "muted";
}

async function submitJob(event) {
  event.preventDefault();
  const body = { problem: $("#job-problem").value.trim() };
  const speeds = $("#job-speeds").value.trim();
  if (speeds) body.speeds = speeds.split(/[\s,]+/).map(Number);
  if ($("#job-name").value.trim()) body.name = $("#job-name").value.trim();
  const headers = { "content-type": "application/json" };
  if ($("#job-token").value) headers.authorization = `Bearer ${$("#job-token").value}`;
  $("#job-rows tbody").replaceChildren();
  try {
    const job = await api("/jobs", { method: "POST", headers, body: JSON.stringify(body) });
    showState(job);
    const events = new EventSource(`/jobs/${job.id}/events`);
    events.addEventListener("row", (e) => showRow(JSON.parse(e.data)));
    events.addEventListener("state", (e) => showState(JSON.parse(e.data)));
    events.addEventListener("end", () => {
      events.close();
      if (page.job?.state === "succeeded") loadLibraries(page.job.published);
      refreshHealth();
    });
  } catch (err) {
    $("#job-status").textContent = `not submitted: ${err.message}`;
    $("#job-status").className = "bad";
  }
}

async function refreshHealth() {
  try {
    const h = await api("/health");
    $("#health").textContent = `${h.libraries} libraries · ${h.jobs.running} running, ${h.jobs.queued} queued`;
  } catch (err) {
    $("#health").textContent = `server unreachable (${err.message})`;
  }
}

$("#speed").addEventListener("input", scheduleReference);
$("#speed").addEventListener("change", updateView);
$("#interpolate").addEventListener("change", updateReference);
$("#job-form").addEventListener("submit", submitJob);
refreshHealth();
loadLibraries();
