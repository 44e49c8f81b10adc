// The page: API key, upload form, job list (polled), 3D view of the selected job, metrics, downloads.
// State the e2e test reads is in data- attributes: #viewer[data-state] is empty | loading | ready |
// error, each job's <li> has data-job-id and data-status.

import * as api from "./api.js";
import { COLORMAP_CSS, MAX_PARSE_BYTES, METRES_PER_UNIT, parseCloud, pointToMeshDistances, subsample, summarize } from "./clouds.js";
import { PLYLoader } from "./vendor/three/addons/loaders/PLYLoader.js";
import { Viewer } from "./viewer.js";

const $ = (sel) => document.querySelector(sel);
const ACTIVE = new Set(["queued", "running"]);
const POLL_ACTIVE_MS = 1000;
const POLL_IDLE_MS = 5000;
// what the viewer needs beside the chosen mesh formats
const VIEWER_OUTPUTS = ["completed", "metrics", "preview"];
const INPUT_COLOR = 0xffa64d;
const COMPLETED_COLOR = 0x4dd2ff;
const DISTANCE_ATTRIBUTE = "_distance_to_scan"; // GLTFLoader lower-cases unknown attribute names

const state = {
  files: [],             // chosen, not yet submitted
  inputs: new Map(),     // job id -> File the user uploaded in this tab (the API does not serve inputs)
  jobs: [],
  selected: null,        // job id
  shown: null,           // job id whose mesh is in the viewer
  distances: null,       // { values: Float64Array, summary, max } for the input overlay
  pollTimer: null,
};
let viewer = null;

// ---------------------------------------------------------------- API key

function showKeyState() {
  $("#key-state").textContent = api.getKey() ? "key set for this tab" : "no key (loopback quickstart)";
  $("#api-key").value = "";
}

$("#key-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  api.setKey($("#api-key").value.trim());
  showKeyState();
  refresh();
});
$("#key-clear").addEventListener("click", () => {
  api.setKey("");
  showKeyState();
  refresh();
});

// ---------------------------------------------------------------- methods and the form

async function loadMethods() {
  const select = $("#method");
  try {
    const listing = await api.listMethods();
    const methods = listing.data;
    select.replaceChildren(...methods.map((m) => {
      const o = new Option(m.learned ? `${m.name} (learned)` : m.name, m.name);
      o.title = m.description;
      return o;
    }));
    // the registry's default, so a web user's first mesh is the one the CLI and the API give
    select.value = methods.some((m) => m.name === listing.default) ? listing.default : methods[0]?.name;
    const describe = () => {
      const m = methods.find((x) => x.name === select.value);
      $("#method-description").textContent = m ? m.description : "";
      const res = m?.options?.properties?.resolution;
      $("#resolution").placeholder = res?.default ? String(res.default) : "default";
      $("#resolution").disabled = !res;
    };
    select.addEventListener("change", describe);
    describe();
  } catch (err) {
    showError("#submit-error", err);
  }
}

function setFiles(files) {
  state.files = Array.from(files);
  $("#file-names").textContent = state.files.length
    ? state.files.map((f) => `${f.name} (${formatBytes(f.size)})`).join(", ")
    : "no file chosen";
}

const zone = $("#drop-zone");
zone.addEventListener("dragover", (ev) => { ev.preventDefault(); zone.classList.add("over"); });
zone.addEventListener("dragleave", () => zone.classList.remove("over"));
zone.addEventListener("drop", (ev) => {
  ev.preventDefault();
  zone.classList.remove("over");
  setFiles(ev.dataTransfer.files);
});
$("#file-input").addEventListener("change", (ev) => setFiles(ev.target.files));

