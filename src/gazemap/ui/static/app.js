// The gazemap workbench page: a thin layer over the JSON endpoints (docs/workbench.md).
// No build step: plain ES module, canvas drawing, fetch and server-sent events.
import { RefPanel } from "./refpanel.js";
import { TablePanel } from "./table.js";

const $ = (id) => document.getElementById(id);
const STATUS_COLOUR = { mapped: "#2ca02c", occluded: "#ff7f0e", off_reference: "#ffd92f",
  not_visible: "#d62728", low_confidence: "#9e9e9e", outside_video: "#bbbbbb" };
const TRACK_COLOUR = { registered: "#2ca02c", tracked: "#74c476", corrected: "#74c476",
  repeated: "#a1d99b", lost: "#d62728" };

export async function api(path, options = {}) {
  const init = { ...options, headers: { ...(options.headers || {}) } };
  if (options.json !== undefined) {
    init.body = JSON.stringify(options.json);
    init.headers["Content-Type"] = "application/json";
  }
  const response = await fetch(path, init);
  const type = response.headers.get("content-type") || "";
  const data = type.includes("json") ? await response.json() : await response.text();
  if (!response.ok) throw new Error(data.error || `${response.status}`);
  return data;
}

export function say(text, ok = false) {
  const m = $("message");
  m.textContent = text;
  m.className = ok ? "ok" : "";
}

const state = { project: null, rid: null, info: null, frame: 0, result: null, overlay: null,
  fixations: [], fix: -1, playing: false, job: null };
let refPanel, tablePanel;

function rec() { return state.project.recordings.find((r) => r.id === state.rid); }

async function loadProject() {
  state.project = await api("/api/project");
  $("folder").textContent = state.project.folder;
  const list = $("recordings");
  list.replaceChildren(...state.project.recordings.map((r) => {
    const li = document.createElement("li");
    li.textContent = r.name;
    li.dataset.rid = r.id;
    li.className = r.id === state.rid ? "current" : "";
    li.onclick = () => selectRecording(r.id, 0);
    return li;
  }));
}

async function selectRecording(rid, frame) {
  state.rid = rid;
  state.result = null;
  state.fixations = [];
  state.fix = -1;
  await loadProject();
  await showInfo();
  $("slider").max = state.info.frame_count - 1;
  $("frame-no").max = state.info.frame_count - 1;
  $("occlusion").value = rec().occlusion || "auto";
  refPanel.setRecording(rid, rec());
  await loadResult();
  await seek(frame);
}

async function showInfo() {
  state.info = await api(`/api/recordings/${state.rid}/info`);
  const dl = $("info");
  dl.replaceChildren();
  for (const [k, v] of Object.entries(state.info.summary)) {
    const dt = document.createElement("dt"); dt.textContent = k.replaceAll("_", " ");
    const dd = document.createElement("dd"); dd.textContent = typeof v === "number" ? +v.toFixed(3) : v;
    dl.append(dt, dd);
  }
  $("problems").replaceChildren(...state.info.problems.map((p) => {
    const li = document.createElement("li"); li.textContent = p; return li;
  }));
  tablePanel.show(state.rid, state.info);
}

// A mapping made with another gaze clock offset than the table's now: its gaze is not
// drawn, the frame's gaze at the new offset is.
function stale() {
  return Boolean(state.result) && state.info.offset !== null && state.result.offset !== state.info.offset;
}

async function loadResult() {
  try {
    state.result = await api(`/api/recordings/${state.rid}/result`);
    state.fixations = await api(`/api/recordings/${state.rid}/fixations`);
  } catch (e) {
    state.result = null;
    state.fixations = [];
  }
  showResult();
  drawTimeline();
  showFixation();
  refPanel.setResult(state.result);
}