$("#submit-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  hideError("#submit-error");
  if (!state.files.length) return showError("#submit-error", "choose a scan first");
  const button = $("#submit-button");
  button.disabled = true;
  try {
    const formats = [...document.querySelectorAll("#formats input:checked")].map((i) => i.value);
    const options = {
      method: $("#method").value,
      completion: $("#completion").value,
      outputs: [...formats, ...VIEWER_OUTPUTS].join(","),
    };
    // an empty field is left to the server's default (the method's own, or what the file says)
    for (const name of ["resolution", "units", "up", "faces"]) {
      const value = $(`#${name}`).value;
      if (value) options[name] = value;
    }
    if ($("#lod").checked) options.lod = "true";
    const jobs = await api.submit(state.files, options);
    // a batch answers its jobs in submission order; match by name anyway
    const byName = new Map(state.files.map((f) => [f.name, f]));
    for (const job of jobs) state.inputs.set(job.id, byName.get(job.input?.filename) || state.files[0]);
    select(jobs[0].id);
    setFiles([]);
    $("#file-input").value = "";
    await refresh();
  } catch (err) {
    showError("#submit-error", err);
  } finally {
    button.disabled = false;
  }
});

// ---------------------------------------------------------------- job list

async function refresh() {
  clearTimeout(state.pollTimer);
  try {
    state.jobs = await api.listJobs();
    hideError("#jobs-error");
    renderJobs();
    const job = state.jobs.find((j) => j.id === state.selected);
    if (job) renderSelected(job);
  } catch (err) {
    showError("#jobs-error", err);
  }
  const active = state.jobs.some((j) => ACTIVE.has(j.status));
  $("#jobs-state").textContent = active ? "(updating every second)" : "";
  state.pollTimer = setTimeout(refresh, active ? POLL_ACTIVE_MS : POLL_IDLE_MS);
}

function jobItem(job) {
  const li = document.createElement("li");
  li.className = "job" + (job.id === state.selected ? " selected" : "");
  li.dataset.jobId = job.id;
  li.dataset.status = job.status;
  const name = job.input?.filename || job.id.slice(0, 8);
  li.innerHTML = `
    <div class="row"><span class="name"></span><span class="badge"></span></div>
    <div class="row muted"><span class="meta"></span><span class="stage"></span></div>`;
  li.querySelector(".name").textContent = name;
  li.querySelector(".badge").textContent = job.status;
  li.querySelector(".badge").classList.add(job.status);
  li.querySelector(".name").title = `${name} — job ${job.id}`;
  li.querySelector(".meta").textContent = `${job.method} · ${job.options?.resolution ?? "?"}³`;
  li.querySelector(".stage").textContent = ACTIVE.has(job.status)
    ? `${job.stage} ${Math.round(job.progress * 100)}%`
    : job.timings?.job_total != null ? `${job.timings.job_total.toFixed(1)} s` : "";
  if (ACTIVE.has(job.status)) {
    const bar = document.createElement("progress");
    bar.max = 1;
    bar.value = job.progress;
    const cancel = document.createElement("button");
    cancel.type = "button";
    cancel.className = "cancel";
    cancel.textContent = job.cancel_requested ? "cancelling…" : "cancel";
    cancel.disabled = !!job.cancel_requested;
    cancel.addEventListener("click", (ev) => {
      ev.stopPropagation();
      api.cancelJob(job.id).then(refresh).catch((err) => showError("#jobs-error", err));
    });
    li.append(bar, cancel);
  }
  if (job.error) {
    const e = document.createElement("div");
    e.className = "error job-error";
    e.textContent = `${job.error.code}: ${job.error.message || ""}`;
    li.append(e);
  }
  li.addEventListener("click", () => select(job.id));
  return li;
}

function renderJobs() {
  const list = $("#jobs");
  const items = [];
  const batches = new Map();
  for (const job of state.jobs) {
    if (!job.batch_id) { items.push(jobItem(job)); continue; }
    let group = batches.get(job.batch_id);
    if (!group) {
      group = { li: document.createElement("li"), ul: document.createElement("ul"), jobs: [] };
      group.li.className = "batch";
      group.li.dataset.batchId = job.batch_id;
      group.li.append(document.createElement("div"), group.ul);
      group.li.firstChild.className = "head";
      batches.set(job.batch_id, group);
      items.push(group.li);
    }
    group.jobs.push(job);
    group.ul.append(jobItem(job));
  }
  for (const [id, g] of batches) {
    const counts = {};
    for (const j of g.jobs) counts[j.status] = (counts[j.status] || 0) + 1;
    g.li.firstChild.textContent = `batch ${id.slice(0, 8)} · ${g.jobs.length} jobs · ` +
      Object.entries(counts).map(([s, n]) => `${n} ${s}`).join(", ");
  }
  list.replaceChildren(...items);
  if (!items.length) list.innerHTML = '<li class="muted">no jobs yet</li>';
}

function select(id) {
  state.selected = id;
  document.querySelectorAll(".job").forEach((li) => li.classList.toggle("selected", li.dataset.jobId === id));
  const job = state.jobs.find((j) => j.id === id);
  if (job) renderSelected(job);
  else api.getJob(id).then(renderSelected).catch((err) => showError("#jobs-error", err));
}

// ---------------------------------------------------------------- the selected job

function renderSelected(job) {
  $("#viewer-title").textContent = `${job.input?.filename || "job"} · ${job.method} · ${job.status}`;
  renderDownloads(job);
  renderMetrics(job);
  if (job.status === "succeeded" && state.shown !== job.id) showJob(job);
  else if (job.status !== "succeeded") {
    setViewerState(job.status === "failed" ? "error" : "empty",
      job.status === "failed" ? `failed: ${job.error?.code}: ${job.error?.message || ""}` : `${job.status}: ${job.stage}`);
    if (state.shown !== job.id) { viewer?.clear(); state.shown = null; }
  }
}

function renderDownloads(job) {
  const box = $("#downloads");
  // the list is re-rendered on every poll: keep the same buttons while nothing changed
  const signature = `${job.id}:${(job.artifacts || []).map((a) => a.sha256).join(",")}`;
  if (box.dataset.signature === signature) return;
  box.dataset.signature = signature;
  if (!job.artifacts?.length) { box.textContent = "none"; return; }
  box.replaceChildren(...job.artifacts.map((a) => {
    const b = document.createElement("button");
    b.type = "button";
    b.dataset.artifact = a.name;
    b.textContent = `${a.name} (${formatBytes(a.size)})`;
    b.title = `sha256 ${a.sha256}`;
    b.addEventListener("click", () => api.downloadArtifact(a.url, a.name).catch((err) => showError("#jobs-error", err)));
    return b;
  }));
}

function renderMetrics(job) {
  const rows = [];
  const add = (k, v) => rows.push([k, v]);
  add("status", job.status + (job.error ? ` (${job.error.code})` : ""));
  add("input", `${job.input?.filename} · ${job.input?.format} · ${formatBytes(job.input?.bytes || 0)}`);
  if (job.timings?.job_total != null) add("job seconds", job.timings.job_total.toFixed(2));
  for (const [k, v] of Object.entries(job.metrics || {})) {
    if (k === "timings") continue;
    if (v && typeof v === "object" && !Array.isArray(v)) {
      for (const [k2, v2] of Object.entries(v)) if (typeof v2 !== "object" || v2 === null) add(`${k}.${k2}`, v2);
    } else add(k, v);
  }
  $("#metrics-table tbody").replaceChildren(...rows.map(([k, v]) => {
    const tr = document.createElement("tr");
    tr.dataset.key = k;
    tr.innerHTML = "<td></td><td></td>";
    tr.firstChild.textContent = k;
    tr.lastChild.textContent = formatValue(v);
    return tr;
  }));
}