function showResult() {
  const r = state.result;
  const head = $("metrics").tHead, body = $("metrics").tBodies[0];
  head.replaceChildren(); body.replaceChildren();
  $("status-counts").textContent = "";
  $("dwell").replaceChildren();
  $("exports").replaceChildren();
  $("report-link").removeAttribute("href");
  if (!r) return;
  const total = Object.values(r.status_counts).reduce((a, b) => a + b, 0) || 1;
  $("status-counts").textContent = Object.entries(r.status_counts)
    .map(([k, v]) => `${k.replaceAll("_", " ")} ${(100 * v / total).toFixed(1)}%`).join(", ")
    + (r.corrections ? `; ${r.corrections} fixation(s) corrected by hand` : "")
    + (stale() ? `; mapped with the gaze clock offset ${r.offset.toFixed(3)} s, now ${state.info.offset.toFixed(3)} s: run again` : "");
  const cols = ["aoi", "reference", "dwell_time", "share_of_time", "visits", "fixation_count",
    "total_fixation_duration", "time_to_first_fixation"];
  const tr = document.createElement("tr");
  tr.append(...cols.map((c) => { const th = document.createElement("th"); th.textContent = c.replaceAll("_", " "); return th; }));
  head.append(tr);
  for (const row of r.aoi_metrics) {
    const tr = document.createElement("tr");
    tr.dataset.aoi = row.aoi;
    tr.append(...cols.map((c) => {
      const td = document.createElement("td");
      const v = row[c];
      td.textContent = v === null ? "" : typeof v === "number" ? +v.toFixed(3) : v;
      return td;
    }));
    body.append(tr);
  }
  drawDwell(r.aoi_metrics);
  $("report-link").href = `/api/recordings/${state.rid}/report`;
  for (const fmt of ["csv", "parquet", "eyetrace"]) {
    const a = document.createElement("a");
    a.href = `/api/recordings/${state.rid}/export/${fmt}.zip`;
    a.textContent = `${fmt} export`;
    $("exports").append(a, " ");
  }
}

function drawDwell(rows) {
  const svg = $("dwell"), ns = "http://www.w3.org/2000/svg";
  const most = Math.max(1e-9, ...rows.map((r) => r.dwell_time || 0));
  svg.setAttribute("height", 18 * rows.length + 4);
  rows.forEach((r, i) => {
    const bar = document.createElementNS(ns, "rect");
    bar.setAttribute("x", 130); bar.setAttribute("y", 2 + 18 * i); bar.setAttribute("height", 14);
    bar.setAttribute("width", Math.max(1, 300 * (r.dwell_time || 0) / most)); bar.setAttribute("fill", "#1f77b4");
    bar.classList.add("dwell-bar");
    const label = document.createElementNS(ns, "text");
    label.setAttribute("x", 0); label.setAttribute("y", 13 + 18 * i); label.setAttribute("font-size", 11);
    label.textContent = `${r.aoi} ${(r.dwell_time || 0).toFixed(2)} s`;
    svg.append(bar, label);
  });
}

async function seek(frame) {
  if (!state.info) return;
  frame = Math.max(0, Math.min(state.info.frame_count - 1, Math.round(frame)));
  state.frame = frame;
  $("slider").value = frame;
  $("frame-no").value = frame;
  $("frame-time").textContent = `${state.info.frame_times[frame].toFixed(3)} s`;
  const img = $("frame-img");
  const loaded = new Promise((resolve) => { img.onload = resolve; img.onerror = resolve; });
  img.src = `/api/recordings/${state.rid}/frames/${frame}.jpg?undistorted=${$("undistort").checked ? 1 : 0}`;
  const overlay = state.result && !stale() ? api(`/api/recordings/${state.rid}/overlay/${frame}`).catch(() => null)
    : api(`/api/recordings/${state.rid}/gaze?first=${frame}&stop=${frame + 1}`)
      .then((g) => ({ references: [], gaze: g.map((s) => ({ ...s, status: "unmapped" })) }));
  state.overlay = await overlay;
  await loaded;
  img.dataset.frame = frame;
  drawOverlay();
  drawTimeline();
  refPanel.setOverlay(state.overlay);
  api("/api/project/view", { method: "PUT", json: { recording: state.rid, frame } }).catch(() => {});
}