async function showJob(job) {
  state.shown = job.id;
  state.distances = null;
  setViewerState("loading", "loading mesh.glb …");
  $("#distance-table tbody").replaceChildren();
  $("#legend").hidden = true;
  const artifact = (name) => job.artifacts.find((a) => a.name === name);
  try {
    viewer ??= new Viewer($("#viewer-canvas"));
    const glb = artifact("mesh.glb");
    if (!glb) throw new Error("the job has no mesh.glb (outputs did not include glb)");
    const mesh = await viewer.showMesh(await api.fetchArtifact(glb.url));
    if (state.shown !== job.id) return; // another job was selected meanwhile
    const factor = METRES_PER_UNIT[job.metrics?.units] ?? 1;
    // scan frame and units -> the mesh's centred, upright metre frame
    const [r0, r1, r2, r3, r4, r5, r6, r7, r8] = mesh.toViewer;
    const [cx, cy, cz] = mesh.centre;
    const centred = (points) => {
      const out = new Float64Array(points.length);
      for (let i = 0; i < points.length; i += 3) {
        const x = points[i] * factor, y = points[i + 1] * factor, z = points[i + 2] * factor;
        out[i] = r0 * x + r1 * y + r2 * z - cx;
        out[i + 1] = r3 * x + r4 * y + r5 * z - cy;
        out[i + 2] = r6 * x + r7 * y + r8 * z - cz;
      }
      return out;
    };
    const notes = [];
    // completed points: an artifact of methods with completion
    const completed = artifact("completed.ply");
    setToggle("#show-completed", !!completed);
    if (completed) {
      const geometry = new PLYLoader().parse(await api.fetchArtifact(completed.url));
      viewer.showPoints("completed", centred(geometry.getAttribute("position").array), { color: COMPLETED_COLOR });
      viewer.setVisible("completed", $("#show-completed").checked);
    }
    // input points: only the file this tab uploaded, in a format the page parses
    const file = state.inputs.get(job.id);
    const parsed = file ? await parseCloud(file) : null;
    setToggle("#show-input", !!parsed);
    if (parsed) {
      const points = centred(subsample(parsed.points));
      viewer.showPoints("input", points, { color: INPUT_COLOR });
      viewer.setVisible("input", $("#show-input").checked);
      const values = pointToMeshDistances(points, mesh.vertices, mesh.faces);
      const summary = summarize(values);
      state.distances = { values, summary, max: summary.p95 || summary.max || 1 };
      renderDistances(summary, job);
      if (points.length < parsed.points.length) notes.push(`input overlay: ${points.length / 3} of ${parsed.points.length / 3} points (random subset)`);
    } else {
      notes.push(file
        ? `input points: ${file.name} is not a format this page parses (PLY, PCD, XYZ up to ${formatBytes(MAX_PARSE_BYTES)}); the service does not serve the input back`
        : "input points: only shown for scans uploaded from this tab (the service does not serve the input back)");
    }
    // per-vertex distances the GLB may carry
    const meshDistances = viewer.vertexScalar(DISTANCE_ATTRIBUTE);
    setToggle("#color-distance", !!(state.distances || meshDistances));
    applyColouring();
    $("#input-note").textContent = notes.join(" · ");
    setViewerState("ready", "");
  } catch (err) {
    setViewerState("error", `could not show the mesh: ${err.describe ? err.describe() : err.message}`);
  }
}

function renderDistances(s, job) {
  const rows = [["points", s.points], ["mean", formatLength(s.mean)], ["median", formatLength(s.median)],
    ["p95", formatLength(s.p95)], ["max", formatLength(s.max)]];
  const fid = job.metrics?.input_fidelity;
  if (fid) {
    const f = METRES_PER_UNIT[fid.units || job.metrics.units] ?? 1;
    rows.push(["service mean / p95", `${formatLength(fid.mean * f)} / ${formatLength(fid.p95 * f)} (cleaned points)`]);
  }
  $("#distance-table tbody").replaceChildren(...rows.map(([k, v]) => {
    const tr = document.createElement("tr");
    tr.dataset.key = k;
    tr.innerHTML = "<td></td><td></td>";
    tr.firstChild.textContent = k;
    tr.lastChild.textContent = String(v);
    return tr;
  }));
  const table = $("#distance-table");
  table.dataset.meanM = String(s.mean);
  table.dataset.p95M = String(s.p95);
}

function applyColouring() {
  if (!viewer) return;
  const on = $("#color-distance").checked && !$("#color-distance").disabled;
  const legend = $("#legend");
  legend.hidden = true;
  if (state.distances) {
    viewer.colourPoints("input", on ? state.distances.values : null, state.distances.max, INPUT_COLOR);
    if (on) showLegend(state.distances.max, "input point → mesh distance (0 to p95)");
  }
  const meshDistances = viewer.vertexScalar(DISTANCE_ATTRIBUTE);
  if (meshDistances) {
    const max = percentile(meshDistances, 0.95);
    viewer.colourMesh(on ? DISTANCE_ATTRIBUTE : null, max);
    if (on && !state.distances) showLegend(max, "mesh vertex → scan distance (from the GLB)");
  }
}

function showLegend(max, caption) {
  $("#legend").hidden = false;
  $("#legend-bar").style.background = COLORMAP_CSS;
  $("#legend-min").textContent = "0";
  $("#legend-max").textContent = formatLength(max);
  $("#legend-caption").textContent = caption;
}

function setToggle(sel, available) {
  $(sel).disabled = !available;
  $(sel).parentElement.title = available ? "" : "not available for this job";
}

$("#show-mesh").addEventListener("change", (ev) => viewer?.setVisible("mesh", ev.target.checked));
$("#show-input").addEventListener("change", (ev) => viewer?.setVisible("input", ev.target.checked));
$("#show-completed").addEventListener("change", (ev) => viewer?.setVisible("completed", ev.target.checked));
$("#color-distance").addEventListener("change", applyColouring);

function setViewerState(name, message) {
  $("#viewer").dataset.state = name;
  $("#viewer").dataset.jobId = state.shown || "";
  $("#viewer-message").textContent = message;
  $("#viewer-message").hidden = !message;
}

// ---------------------------------------------------------------- formatting and errors

function showError(sel, err) {
  const box = $(sel);
  box.textContent = typeof err === "string" ? err : err.describe ? err.describe() : String(err.message || err);
  if (err && err.status === 401) box.textContent += " — enter an API key above (c2r3d keys create --tenant NAME)";
  if (err && err.details && Object.keys(err.details).length) box.title = JSON.stringify(err.details);
  box.hidden = false;
}

function hideError(sel) {
  $(sel).hidden = true;
  $(sel).textContent = "";
}

function formatBytes(n) {
  if (n < 1024) return `${n} B`;
  const units = ["KiB", "MiB", "GiB", "TiB"];
  let i = -1;
  do { n /= 1024; i++; } while (n >= 1024 && i < units.length - 1);
  return `${n.toFixed(n < 10 ? 1 : 0)} ${units[i]}`;
}

function formatLength(m) {
  if (!Number.isFinite(m)) return String(m);
  if (Math.abs(m) >= 1) return `${m.toPrecision(4)} m`;
  if (Math.abs(m) >= 1e-3) return `${(m * 1e3).toPrecision(3)} mm`;
  return `${(m * 1e6).toPrecision(3)} µm`;
}

function formatValue(v) {
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : v.toPrecision(4);
  if (Array.isArray(v)) return v.map(formatValue).join(", ");
  return v === null || v === undefined ? "—" : String(v);
}

function percentile(values, q) {
  const s = Float64Array.from(values).sort();
  return s[Math.floor(q * (s.length - 1))] || 1;
}

// ---------------------------------------------------------------- start

document.body.dataset.ready = "false";
showKeyState();
setViewerState("empty", "Select a finished job to see its mesh.");
await loadMethods();
await refresh();
document.body.dataset.ready = "true";