function drawOverlay() {
  const img = $("frame-img"), canvas = $("overlay");
  canvas.width = img.naturalWidth || 1;
  canvas.height = img.naturalHeight || 1;
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  const o = state.overlay;
  if (!o || $("undistort").checked) return; // overlays are in raw frame pixels
  const line = (pts, colour, width) => {
    ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.beginPath();
    pts.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
    ctx.stroke();
  };
  for (const ref of o.references) {
    line(ref.outline, "#00e5ff", 2);
    for (const a of ref.aois) line(a.outline, "#ffd92f", 1.5);
  }
  for (const s of o.gaze) {
    ctx.fillStyle = STATUS_COLOUR[s.status] || "#ff00ff";
    ctx.beginPath(); ctx.arc(s.x, s.y, 7, 0, 2 * Math.PI); ctx.fill();
  }
  const text = o.gaze.map((s) => s.status).join(", ");
  $("frame-status").textContent = o.references.length
    ? `located: ${o.references.map((r) => `${r.name} (${r.inliers} inliers)`).join(", ")}; gaze: ${text}`
    : `no reference located; gaze: ${text}`;
}

function drawTimeline() {
  const canvas = $("timeline"), r = state.result, n = state.info ? state.info.frame_count : 1;
  canvas.width = canvas.clientWidth || 600;
  const rows = r ? Object.entries(r.timeline) : [];
  canvas.height = Math.max(24, 20 * rows.length + 10);
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  const x = (f) => (f + 0.5) * canvas.width / n;
  rows.forEach(([name, t], i) => {
    const y = 4 + 20 * i, most = Math.max(1, ...t.inliers);
    t.frames.forEach((f, k) => {
      ctx.fillStyle = TRACK_COLOUR[t.status[k]] || "#888";
      ctx.fillRect(Math.floor(x(f - 0.5)), y, Math.ceil(canvas.width / n), 14);
    });
    ctx.strokeStyle = "#222"; ctx.beginPath();
    t.frames.forEach((f, k) => { const yy = y + 14 - 14 * t.inliers[k] / most; k ? ctx.lineTo(x(f), yy) : ctx.moveTo(x(f), yy); });
    ctx.stroke();
    ctx.fillStyle = "#000"; ctx.font = "11px sans-serif"; ctx.fillText(name, 3, y + 11);
  });
  if (r) {
    ctx.fillStyle = STATUS_COLOUR.occluded;
    for (const f of r.occluded_frames) ctx.fillRect(x(f) - 1, canvas.height - 5, 2, 5);
  }
  ctx.fillStyle = "#000";
  ctx.fillRect(x(state.frame) - 1, 0, 2, canvas.height);
}

function nextWhere(test) {
  const r = state.result;
  if (!r) return say("map the recording first");
  for (let f = state.frame + 1; f < state.info.frame_count; f++) if (test(f)) return seek(f);
  say("none after this frame", true);
}

function lostAt(f) {
  return Object.values(state.result.timeline).some((t) => { const k = t.frames.indexOf(f); return k >= 0 && t.status[k] === "lost"; });
}

let playTimer = null;
async function togglePlay() {
  state.playing = !state.playing;
  $("play").textContent = state.playing ? "pause" : "play";
  const step = async () => {
    if (!state.playing) return;
    const t0 = performance.now();
    await seek(state.frame + 1);
    if (state.frame >= state.info.frame_count - 1) { state.playing = false; $("play").textContent = "play"; return; }
    playTimer = setTimeout(step, Math.max(0, 1000 / state.info.frame_rate - (performance.now() - t0)));
  };
  if (state.playing) step(); else clearTimeout(playTimer);
}

async function runMapping() {
  try {
    await api(`/api/recordings/${state.rid}/settings`, { method: "PUT", json: { occlusion: $("occlusion").value } });
    const job = await api(`/api/recordings/${state.rid}/run`, { method: "POST" });
    state.job = job;
    $("cancel").disabled = false;
    say("mapping...", true);
    const events = new EventSource(`/api/jobs/${job.id}/events`);
    events.onmessage = async (e) => {
      const j = JSON.parse(e.data);
      $("progress").max = j.total || 1;
      $("progress").value = j.done;
      const left = j.seconds_left === null ? "?" : j.seconds_left.toFixed(0);
      $("progress-text").textContent = `${j.done}/${j.total} frames, ${j.frames_per_second} frames/s, ${left} s left`;
      if (j.state !== "running") {
        events.close();
        $("cancel").disabled = true;
        $("progress-text").textContent = `${j.state}: ${j.message}`;
        $("progress-text").dataset.state = j.state;
        if (j.state === "done") { say(j.message, true); await loadResult(); await seek(state.frame); }
        else say(j.message);
      }
    };
  } catch (e) { say(e.message); }
}

function showFixation() {
  const f = state.fixations[state.fix];
  const text = $("fix-text");
  if (!state.fixations.length) { text.textContent = "no fixations (map the recording first)"; refPanel.setFixation(null); return; }
  if (!f) { text.textContent = `${state.fixations.length} fixations: step through them`; refPanel.setFixation(null); return; }
  const c = f.correction;
  const where = c ? (c.off_reference ? "corrected: off the reference" : c.accepted ? "accepted"
    : `corrected: on ${c.reference}`)
    : f.reference ? `on ${f.reference}${f.aoi ? ` (${f.aoi})` : ""}` : "on no reference";
  const t0 = state.info.first_frame_time;
  text.textContent = `fixation ${state.fix + 1}/${state.fixations.length}: ` +
    `${(f.onset - t0).toFixed(3)}-${(f.offset - t0).toFixed(3)} s, ${where}`;
  text.dataset.corrected = c ? "1" : "0";
  refPanel.setFixation(f);
}

async function stepFixation(delta, uncorrected = false) {
  const n = state.fixations.length;
  if (!n) return;
  let k = state.fix;
  for (let i = 0; i < n; i++) {
    const next = Math.max(0, Math.min(n - 1, k + delta));
    if (next === k && i > 0) break;
    k = next;
    if (!uncorrected || !state.fixations[k].correction) break;
  }
  state.fix = k;
  showFixation();
  await seek(frameAtTime(state.fixations[k].onset));
}

function frameAtTime(timestamp) {
  // fixation times are on the recording's clock, frame_times from its first frame
  const t = timestamp - state.info.first_frame_time, times = state.info.frame_times;
  let lo = 0, hi = times.length - 1;
  while (lo < hi) { const mid = (lo + hi) >> 1; if (times[mid] < t) lo = mid + 1; else hi = mid; }
  return lo > 0 && Math.abs(times[lo - 1] - t) < Math.abs(times[lo] - t) ? lo - 1 : lo;
}

export async function correct(change) {
  const f = state.fixations[state.fix];
  if (!f) return say("choose a fixation first (next)");
  try {
    await api(`/api/recordings/${state.rid}/corrections`, { method: "PUT", json: { onset: f.onset, offset: f.offset, ...change } });
    const k = state.fix;
    await loadResult();
    state.fix = k;
    showFixation();
    say(change.revert ? "correction reverted" : change.accepted ? "fixation accepted" : "fixation corrected", true);
  } catch (e) { say(e.message); }
}

function keys(e) {
  if (["INPUT", "SELECT", "TEXTAREA"].includes(document.activeElement.tagName)) return;
  const second = Math.round(state.info ? state.info.frame_rate : 30);
  if (e.key === "ArrowRight") seek(state.frame + (e.shiftKey ? second : 1));
  else if (e.key === "ArrowLeft") seek(state.frame - (e.shiftKey ? second : 1));
  else if (e.key === " ") togglePlay();
  else if (e.key === "n") stepFixation(1);
  else if (e.key === "p") stepFixation(-1);
  else if (e.key === "u") stepFixation(1, true);
  else if (e.key === "a") correct({ accepted: true });
  else return;
  e.preventDefault();
}

async function browse(path) {
  try {
    const listing = await api(`/api/browse?path=${encodeURIComponent(path || "")}`);
    $("browse-path").textContent = listing.path || "folders opened";
    const items = [];
    if (listing.parent !== null) items.push(["..", listing.parent]);
    for (const f of listing.folders) items.push([f.split("/").pop() + "/", f]);
    $("browse").replaceChildren(...items.map(([label, p]) => {
      const li = document.createElement("li");
      li.textContent = label;
      li.onclick = () => { $("add-path").value = p; browse(p); };
      return li;
    }));
  } catch (e) { say(e.message); }
}

function wire() {
  $("add-button").onclick = async () => {
    try {
      const r = await api("/api/recordings", { method: "POST", json: { path: $("add-path").value } });
      say(`opened ${r.name}`, true);
      await selectRecording(r.id, 0);
    } catch (e) { say(e.message); }
  };
  $("browser").ontoggle = () => $("browser").open && browse("");
  $("prev").onclick = () => seek(state.frame - 1);
  $("next").onclick = () => seek(state.frame + 1);
  $("play").onclick = togglePlay;
  $("slider").oninput = () => seek(+$("slider").value);
  $("frame-no").onchange = () => seek(+$("frame-no").value);
  $("undistort").onchange = () => seek(state.frame);
  $("timeline").onclick = (e) => {
    const rect = $("timeline").getBoundingClientRect();
    seek(Math.floor((e.clientX - rect.left) / rect.width * state.info.frame_count));
  };
  $("next-lost").onclick = () => nextWhere(lostAt);
  $("next-occluded").onclick = () => nextWhere((f) => state.result.occluded_frames.includes(f));
  $("take-keyframe").onclick = async () => {
    try {
      const ref = await api(`/api/recordings/${state.rid}/keyframe`, { method: "POST", json: { frame: state.frame } });
      await loadProject();
      refPanel.setRecording(state.rid, rec(), ref.name);
      say(`frame ${state.frame} is the keyframe`, true);
    } catch (e) { say(e.message); }
  };
  $("run").onclick = runMapping;
  $("cancel").onclick = () => state.job && api(`/api/jobs/${state.job.id}/cancel`, { method: "POST" });
  $("fix-prev").onclick = () => stepFixation(-1);
  $("fix-next").onclick = () => stepFixation(1);
  $("fix-next-uncorrected").onclick = () => stepFixation(1, true);
  $("fix-off").onclick = () => correct({ off_reference: true });
  $("fix-accept").onclick = () => correct({ accepted: true });
  $("fix-revert").onclick = () => correct({ revert: true });
  document.addEventListener("keydown", keys);
  window.addEventListener("resize", drawTimeline);
}

async function start() {
  tablePanel = new TablePanel({ api, say, opened: (r) => selectRecording(r.id, 0),
    changed: async () => { await showInfo(); showResult(); await seek(state.frame); } });
  refPanel = new RefPanel({ api, say, correct, reload: async () => { await loadProject(); return rec(); },
    others: () => state.project.recordings.filter((r) => r.id !== state.rid).map((r) => r.id) });
  wire();
  await loadProject();
  const view = state.project.view || {};
  const known = state.project.recordings.some((r) => r.id === view.recording);
  if (known) await selectRecording(view.recording, view.frame || 0);
  else if (state.project.recordings.length) await selectRecording(state.project.recordings[0].id, 0);
  document.body.dataset.ready = "1";
}

start().catch((e) => say(e.message));
