/* deltaplan console: points editor, segments, trajectory, PLC and recorded runs.
 * Plain JavaScript (no build step, no framework); plots with the locally served plotly.js.
 * Everything the planner computes comes from the console backend, which asks the services
 * over the bus: this file only shows it and edits the points. */
"use strict";

// The points table's columns come from the server (/api/info `columns`, shared.points.columns):
// CELL_COLS the table's cells, LIMITS the per-point TCP limit overrides, NUMERIC the number columns,
// FLAGS the on / off columns (a checkbox), CHOICES the columns of a few words (a drop-down: blank
// and each word).
let COLUMNS = [], CELL_COLS = [], LIMITS = [], NUMERIC = new Set(), FLAGS = new Set(), CHOICES = {};
// How the table's header shows a column (words only: which columns there are is the server's)
const HEADINGS = {
  name: ["Name", "A short name for the point, e.g. A, Pick, Home"],
  rho: ["Blend radius", "Blend radius: the path rounds the corner at this point within this distance. 0 = stop at the point."],
  arc: ["Arc", "Tick on the middle point of a 3-point arc (previous point, this point, next point)."],
  q4: ["q4", "Wrist angle q4. Leave q4 and q5 blank to let the wrist move smoothly between the points that define them."],
  q5: ["q5", "Wrist angle q5."],
  v: ["Speed v", "Speed at the end of the line arriving at this point (only where the corner is blended). Blank = the speed limit."],
  v_blend: ["Blend speed", "Speed in the middle of the blend at this point. Blank = no slow-down."],
  p: ["Slow-down p", "Relative slow-down of the blend (0 to 1): its middle speed is (1 - p) times its entry speed. Instead of a blend speed."],
  frame: ["Frame", "The work-object frame this point's x, y, z are given in (the frames are defined below the table). Blank = the robot's base frame."],
  move: ["Move", "How the robot gets to this point: blank or lin = a straight line, circ = the arc flag, ptp = a joint move (all axes on one S-curve; the path follows the joints)."],
  axis_x: ["Tool axis x", "The direction of the tool's axis (x, y, z, any length, in the point's frame) instead of q4 / q5: the planner solves the wrist angles. Give all three or none."],
  axis_y: ["Tool axis y", "The tool axis direction's y."],
  axis_z: ["Tool axis z", "The tool axis direction's z (straight down: 0, 0, -1)."],
};

function setColumns(columns) {
  COLUMNS = columns;
  CELL_COLS = columns.filter(c => !c.limit).map(c => c.name);
  LIMITS = columns.filter(c => c.limit).map(c => c.name);
  NUMERIC = new Set(columns.filter(c => c.kind === "number").map(c => c.name));
  FLAGS = new Set(columns.filter(c => c.kind === "flag").map(c => c.name));
  CHOICES = Object.fromEntries(columns.filter(c => c.kind === "choice").map(c => [c.name, c.choices || []]));
  const head = $("points-head");
  head.textContent = "";
  head.append(el("th", {class: "idx", text: "#"}));
  for (const c of columns.filter(c => !c.limit)) {
    const [words, title] = HEADINGS[c.name] || [c.name, ""];
    const th = el("th", title ? {title} : {}, words);
    if (c.unit && c.kind === "number") th.append(" ", el("span", {class: "unit"}, `[${c.unit}]`));
    head.append(th);
  }
  head.append(el("th", {class: "acts", text: "Order / delete"}));
}
const STORE = "deltaplan-console-v1";
// a session's axis limits: five cells each (A1..A5; blank = the robot's), rows of #axis-limits
const AXIS_SETTINGS = ["axis_v_max", "axis_a_max", "axis_j_max"];
const WRIST_LEN = 0.03;  // m: length of the tool-axis line in the 3D views
const LIMIT_SCALE = 4;   // an axis limit beyond this many times the plotted values starts hidden
const LIVE_ROBOT_LATE_MS = 400;  // a live pose no progress update drew is drawn this late

const S = {
  info: null,
  points: [],
  settings: {v_max: "", a_max: "", j_max: "", cycle: "", strict: false, path_limits: false,
    axis_v_max: ["", "", "", "", ""], axis_a_max: ["", "", "", "", ""], axis_j_max: ["", "", "", "", ""]},
  frames: "",           // the work-object frames, one a line: NAME origin=X,Y,Z rpy=RX,RY,RZ (m, deg)
  plan: null,           // the last plan (or the opened recording)
  planSegments: null,   // segments of a failed plan (the segmenter's answer), else null
  stale: false,         // points or settings changed since the plan
  error: null,          // the last planning error (from the backend)
  page: "points",
  group: "tcp",
  quantity: "velocity",
  recorded: null,       // {robot, run} when the plan shown was opened from Runs
  exec: {run: null, source: null, last: null, finishedAt: null},
  planning: false,
  who: null,            // {login, user, role, tls}: from /api/session
  started: false,
};

const $ = (id) => document.getElementById(id);
const el = (tag, attrs = {}, ...kids) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    else if (k === "text") e.textContent = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (v !== undefined && v !== null && v !== false) e.setAttribute(k, v === true ? "" : v);
  }
  for (const kid of kids) if (kid !== null && kid !== undefined) e.append(kid);
  return e;
};
const fmt = (x, d = 3) => (x === null || x === undefined || Number.isNaN(x)) ? "–" : Number(x).toFixed(d);
const fmtg = (x, d = 4) => (x === null || x === undefined) ? "" : String(Number(Number(x).toPrecision(d)));
const num = (s) => {
  if (s === null || s === undefined) return null;
  let t = String(s).trim();
  if (t === "") return null;
  if (t.includes(",") && !t.includes(".")) t = t.replace(",", ".");
  const v = Number(t);
  return Number.isFinite(v) ? v : NaN;
};

// ====================================================================== backend

async function call(method, url, body) {
  const opts = {method, headers: {}};
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  let res;
  try {
    res = await fetch(url, opts);
  } catch (e) {
    return {ok: false, status: 0, data: {error: {message: "The console does not answer.", text: "The console does not answer: is it still running?"}}};
  }
  let data = null;
  try { data = await res.json(); } catch (e) { data = {error: {message: `HTTP ${res.status}`}}; }
  if (res.status === 401 && url !== "/api/login") showLogin(data.error && data.error.text);
  return {ok: res.ok, status: res.status, data};
}

// ====================================================================== login

const isViewer = () => !!(S.who && S.who.login && S.who.role !== "operator");

function showLogin(message) {
  S.who = S.who ? {...S.who, user: null, role: null} : null;
  $("login").classList.remove("hidden");
  const err = $("login-error");
  err.textContent = message || "";
  err.classList.toggle("hidden", !message);
  $("login-password").value = "";
  $("login-password").focus();
}

async function login(e) {
  e.preventDefault();
  const btn = $("login-submit");
  btn.disabled = true;
  const r = await call("POST", "/api/login", {user: $("login-user").value.trim(), password: $("login-password").value});
  btn.disabled = false;
  if (!r.ok) {
    showLogin((r.data.error && (r.data.error.text || r.data.error.message)) || `HTTP ${r.status}`);
    return;
  }
  S.who = r.data;
  $("login").classList.add("hidden");
  $("login-password").value = "";
  renderWho();
  if (!S.started) startApp(); else refreshInfo();
  if (S.exec.resume) { S.exec.resume = false; startWatching(); }   // the live view the 401 stopped
}

async function logout() {
  await call("POST", "/api/logout", {});
  stopWatching();
  showLogin("You have logged out.");
}

function renderWho() {
  const w = S.who;
  $("who").classList.toggle("hidden", !(w && w.login && w.user));
  if (w && w.user) $("who-text").textContent = `${w.user} (${w.role})`;
  document.body.classList.toggle("viewer", isViewer());
  $("plan-btn").disabled = isViewer() || S.planning;
  $("plan-btn").title = isViewer() ? "Viewers may look, not plan: log in as an operator" : "";
  if (S.started) renderPlc();
}

function toast(text, ms = 2600) {
  const t = $("toast");
  t.textContent = text;
  t.classList.remove("hidden");
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => t.classList.add("hidden"), ms);
}

// ====================================================================== persistence

function save() {
  try { localStorage.setItem(STORE, JSON.stringify({points: S.points, settings: S.settings, frames: S.frames})); } catch (e) { /* private mode */ }
}
function load() {
  try {
    const d = JSON.parse(localStorage.getItem(STORE) || "null");
    if (d && Array.isArray(d.points)) S.points = d.points;
    if (d && d.settings) Object.assign(S.settings, d.settings);
    for (const k of AXIS_SETTINGS) if (!Array.isArray(S.settings[k]) || S.settings[k].length !== 5) S.settings[k] = ["", "", "", "", ""];
    if (d && typeof d.frames === "string") S.frames = d.frames;
  } catch (e) { /* ignore */ }
}

function blankRow(name) {
  const r = {name};
  for (const c of CELL_COLS.concat(LIMITS)) if (c !== "name") r[c] = FLAGS.has(c) ? false : (c === "rho" ? "0" : "");
  return r;
}
function nextName() {
  const used = new Set(S.points.map(p => p.name));
  for (let i = 0; i < 26 * 27; i++) {
    const n = i < 26 ? String.fromCharCode(65 + i) : String.fromCharCode(64 + Math.floor(i / 26)) + String.fromCharCode(65 + i % 26);
    if (!used.has(n)) return n;
  }
  return `P${S.points.length + 1}`;
}

// ====================================================================== navigation

function show(page) {
  S.page = page;
  for (const p of ["points", "segments", "trajectory", "runs"]) {
    $(`page-${p}`).classList.toggle("hidden", p !== page);
    $(`tab-${p}`).classList.toggle("active", p === page);
  }
  if (page === "points") renderPreview();
  if (page === "segments") { renderSegments(); renderSpeedPlot(); }
  if (page === "trajectory") renderTrajectory();
  if (page === "runs") loadRuns();
  window.scrollTo(0, 0);
}

// ====================================================================== points table

function renderPoints() {
  const body = $("points-body");
  body.textContent = "";
  $("points-empty").classList.toggle("hidden", S.points.length > 0);
  const err = S.error;
  S.points.forEach((p, i) => {
    const tr = el("tr", {"data-row": i});
    tr.append(el("td", {class: "idx", text: String(i + 1)}));
    for (const c of CELL_COLS) {
      const td = el("td", FLAGS.has(c) ? {class: "center"} : {});
      if (FLAGS.has(c)) {
        const cb = el("input", {type: "checkbox", "data-col": c, "aria-label": `${c} at row ${i + 1}`});
        cb.checked = !!p[c];
        cb.addEventListener("change", () => { p[c] = cb.checked; changed(); });
        td.append(cb);
      } else if (CHOICES[c]) {
        const words = CHOICES[c].includes(p[c] ?? "") ? CHOICES[c] : CHOICES[c].concat([p[c]]);
        const sel = el("select", {"data-col": c, "aria-label": `${c} at row ${i + 1}`},
          el("option", {value: "", text: ""}), ...words.map(w => el("option", {value: w, text: w})));
        sel.value = p[c] ?? "";
        sel.addEventListener("change", () => { p[c] = sel.value; changed(); });
        td.append(sel);
      } else {
        const inp = el("input", {type: "text", "data-col": c, value: p[c] ?? "", class: c === "name" ? "name" : "",
          inputmode: NUMERIC.has(c) ? "decimal" : undefined, "aria-label": `${c} at row ${i + 1}`, spellcheck: "false"});
        inp.addEventListener("input", () => { p[c] = inp.value; checkCell(inp, c); changed(); });
        checkCell(inp, c);
        td.append(inp);
      }
      tr.append(td);
    }
    const acts = el("td", {class: "acts"},
      el("button", {class: "btn icon", title: "Move up", "aria-label": `move row ${i + 1} up`, disabled: i === 0, onclick: () => move(i, -1)}, "\u2191"),
      el("button", {class: "btn icon", title: "Move down", "aria-label": `move row ${i + 1} down`, disabled: i === S.points.length - 1, onclick: () => move(i, 1)}, "\u2193"),
      el("button", {class: "btn icon danger", title: "Delete this point", "aria-label": `delete row ${i + 1}`, onclick: () => removeRow(i)}, "\u2715"));
    tr.append(acts);
    body.append(tr);
    if (err && err.row === i) {
      tr.classList.add("err");
      const col = err.column || err.field;
      if (col) {
        const inp = tr.querySelector(`[data-col="${col}"]`);
        if (inp) inp.classList.add("bad");
      }
      body.append(el("tr", {class: "err-msg", "data-error-row": i},
        el("td", {colspan: String(CELL_COLS.length + 2)}, errorWords(err))));
    }
  });
}

function errorWords(err) {
  const where = err.field_words ? `${capital(err.field_words)}: ` : "";
  const span = el("span", {}, `${err.point ? "Point " + err.point + " \u2014 " : ""}${where}${err.text || err.message}`);
  if (err.segment) span.append(el("span", {class: "hint-line"}, ` (segment ${err.segment}; see Segments)`));
  return span;
}
const capital = (s) => s ? s.charAt(0).toUpperCase() + s.slice(1) : s;

function checkCell(inp, c) {
  let bad = false;
  if (NUMERIC.has(c)) {
    const v = num(inp.value);
    bad = Number.isNaN(v);
    inp.title = bad ? "Not a number: type e.g. 0.05" : "";
  }
  inp.classList.toggle("bad", bad || inp.classList.contains("srv-bad"));
}

function move(i, d) {
  const j = i + d;
  if (j < 0 || j >= S.points.length) return;
  [S.points[i], S.points[j]] = [S.points[j], S.points[i]];
  S.error = null;
  changed(true);
}
function removeRow(i) {
  S.points.splice(i, 1);
  S.error = null;
  changed(true);
}

function changed(structural = false) {
  if (S.plan || S.recorded) S.stale = true;
  if (structural) S.reshaped = true;  // rows added, removed or moved: the segments' points moved too
  save();
  if (structural) renderPoints();
  schedulePreview();
  renderStatus();
  if (S.page === "segments") renderSegments();
}

// ====================================================================== import / export

async function importFile(file) {
  const text = await file.text();
  const r = await call("POST", "/api/points/parse", {csv: text, filename: file.name});
  const box = $("import-msg");
  box.classList.remove("hidden", "ok");
  if (!r.ok) {
    const e = r.data.error || {};
    const where = [e.line ? `line ${e.line}` : "", e.column ? `column ${e.column}` : ""].filter(Boolean).join(", ");
    box.textContent = `${file.name} was not imported: ${where ? where + ": " : ""}${e.text || e.message}`;
    return;
  }
  S.points = r.data.points;
  applyFileLimits(r.data.settings);
  setFrames(r.data.frames);
  S.error = null;
  S.plan = null; S.planSegments = null; S.recorded = null; S.stale = false;
  box.classList.add("ok");
  box.textContent = `Imported ${S.points.length} points from ${file.name}.`;
  setTimeout(() => box.classList.add("hidden"), 4000);
  changed(true);
}

function setFrames(text) {
  // the frame lines of a points file (an example's, an imported one's, a recorded run's)
  S.frames = text || "";
  $("set-frames").value = S.frames;
}

function applyFileLimits(settings) {
  // the limits line of a points file (an example's or an imported one's) fills the limit fields
  if (!settings) return;
  for (const k of LIMITS) {
    S.settings[k] = settings[k] ?? "";
    $(`set-${k}`).value = S.settings[k];
  }
}

async function loadExampleList() {
  const r = await call("GET", "/api/examples");
  if (!r.ok || !r.data.examples || !r.data.examples.length) return;
  const sel = $("example-name");
  sel.replaceChildren(...r.data.examples.map(e => el("option", {value: e.name, text: e.name, title: e.title})));
  sel.value = r.data.examples.some(e => e.name === "pick_and_place") ? "pick_and_place" : r.data.examples[0].name;
}

async function loadExample() {
  const name = $("example-name").value || "pick_and_place";
  if (S.points.length && !confirm(`Replace the points in the table by the example ${name}?`)) return;
  const r = await call("GET", `/api/examples/${encodeURIComponent(name)}`);
  const box = $("import-msg");
  if (!r.ok) {
    box.classList.remove("hidden", "ok");
    box.textContent = `The example was not loaded: ${(r.data.error || {}).message || "no answer"}`;
    return;
  }
  S.points = r.data.points.map(row => ({...blankRow(row.name), ...row}));
  applyFileLimits(r.data.settings);
  setFrames(r.data.frames);
  S.error = null; S.recorded = null;
  changed(true);
}

async function exportCsv() {
  const r = await call("POST", "/api/points/csv", {points: S.points, settings: settingsForPlan(), frames: S.frames});
  if (!r.ok) { toast(r.data.error.message); return; }
  const blob = new Blob([r.data.csv], {type: "text/csv"});
  const a = el("a", {href: URL.createObjectURL(blob), download: "points.csv"});
  document.body.append(a);
  a.click();
  setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
}

// ====================================================================== settings

function axisInput(k, i) { return $(`set-${k}-${i}`); }

function bindAxisLimits() {
  for (const k of AXIS_SETTINGS) {
    const row = document.querySelector(`#axis-limits tr[data-setting="${k}"]`);
    for (let i = 0; i < 5; i++) {
      const inp = el("input", {type: "text", inputmode: "decimal", id: `set-${k}-${i}`, "data-setting": k, "data-axis": String(i)});
      inp.value = S.settings[k][i] ?? "";
      inp.addEventListener("input", () => {
        S.settings[k][i] = inp.value;
        const v = num(inp.value);
        const bad = Number.isNaN(v) || (v !== null && v <= 0);     // above the robot's: the server's 422
        inp.classList.toggle("bad", bad);
        $("axis-limits-err").textContent = bad ? `A${i + 1}: type a positive number, or leave it blank.` : "";
        changed();
      });
      row.append(el("td", {}, inp));
    }
  }
}

function axisLimitsForPlan() {
  const out = {};
  for (const k of AXIS_SETTINGS) out[k] = S.settings[k].some(c => String(c ?? "").trim() !== "") ? S.settings[k].slice() : null;
  return out;
}

function bindSettings() {
  for (const k of ["v_max", "a_max", "j_max", "cycle"]) {
    const inp = $(`set-${k}`);
    inp.value = S.settings[k] ?? "";
    inp.addEventListener("input", () => {
      S.settings[k] = inp.value;
      const v = num(inp.value);
      const bad = Number.isNaN(v) || (v !== null && v <= 0);
      inp.classList.toggle("bad", bad);
      inp.parentElement.querySelector(".field-err").textContent = bad ? "Type a positive number, or leave it blank." : "";
      changed();
    });
  }
  for (const k of ["strict", "path_limits"]) {
    const f = $(`set-${k}`);
    f.checked = !!S.settings[k];
    f.addEventListener("change", () => { S.settings[k] = f.checked; changed(); });
  }
  bindAxisLimits();
  const fr = $("set-frames");
  fr.value = S.frames;
  fr.addEventListener("input", () => { S.frames = fr.value; changed(); });
}

function settingsPlaceholders() {
  if (!S.info) return;
  const d = S.info.defaults;
  $("set-v_max").placeholder = `robot: ${fmtg(d.v_max)}`;
  $("set-a_max").placeholder = `robot: ${fmtg(d.a_max)}`;
  $("set-j_max").placeholder = `robot: ${fmtg(d.j_max)}`;
  $("set-cycle").placeholder = `robot: ${fmtg(d.cycle * 1000)}`;
  for (const k of AXIS_SETTINGS) for (let i = 0; i < 5; i++) {
    const inp = axisInput(k, i);
    if (inp && d[k]) inp.placeholder = `robot: ${fmtg(d[k][i])}`;
  }
}

function settingsForPlan() {
  const cyc = num(S.settings.cycle);
  return {v_max: S.settings.v_max, a_max: S.settings.a_max, j_max: S.settings.j_max,
    cycle: (cyc === null || Number.isNaN(cyc)) ? S.settings.cycle : cyc / 1000,
    strict: !!S.settings.strict, path_limits: !!S.settings.path_limits, ...axisLimitsForPlan()};
}

function markSettingError(err) {
  for (const k of ["v_max", "a_max", "j_max", "cycle"]) {
    const inp = $(`set-${k}`);
    const mine = err && err.setting === k;
    inp.classList.toggle("bad", mine);
    inp.parentElement.querySelector(".field-err").textContent = mine ? (err.text || err.message) : "";
  }
  let axisErr = "";
  for (const k of AXIS_SETTINGS) for (let i = 0; i < 5; i++) {
    const mine = !!err && err.setting === k && (err.axis === undefined || err.axis === null || err.axis === i);
    axisInput(k, i).classList.toggle("bad", mine);
    if (mine) axisErr = err.text || err.message;
  }
  $("axis-limits-err").textContent = axisErr;
}

// ====================================================================== planning

async function plan() {
  if (S.planning) return;
  if (S.points.length < 2) {
    showBanner("Add at least two points before planning.");
    show("points");
    return;
  }
  S.planning = true;
  const btn = $("plan-btn");
  btn.disabled = true;
  btn.textContent = "Planning…";
  $("plan-status").className = "plan-status";
  $("plan-status").textContent = "Planning through the services…";
  const r = await call("POST", "/api/plan", {points: S.points, settings: settingsForPlan(), frames: S.frames});
  S.planning = false;
  btn.disabled = isViewer();
  btn.innerHTML = "&#9654; Plan trajectory";
  hideBanner();
  markSettingError(null);
  S.reshaped = false;
  if (r.ok) {
    S.plan = r.data; S.planSegments = null; S.error = null; S.stale = false; S.recorded = null;
    S.scrub = 0; S.robotAt = null;
    stopWatching();
    S.exec = {run: r.data.run, source: null, last: null, finishedAt: null};
  } else {
    S.error = r.data.error || {message: "planning failed"};
    S.planSegments = r.data.segments || null;
    S.plan = null;
    const e = S.error;
    if (e.setting) markSettingError(e);
    const here = (e.setting || (e.segment_index !== undefined && e.segment_index !== null)) ? "segments"
      : (e.row !== undefined && e.row !== null ? "points" : null);
    const msg = (e.point ? `Point ${e.point}: ` : e.segment ? `Segment ${e.segment}: ` : "") +
      (e.field_words && !e.setting ? capital(e.field_words) + ": " : "") + (e.text || e.message);
    showBanner(msg, here && here !== S.page ? {label: here === "points" ? "Show the point" : "Show the segment", page: here} : null);
  }
  renderAll();
  if (!r.ok && S.page === "points") {
    const row = document.querySelector("#points-body tr.err");
    if (row) row.scrollIntoView({block: "center"});
  }
}

function showBanner(text, action, kind) {
  const b = $("banner");
  b.textContent = "";
  b.className = "banner" + (kind ? " " + kind : "");
  b.append(el("span", {text}));
  if (action) b.append(el("button", {class: "btn small", onclick: () => show(action.page)}, action.label));
}
function hideBanner() { $("banner").classList.add("hidden"); }

function renderStatus() {
  const st = $("plan-status");
  st.className = "plan-status";
  if (S.planning) return;
  if (S.error && !S.plan) {
    st.classList.add("bad");
    st.textContent = S.error.kind === "transport" ? "Planning did not happen: the services did not answer (see below)."
      : "The points cannot be planned yet: see the message below.";
  } else if (!S.plan) {
    st.innerHTML = "Enter the points, then press <b>Plan trajectory</b>.";
  } else if (S.stale) {
    st.classList.add("stale");
    st.textContent = "Changed since the last plan: press Plan trajectory again.";
  } else {
    const p = S.plan;
    const base = `${p.recorded ? "Recorded run" : "Planned"}: ${fmt(p.duration, 2)} s, ${p.segments.length} segments, ${p.samples} samples`;
    if (p.ok) { st.classList.add("ok"); st.textContent = `${base} \u2014 every limit is kept.`; }
    else { st.classList.add("bad"); st.textContent = `${base} \u2014 ${p.violation_count} limit${p.violation_count === 1 ? "" : "s"} broken: see Trajectory.`; }
  }
  const badge = $("tab-trajectory").querySelector(".badge");
  if (badge) badge.remove();
  if (S.plan && !S.plan.ok) $("tab-trajectory").append(el("span", {class: "badge", text: String(S.plan.violation_count)}));
}

function renderAll() {
  renderPoints();
  renderStatus();
  if (S.page === "points") renderPreview();
  if (S.page === "segments") { renderSegments(); renderSpeedPlot(); }
  if (S.page === "trajectory") renderTrajectory();
}

// ====================================================================== 3D

function framesByName() {
  // the frames field's frames, name -> {o: origin [m], r: R = Rz Ry Rx (rows)}, for the preview
  // (the planner's rule is shared/frames.py; tests/services/console/test_browser.py checks that the
  // preview puts every point where the planned path has it); a line that does not parse is skipped
  const out = {};
  for (const line of (S.frames || "").split("\n")) {
    const m = line.replace(/^#\s*frame\s*:/i, "").trim().match(/^(\S+)(.*)$/);
    if (!m) continue;
    const o = (m[2].match(/origin=(\S+)/) || [])[1], a = (m[2].match(/rpy=(\S+)/) || [])[1] || "0,0,0";
    const ov = (o || "").split(",").map(Number), av = a.split(",").map(v => Number(v) * Math.PI / 180);
    if (ov.length !== 3 || av.length !== 3 || ov.concat(av).some(v => !Number.isFinite(v))) continue;
    const [cx, sx, cy, sy, cz, sz] = [Math.cos(av[0]), Math.sin(av[0]), Math.cos(av[1]), Math.sin(av[1]), Math.cos(av[2]), Math.sin(av[2])];
    out[m[1]] = {o: ov, r: [[cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
      [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx], [-sy, cy * sx, cy * cx]]};
  }
  return out;
}

function inBase(p, x, y, z, frames) {
  // a typed point's position in the base frame (its frame cell names one of the frames field's)
  const f = p.frame ? frames[String(p.frame).trim()] : null;
  if (!f) return [x, y, z];
  return f.r.map((row, k) => f.o[k] + row[0] * x + row[1] * y + row[2] * z);
}

function pointsXYZ() {
  const out = {x: [], y: [], z: [], text: [], idx: []};
  const frames = framesByName();
  S.points.forEach((p, i) => {
    const [x, y, z] = inBase(p, num(p.x), num(p.y), num(p.z), frames);
    if ([x, y, z].some(v => v === null || Number.isNaN(v))) return;
    out.x.push(x); out.y.push(y); out.z.push(z); out.text.push(p.name || `#${i + 1}`); out.idx.push(i);
  });
  return out;
}

function wristTrace(points) {
  // points: [{pos:[x,y,z], dir:[..]|null}]
  const x = [], y = [], z = [];
  for (const p of points) {
    if (!p.dir) continue;
    x.push(p.pos[0], p.pos[0] + WRIST_LEN * p.dir[0], null);
    y.push(p.pos[1], p.pos[1] + WRIST_LEN * p.dir[1], null);
    z.push(p.pos[2], p.pos[2] + WRIST_LEN * p.dir[2], null);
  }
  return {type: "scatter3d", mode: "lines", x, y, z, name: "Tool axis (q4, q5)", line: {color: "#f28e2b", width: 5}, hoverinfo: "skip"};
}

function tablePointsWithDirs() {
  const out = [];
  const frames = framesByName();
  for (const p of S.points) {
    const [x, y, z] = inBase(p, num(p.x), num(p.y), num(p.z), frames), q4 = num(p.q4), q5 = num(p.q5);
    if ([x, y, z].some(v => v === null || Number.isNaN(v))) continue;
    let dir = null;
    if (q4 !== null && q5 !== null && !Number.isNaN(q4) && !Number.isNaN(q5)) {
      const a = q4 * Math.PI / 180, b = q5 * Math.PI / 180;
      dir = [Math.sin(b) * Math.cos(a), Math.sin(b) * Math.sin(a), -Math.cos(b)];
    }
    out.push({pos: [x, y, z], dir});
  }
  return out;
}

function cameraFor(xs, ys) {
  // look across the path's main horizontal direction, from a little above
  const n = xs.length;
  if (n < 2) return {eye: {x: 1.4, y: -1.4, z: 0.8}};
  const mx = xs.reduce((a, b) => a + b, 0) / n, my = ys.reduce((a, b) => a + b, 0) / n;
  let sxx = 0, syy = 0, sxy = 0;
  for (let i = 0; i < n; i++) { const dx = xs[i] - mx, dy = ys[i] - my; sxx += dx * dx; syy += dy * dy; sxy += dx * dy; }
  const ang = 0.5 * Math.atan2(2 * sxy, sxx - syy);       // main direction
  let ex = -Math.sin(ang), ey = Math.cos(ang);             // perpendicular to it
  if (ey > 0) { ex = -ex; ey = -ey; }                      // from the operator's side (negative y)
  const r = 1.9;
  return {eye: {x: r * ex + 0.35 * Math.cos(ang), y: r * ey + 0.35 * Math.sin(ang), z: 0.9}};
}

// point names as scene annotations (drawn as SVG: WebGL text of scatter3d comes out tiny when the
// labels change after the first drawing)
const labels = (names, xs, ys, zs) => names.map((t, i) => ({x: xs[i], y: ys[i], z: zs[i], text: `<b>${escapeHtml(t)}</b>`,
  showarrow: false, yshift: 16, font: {size: 14, color: "#1d2733"}, bgcolor: "rgba(255,255,255,.6)"}));
const escapeHtml = (t) => String(t).replace(/[&<>"]/g, c => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"}[c]));

const scene = (xs = [], ys = [], annotations = []) => ({
  xaxis: {title: {text: "x [m]"}}, yaxis: {title: {text: "y [m]"}}, zaxis: {title: {text: "z [m]"}},
  aspectmode: "data", camera: cameraFor(xs, ys), annotations});

function schedulePreview() {
  // typing redraws the 3D preview once the keys rest, not on every key
  clearTimeout(schedulePreview.timer);
  schedulePreview.timer = setTimeout(renderPreview, 120);
}

function renderPreview() {
  if (S.page !== "points") return;
  const P = pointsXYZ();
  const traces = [];
  if (S.plan && S.plan.series) {
    const s = S.plan.series;
    traces.push({type: "scatter3d", mode: "lines", x: s.pos[0], y: s.pos[1], z: s.pos[2], name: S.stale ? "Path (previous plan)" : "Planned path",
      line: {color: S.stale ? "#b0b8c4" : "#1f6feb", width: 5}, hoverinfo: "skip"});
  }
  traces.push({type: "scatter3d", mode: "lines+markers", x: P.x, y: P.y, z: P.z, text: P.text, name: "Points",
    line: {color: "#9aa5b1", width: 2, dash: "dash"}, marker: {size: 5, color: "#1d2733"},
    hovertemplate: "%{text}<br>x %{x} m<br>y %{y} m<br>z %{z} m<extra></extra>"});
  traces.push(wristTrace(tablePointsWithDirs()));
  if (S.error && S.error.row !== undefined && S.error.row !== null) {
    const k = P.idx.indexOf(S.error.row);
    if (k >= 0) traces.push({type: "scatter3d", mode: "markers", x: [P.x[k]], y: [P.y[k]], z: [P.z[k]], name: "Point with a problem",
      marker: {size: 11, color: "#c62828", symbol: "circle-open", line: {width: 4, color: "#c62828"}}, hoverinfo: "name"});
  }
  Plotly.react("preview3d", traces, {margin: {l: 0, r: 0, t: 10, b: 0}, scene: scene(P.x, P.y, labels(P.text, P.x, P.y, P.z)), uirevision: "preview",
    legend: {x: 0, y: 1, bgcolor: "rgba(255,255,255,.7)"}, font: {size: 13}}, {responsive: true, displaylogo: false});
}

// ====================================================================== segments page

function currentSegments() {
  if (S.plan) return S.plan.segments;
  return S.planSegments || [];
}

function segmentViolations(seg) {
  return (S.plan && !S.stale) ? (seg.violations || []) : [];
}

function renderSegments() {
  const body = $("segments-body");
  body.textContent = "";
  const segs = currentSegments();
  $("segments-empty").classList.toggle("hidden", segs.length > 0);
  const err = S.error;
  const lim = (S.plan && S.plan.settings) || null;
  const foreign = !!(S.recorded && !S.recorded.loaded);  // a recorded run's segments, not the table's
  const editable = !S.reshaped && !foreign;
  const note = $("segments-reshaped");
  note.classList.toggle("hidden", !(segs.length && !editable));
  note.textContent = foreign ? "These are the segments of a recorded run: load its points into the editor (Trajectory page) to change them."
    : "Points were added, removed or moved since this plan: press Plan trajectory to edit the segments again.";
  for (const s of segs) {
    const tr = el("tr", {"data-seg": s.index});
    const viols = segmentViolations(s);
    const p = (editable && s.point !== null && s.point !== undefined) ? S.points[s.point] || null : null;
    tr.append(el("td", {class: "idx", text: String(s.index + 1)}));
    const kind = segmentKind(s.kind);
    tr.append(el("td", {class: "segcell"}, el("span", {class: "segname", text: s.name}), el("span", {class: "kind", text: kind.word})));
    tr.append(el("td", {class: "num", text: fmt(s.length, 4)}));
    tr.append(el("td", {class: "num", text: s.t_start !== null && s.t_start !== undefined ? `${fmt(s.t_start, 2)} – ${fmt(s.t_end, 2)}` : "–"}));
    // the speed this segment's point defines: end of a line into a blend = v, middle of a blend = v_blend
    const speedTd = el("td", {});
    const next = segs[s.index + 1];
    // the planner chooses the speeds left blank and lowers given ones where a limit needs it: say which it used
    const used = (given, u) => (s.v_used && u !== null && u !== undefined && Math.abs(u - given) > 1e-9 * Math.max(1, Math.abs(given)))
      ? [el("div", {class: "fixed used-speed", text: `planned at ${fmtg(u)} m/s`})] : [];
    if (p && kind.corner) {
      speedTd.append(limitInput(p, "v_blend", fmtg(s.v_mid), `blend speed of ${s.name}`), el("div", {class: "fixed", text: "middle of the blend"}),
                     ...used(s.v_mid, s.v_used && s.v_used.mid),
                     // or the thesis's relative slow-down p (0..1): the middle at (1 - p) of the entry speed
                     limitInput(p, "p", "", `slow-down p of ${s.name}`), el("div", {class: "fixed", text: "or slow-down p (0–1)"}));
    } else if (p && kind.end_speed && next && segmentKind(next.kind).corner && next.point === s.point) {
      speedTd.append(limitInput(p, "v", fmtg(s.v_end), `end speed of ${s.name}`), el("div", {class: "fixed", text: "end of the line"}),
                     ...used(s.v_end, s.v_used && s.v_used.end));
    } else {
      speedTd.append(el("span", {class: "fixed", text: kind.fixed}));
    }
    tr.append(speedTd);
    for (const k of LIMITS) {
      const td = el("td", {});
      if (p) td.append(limitInput(p, k, lim ? fmtg(lim[k]) : fmtg(s[k]), `${k} of ${s.name}`));
      else td.append(el("span", {class: "num", text: fmtg(s[k])}));
      tr.append(td);
    }
    tr.append(el("td", {class: "num", text: s.peak_speed !== null && s.peak_speed !== undefined ? fmt(s.peak_speed, 4) : "–"}));
    const check = el("td", {});
    const segErr = err && err.segment_index === s.index;
    if (viols.length) check.append(el("span", {class: "bad-mark", text: `\u2716 ${viols.length} limit${viols.length > 1 ? "s" : ""} broken`}));
    else if (segErr) check.append(el("span", {class: "bad-mark", text: "\u2716 cannot be planned"}));
    else if (S.plan && !S.stale) check.append(el("span", {class: "ok-mark", text: "\u2714 ok"}));
    else check.append(el("span", {class: "fixed", text: "–"}));
    tr.append(check);
    body.append(tr);
    if (viols.length || segErr) {
      tr.classList.add("err");
      const cell = el("td", {colspan: "10"});
      if (segErr) cell.append(el("div", {}, capital(err.text || err.message), err.hint ? el("span", {class: "hint-line", text: ` \u2014 ${err.hint}`}) : null));
      for (const v of viols) cell.append(el("div", {text: v.text}));
      for (const h of [...new Set(viols.map(v => v.hint))]) cell.append(el("div", {class: "hint-line", text: `What to do: ${h}`}));
      body.append(el("tr", {class: "err-msg", "data-seg-error": s.index}, cell));
    }
  }
}

function limitInput(point, key, placeholder, label) {
  const inp = el("input", {type: "text", inputmode: "decimal", value: point[key] ?? "", placeholder: placeholder || "",
    "data-limit": key, "aria-label": label, spellcheck: "false"});
  inp.addEventListener("input", () => {
    point[key] = inp.value;
    const v = num(inp.value);
    inp.classList.toggle("bad", Number.isNaN(v) || (v !== null && v < 0));
    if (S.plan) S.stale = true;
    save();
    renderStatus();
  });
  inp.addEventListener("change", () => renderSegments());  // a line and its blend share the point
  return inp;
}

function focusSegment(index) {
  show("segments");
  const tr = document.querySelector(`#segments-body tr[data-seg="${index}"]`);
  if (tr) {
    tr.scrollIntoView({block: "center"});
    tr.classList.remove("flash"); void tr.offsetWidth; tr.classList.add("flash");
  }
}

function boundaryShapes(segs, yref = "paper") {
  const shapes = [];
  for (const s of segs.slice(1)) if (s.t_start !== null) shapes.push({type: "line", xref: "x", yref, x0: s.t_start, x1: s.t_start, y0: 0, y1: 1, line: {color: "#9aa5b1", width: 1, dash: "dot"}});
  return shapes;
}
function segmentLabels(segs) {
  if (segs.length > 14) return [];
  return segs.filter(s => s.t_start !== null).map(s => ({x: (s.t_start + s.t_end) / 2, y: 1.0, xref: "x", yref: "paper", yanchor: "bottom",
    text: s.name, showarrow: false, font: {size: 12, color: "#384656"}, textangle: segs.length > 7 ? -30 : 0}));
}
function violationShapes(viols) {
  return viols.map(v => ({type: "line", xref: "x", yref: "paper", x0: v.t, x1: v.t, y0: 0, y1: 1, line: {color: "#c62828", width: 2, dash: "dash"}}));
}

function renderSpeedPlot() {
  const div = $("speed-plot");
  if (!S.plan) { Plotly.purge(div); div.textContent = ""; div.append(el("div", {class: "empty", text: "The speed profile appears after planning."})); return; }
  if (!div.data) div.textContent = "";  // drop the placeholder, never plotly's own nodes
  const s = S.plan.series;
  const traces = [
    {x: s.t, y: s.speed, name: "TCP speed", line: {color: "#1f6feb", width: 2.5}, hovertemplate: "t %{x:.3f} s<br>%{y:.4f} m/s<extra></extra>"},
    {x: s.t, y: s.v_limit, name: "Speed limit", line: {color: "#c62828", width: 1.5, dash: "dash", shape: "hv"}, hoverinfo: "skip"},
  ];
  const vv = S.plan.violations.filter(v => v.check === "tcp_velocity");
  if (vv.length) traces.push({x: vv.map(v => v.t), y: vv.map(v => v.value), mode: "markers", name: "Limit broken", marker: {color: "#c62828", size: 11, symbol: "diamond"}, text: vv.map(v => v.text), hoverinfo: "text"});
  Plotly.react(div, traces, {margin: {l: 60, r: 20, t: 40, b: 50}, xaxis: {title: {text: "time [s]"}}, yaxis: {title: {text: "speed [m/s]"}, rangemode: "tozero"},
    shapes: boundaryShapes(S.plan.segments).concat(violationShapes(S.plan.violations)), annotations: segmentLabels(S.plan.segments),
    legend: {orientation: "h", x: 0, y: -0.22}, font: {size: 13}, uirevision: S.plan.run}, {responsive: true, displaylogo: false});
}

// ====================================================================== trajectory page

function renderTrajectory() {
  const p = S.plan;
  const note = $("recorded-note");
  note.classList.toggle("hidden", !S.recorded);
  if (S.recorded) {
    note.textContent = "";
    note.append(el("span", {text: `Recorded run ${S.recorded.run} (opened from Runs).`}));
    if (S.recorded.rows) note.append(el("button", {class: "btn small", onclick: () => loadRecordedPoints()}, "Load its points into the editor"));
  }
  const sum = $("summary");
  sum.textContent = "";
  if (!p) {
    sum.append(el("div", {class: "empty", text: "Press Plan trajectory to see the path, the plots and the limit check."}));
    for (const id of ["path3d", "motion-plot"]) { Plotly.purge($(id)); }
    $("violations").textContent = "";
    renderPlc();
    renderFiles();
    return;
  }
  const stat = (label, value, cls) => el("div", {class: "stat " + (cls || "")}, el("div", {class: "label", text: label}), el("div", {class: "value", text: value}));
  const pk = p.peaks || {};
  sum.append(stat("Duration", `${fmt(p.duration, 2)} s`), stat("Segments", String(p.segments.length)),
    stat("Peak TCP speed", pk.tcp_velocity ? `${fmt(pk.tcp_velocity.value, 3)} m/s` : "–"),
    stat("Samples", `${p.samples} @ ${fmtg(p.cycle * 1000)} ms`),
    stat("Limit check", p.ok ? "all kept" : `${p.violation_count} broken`, p.ok ? "ok" : "bad"));
  if (S.stale) sum.append(el("div", {class: "stat"}, el("div", {class: "label", text: "Note"}), el("div", {class: "hint", text: "The points changed since this plan."})));
  renderPath3d();
  renderMotion();
  renderViolations();
  renderPlc();
  renderFiles();
}

function renderPath3d() {
  const p = S.plan, s = p.series;
  const segNames = p.segments.map(x => x.name);
  const traces = [{
    type: "scatter3d", mode: "lines", x: s.pos[0], y: s.pos[1], z: s.pos[2], name: "Path", showlegend: false,
    line: {color: s.speed, colorscale: "Viridis", width: 8, colorbar: {title: {text: "TCP speed<br>[m/s]"}, thickness: 16, len: 0.7}},
    customdata: s.t.map((t, k) => [t, s.speed[k], segNames[s.segment[k]] || ""]),
    hovertemplate: "%{customdata[2]}<br>t %{customdata[0]:.3f} s<br>speed %{customdata[1]:.4f} m/s<extra></extra>",
  }];
  const pts = p.points && p.points.length ? p.points : null;
  if (pts) {
    traces.push({type: "scatter3d", mode: "markers", x: pts.map(q => q.pos[0]), y: pts.map(q => q.pos[1]), z: pts.map(q => q.pos[2]),
      text: pts.map(q => q.name), name: "Points", marker: {size: 4, color: "#1d2733"}, hoverinfo: "text"});
    traces.push(wristTrace(pts));
  }
  const vs = p.violations.filter(v => v.pos);
  traces.push({type: "scatter3d", mode: "markers", x: vs.map(v => v.pos[0]), y: vs.map(v => v.pos[1]), z: vs.map(v => v.pos[2]),
    name: "Limit broken", marker: {size: 9, color: "#c62828", symbol: "diamond", line: {color: "#fff", width: 1}},
    text: vs.map(v => `${v.segment}: ${v.text}`), hoverinfo: "text", visible: vs.length ? true : "legendonly"});
  const tr = S.exec.last && S.exec.last.trace;
  traces.push({type: "scatter3d", mode: "lines", x: tr ? tr.tcp[0] : [], y: tr ? tr.tcp[1] : [], z: tr ? tr.tcp[2] : [],
    name: "Actual (trace)", line: {color: "#e4572e", width: 4, dash: "dash"}, hoverinfo: "skip", showlegend: !!tr});
  const live = S.exec.last && S.exec.last.tcp;
  traces.push({type: "scatter3d", mode: "markers", x: live ? [live[0]] : [], y: live ? [live[1]] : [], z: live ? [live[2]] : [],
    name: "Robot TCP", marker: {size: 10, color: "#e4572e", line: {color: "#fff", width: 2}}, hoverinfo: "name", showlegend: !!live});
  traces.push(...robotTraces());
  Plotly.react("path3d", traces, {margin: {l: 0, r: 0, t: 10, b: 0}, scene: scene(s.pos[0], s.pos[1], pts ? labels(pts.map(q => q.name), pts.map(q => q.pos[0]), pts.map(q => q.pos[1]), pts.map(q => q.pos[2])) : []),
    uirevision: "path",
    legend: {x: 0, y: 1, bgcolor: "rgba(255,255,255,.7)"}, font: {size: 13}}, {responsive: true, displaylogo: false});
}

// ---------------------------------------------------------------------- the robot in the 3D view
// The robot's model and its work zone come from the server (GET /api/robot:
// services/console/robot_view.py, the shapes of shared/robot_model.py) and so do its link poses:
// the plan's robot_poses (evenly spaced planned samples, picked with the slider under the view)
// and POST /api/robot/poses for the live joints of the execution or a replay. This file never
// computes the kinematics: it places each vertex of the mesh by its link's pose (12 numbers, the
// rows of [R | p]).

async function loadRobot(tool) {
  // the model with the tool a plan was made with (robot_poses.tool; null: the default tool)
  S.robotTool = tool || null;
  const r = await call("GET", "/api/robot" + (tool ? `?tool=${encodeURIComponent(tool)}` : ""));
  if (!r.ok || (tool || null) !== S.robotTool) return;
  S.robot = r.data;
  if (S.page === "trajectory" && S.plan) renderPath3d();
}

function robotXYZ(pose) {
  const m = S.robot.mesh, x = [], y = [], z = [];
  m.vertices.forEach((v, k) => {
    const T = pose[m.vertex_link[k]];
    x.push(T[0] * v[0] + T[1] * v[1] + T[2] * v[2] + T[3]);
    y.push(T[4] * v[0] + T[5] * v[1] + T[6] * v[2] + T[7]);
    z.push(T[8] * v[0] + T[9] * v[1] + T[10] * v[2] + T[11]);
  });
  return {x, y, z};
}

function meshTrace(name, vertices, faces, extra) {
  return {type: "mesh3d", name, x: vertices.map(v => v[0]), y: vertices.map(v => v[1]), z: vertices.map(v => v[2]),
    i: faces.map(f => f[0]), j: faces.map(f => f[1]), k: faces.map(f => f[2]), showlegend: true, hoverinfo: "name", ...extra};
}

function robotPose() {
  // the pose drawn: the live one (execution or replay) unless the slider was moved since, else the
  // planned sample the slider is at: {pose, t, live}
  const rp = S.plan && S.plan.robot_poses;
  if (S.exec.pose && S.robotAt !== "plan") return {...S.exec.pose, live: true};
  if (!rp || !rp.poses.length) return null;
  const k = Math.max(0, Math.min(rp.poses.length - 1, S.scrub || 0));
  return {pose: rp.poses[k], t: rp.t[k], live: false};
}

function robotTraces() {
  const tool = (S.plan && S.plan.robot_poses && S.plan.robot_poses.tool) || null;
  if (tool !== (S.robotTool === undefined ? null : S.robotTool)) loadRobot(tool);
  if (!S.robot) return [];
  const z = S.robot.workzone, m = S.robot.mesh;
  const boxes = {vertices: [], faces: []};
  for (const b of z.blocked) {
    const n = boxes.vertices.length;
    boxes.vertices.push(...b.vertices);
    boxes.faces.push(...b.faces.map(f => f.map(i => i + n)));
  }
  const at = robotPose();
  const xyz = at && at.pose ? robotXYZ(at.pose) : {x: [], y: [], z: []};
  if (at && at.live) S.exec.poseDrawn = S.exec.pose;
  renderScrub(at);
  return [
    meshTrace("Work zone (point E)", z.sphere.vertices, z.sphere.faces, {color: "#2e9e4f", opacity: 0.07, hoverinfo: "skip"}),
    meshTrace("Blocked", boxes.vertices, boxes.faces, {color: "#c62828", opacity: 0.09,
      text: z.blocked.map(b => b.name).join(", "), hoverinfo: "name+text"}),
    {type: "mesh3d", name: "Robot", ...xyz, i: m.faces.map(f => f[0]), j: m.faces.map(f => f[1]), k: m.faces.map(f => f[2]),
      facecolor: m.face_color, flatshading: true, lighting: {ambient: 0.55, diffuse: 0.8, specular: 0.1}, showlegend: true, hoverinfo: "name"},
  ];
}

function renderScrub(at) {
  const rp = S.plan && S.plan.robot_poses, inp = $("robot-scrub");
  if (!inp) return;
  inp.max = String(rp ? Math.max(0, rp.poses.length - 1) : 0);
  inp.value = String(S.scrub || 0);
  inp.disabled = !rp || !rp.poses.length;
  inp.oninput = () => { S.scrub = Number(inp.value); S.robotAt = "plan"; redrawRobot(); };
  $("robot-scrub-text").textContent = !at ? "" : at.live ? `live, t = ${fmt(at.t, 2)} s` : `planned, t = ${fmt(at.t, 2)} s`;
}

function redrawRobot() {
  const div = $("path3d");
  if (!div.data || !S.robot) return;
  const k = div.data.findIndex(t => t.name === "Robot");
  const at = robotPose();
  renderScrub(at);
  if (k < 0 || !at || !at.pose) return;
  const xyz = robotXYZ(at.pose);
  Plotly.restyle(div, {x: [xyz.x], y: [xyz.y], z: [xyz.z]}, [k]);
}

function liveRobot(ex) {
  // ask the link poses of the newest actual joints (one request at a time, the newest joints
  // next); they are drawn by the next updateLive, in the same redraw as the TCP marker, so the
  // live view's pacing (a redraw costs what it costs) counts them; if no update comes, soon
  if (!S.robot || !ex || !ex.positions || String(ex.positions) === S.exec.poseAsked) return;
  const run = S.exec.run;
  S.exec.poseAsked = String(ex.positions);
  S.exec.poseWanted = {q: ex.positions, t: ex.t, tcp: ex.tcp, run};
  if (S.exec.poseAsking) return;
  const ask = async () => {
    const want = S.exec.poseWanted;
    S.exec.poseWanted = null;
    S.exec.poseAsking = true;
    const r = await call("POST", "/api/robot/poses", {q: [want.q]});
    S.exec.poseAsking = false;
    if (want.run !== S.exec.run) return;
    if (r.ok && r.data.ok[0]) {
      S.exec.pose = {pose: r.data.poses[0], t: want.t, q: want.q, tcp: want.tcp};
      S.exec.poseCount = (S.exec.poseCount || 0) + 1;
      clearTimeout(S.exec.poseTimer);
      S.exec.poseTimer = setTimeout(() => { if (S.page === "trajectory" && S.exec.pose !== S.exec.poseDrawn) updateLive(S.exec.last, S.exec.last || {}); }, LIVE_ROBOT_LATE_MS);
    }
    if (S.exec.poseWanted) ask();
  };
  ask();
}

function liveRobotUpdate(div) {
  // the robot's vertices at the newest live pose not yet drawn (and its sample's TCP), or null
  const p = S.exec.pose;
  if (!S.robot || !p || p === S.exec.poseDrawn) return null;
  const k = div.data.findIndex(t => t.name === "Robot");
  if (k < 0) return null;
  S.exec.poseDrawn = p;
  S.robotAt = "live";
  clearTimeout(S.exec.poseTimer);
  renderScrub(robotPose());
  return {k, xyz: robotXYZ(p.pose), tcp: p.tcp};
}

function renderMotion() {
  const p = S.plan, s = p.series;
  const group = S.group, q = S.quantity;
  for (const b of document.querySelectorAll("#group-toggle button")) b.classList.toggle("on", b.dataset.group === group);
  for (const b of document.querySelectorAll("#quantity-toggle button")) b.classList.toggle("on", b.dataset.quantity === q);
  const colors = ["#1f6feb", "#1a7f37", "#f28e2b", "#8250df", "#c2185b"];
  const traces = [];
  let ytitle = "";
  if (group === "tcp") {
    const names = ["x", "y", "z"];
    if (q === "position") {
      names.forEach((n, i) => traces.push({x: s.t, y: s.pos[i], name: n, line: {color: colors[i]}}));
      ytitle = "position [m]";
    } else if (q === "velocity") {
      names.forEach((n, i) => traces.push({x: s.t, y: s.vel[i], name: `v${n}`, line: {color: colors[i], width: 1.5}}));
      traces.push({x: s.t, y: s.speed, name: "speed |v|", line: {color: "#1d2733", width: 2.5}});
      traces.push({x: s.t, y: s.v_limit, name: "limit", line: {color: "#c62828", dash: "dash", shape: "hv", width: 1.5}, hoverinfo: "skip"});
      ytitle = "velocity [m/s]";
    } else {
      names.forEach((n, i) => traces.push({x: s.t, y: s.acc[i], name: `a${n}`, line: {color: colors[i], width: 1.5}}));
      traces.push({x: s.t, y: s.acc_norm, name: "|a|", line: {color: "#1d2733", width: 2.5}});
      traces.push({x: s.t, y: s.a_limit, name: "limit", line: {color: "#c62828", dash: "dash", shape: "hv", width: 1.5}, hoverinfo: "skip"});
      ytitle = "acceleration [m/s²]";
    }
  } else {
    const key = {position: "q", velocity: "dq", acceleration: "ddq"}[q];
    for (let i = 0; i < 5; i++) traces.push({x: s.t, y: s[key][i], name: i === 4 && q !== "position" ? "A5 shaft" : `A${i + 1}`, line: {color: colors[i]}, legendgroup: `a${i}`});
    // each axis's limits (plan_json's axis_limits [deg]: the session's, else the robot's): dotted lines in its
    // colour; a limit more than LIMIT_SCALE times the largest value plotted would flatten the
    // curves: it starts hidden (a click on its legend entry shows it)
    const t0 = s.t[0], t1 = s.t[s.t.length - 1];
    const peak = Math.max(1e-9, ...s[key].map(col => Math.max(...col.map(Math.abs))));
    (p.axis_limits || []).forEach((L, i) => {
      const [lo, hi] = q === "position" ? L.position : q === "velocity" ? [-L.velocity, L.velocity] : [-L.acceleration, L.acceleration];
      traces.push({x: [t0, t1, null, t0, t1], y: [lo, lo, null, hi, hi], mode: "lines",
        name: `${i === 4 && q !== "position" ? "A5 shaft" : `A${i + 1}`} limits`, legendgroup: `a${i}`,
        hoverinfo: "skip",
        visible: Math.max(Math.abs(lo), Math.abs(hi)) > LIMIT_SCALE * peak ? "legendonly" : true,
        line: {color: colors[i], dash: "dot", width: 1.5}});
    });
    ytitle = {position: "axis position [deg]", velocity: "axis velocity [deg/s]", acceleration: "axis acceleration [deg/s²]"}[q];
  }
  // violations shown by this plot: a marker at (t, value); every violation: a dashed line at t
  const mine = p.violations.filter(v => v.plot.group === group && v.plot.quantity === q);
  if (mine.length) traces.push({x: mine.map(v => v.t), y: mine.map(v => group === "tcp" ? v.value : v.value), mode: "markers", name: "Limit broken",
    marker: {color: "#c62828", size: 12, symbol: "diamond", line: {color: "#fff", width: 1}}, text: mine.map(v => `${v.segment}: ${v.text}`), hoverinfo: "text"});
  Plotly.react("motion-plot", traces, {margin: {l: 70, r: 20, t: 40, b: 50}, xaxis: {title: {text: "time [s]"}}, yaxis: {title: {text: ytitle}},
    shapes: boundaryShapes(p.segments).concat(violationShapes(p.violations)), annotations: segmentLabels(p.segments),
    legend: {orientation: "h", x: 0, y: -0.2}, font: {size: 13}, hovermode: "x unified", uirevision: `${p.run}-${group}-${q}`},
    {responsive: true, displaylogo: false});
}

function renderViolations() {
  const box = $("violations");
  box.textContent = "";
  const p = S.plan;
  if (p.limits === "path") box.append(el("p", {class: "small", id: "limits-meaning", text: "Limits along the path: a_max and j_max bound the motion along the path (the thesis's meaning); the whole TCP vector is checked against the robot's own limits."}));
  const adj = p.adjustments || [];
  if (adj.length) {
    const ul = el("ul", {class: "small", id: "adjustments"});
    for (const a of adj) ul.append(el("li", {"data-seg": a.segment_index, text: (p.settings && p.settings.strict ? "Would lower (Strict): " : "Lowered: ") + a.message}));
    box.append(ul);
  }
  if (p.ok) { box.append(el("div", {class: "all-ok", text: "\u2714 Every limit is kept: work zone, axis positions, axis and TCP speed, acceleration and jerk."})); return; }
  if (p.hint) box.append(el("p", {class: "root-hint", id: "root-hint", text: p.hint}));
  const t = el("table", {class: "grid viol", id: "violations-table"});
  t.append(el("thead", {}, el("tr", {}, el("th", {text: "Segment"}), el("th", {text: "What is wrong"}), el("th", {}, "When ", el("span", {class: "unit", text: "[s]"})),
    el("th", {text: "What to do"}), el("th", {}))));
  const tb = el("tbody");
  for (const v of p.violations) {
    tb.append(el("tr", {"data-seg": v.segment_index},
      el("td", {class: "segname", text: v.segment}), el("td", {class: "what", text: v.text}), el("td", {class: "num", text: fmt(v.t, 3)}),
      el("td", {class: "todo", text: v.hint}),
      el("td", {}, el("button", {class: "btn small", onclick: () => focusSegment(v.segment_index)}, "Change this segment \u2192"))));
  }
  t.append(tb);
  box.append(t);
  if (p.violation_count > p.violations.length) box.append(el("p", {class: "small", text: `… and ${p.violation_count - p.violations.length} more in report.json.`}));
}

function renderFiles() {
  const run = S.plan && S.plan.run;
  for (const [id, name] of [["dl-trajectory", "trajectory.csv"], ["dl-machine", "machine.csv"], ["dl-report", "report.json"]]) {
    const a = $(id);
    // no machine.csv for a plan that breaks a limit (the server has none either)
    if (run && (name !== "machine.csv" || S.plan.ok)) { a.href = `/api/plan/${encodeURIComponent(run)}/files/${name}`; a.classList.remove("disabled"); a.setAttribute("download", `${run}-${name}`); }
    else { a.removeAttribute("href"); a.classList.add("disabled"); }
  }
}

// a segment kind as the server describes it (/api/info "segment_kinds": shared/segments.py's SegmentKind):
// word, corner (its point's blend speed is its middle speed), end_speed (its point's v when a corner follows),
// fixed (the speed cell's words when the point gives none)
function segmentKind(kind) {
  const all = (S.info && S.info.segment_kinds) || {};
  return all[kind] || {word: kind, corner: false, end_speed: false, fixed: ""};
}

// ====================================================================== PLC

// a run state as the server describes it (/api/info "states": shared/run_state.py's RunState)
function runState(state) {
  const all = (S.info && S.info.states) || {};
  return all[state] || {word: state, terminal: false, busy: false, startable: false, failed: false, tone: "busy", bar: null};
}

function renderPlc() {
  const p = S.plan;
  const ex = S.exec.last;
  const state = ex ? ex.state : null;
  const rs = runState(state);
  const busy = !!state && rs.busy;
  const gatewayUp = !!(S.info && S.info.services && S.info.services.some(s => s.includes("gateway")));
  const planOk = p && !S.stale && p.ok;
  $("upload-btn").disabled = !planOk || busy;
  $("execute-btn").disabled = !(p && !S.stale) || !(!!state && rs.startable);
  const waiting = !!(ex && ex.command && !state);  // sent, no answer yet
  $("abort-btn").disabled = !(busy || waiting);
  if (isViewer()) for (const b of ["upload-btn", "execute-btn", "abort-btn"]) $(b).disabled = true;
  const st = $("plc-status");
  st.className = "plc-status";
  const bar = $("plc-bar");
  bar.className = "bar";
  let frac = 0, text = "";
  if (!p) st.textContent = "Plan a trajectory first.";
  else if (S.stale) st.textContent = "The points changed: plan again before uploading.";
  else if (!p.ok && !state) { st.classList.add("bad"); st.textContent = "This plan breaks limits: fix them before it can go to the robot."; }
  else if (!state) {
    if (ex && ex.no_answer) { st.classList.add("bad"); st.textContent = "No answer from the PLC gateway. Is it running?"; }
    else if (ex && ex.command) { st.classList.add("busy"); st.textContent = "Sent; waiting for the PLC gateway…"; }
    else st.textContent = gatewayUp ? "Ready to upload to the PLC." : "Ready to upload (the PLC gateway has not reported in yet).";
  } else {
    const failed = rs.failed;
    st.textContent = (rs.word || state) + (failed && ex.detail ? ": " + ex.detail : "");
    if (!failed && ex.detail) st.append(el("div", {class: "plc-detail", text: ex.detail}));
    st.classList.add(rs.tone);
    if (rs.bar === "upload") { frac = ex.progress || 0; text = `upload ${Math.round(frac * 100)} %`; }
    else if (rs.bar === "uploaded") { frac = 1; text = "uploaded"; bar.classList.add("done"); }
    else if (rs.bar === "motion") {
      const n = ex.samples || p.samples;
      frac = ex.index !== null && ex.index !== undefined && n > 1 ? ex.index / (n - 1) : (ex.progress || 0);
      if (state === "done") { frac = Math.max(frac, ex.index !== null ? frac : 1); bar.classList.add("done"); }
      text = ex.t !== null && ex.t !== undefined ? `t = ${fmt(ex.t, 2)} s of ${fmt(p.duration, 2)} s` : (state === "done" ? "done" : "");
      if (state === "aborted") bar.classList.add("failed");
    } else if (rs.bar === "failed") { frac = 1; bar.classList.add("failed"); text = state; }
  }
  bar.style.width = `${Math.max(0, Math.min(1, frac)) * 100}%`;
  bar.dataset.fraction = String(frac);
  $("plc-progress-text").textContent = text;
  const dev = $("deviation");
  if (ex && ex.deviation) {
    const d = ex.deviation;
    dev.classList.remove("hidden");
    dev.textContent = "";
    dev.append(el("div", {}, el("b", {text: "Planned vs actual: "}), `largest TCP deviation ${fmt(d.max * 1000, 3)} mm, RMS ${fmt(d.rms * 1000, 3)} mm.`));
    const tbl = el("table", {}, el("tr", {}, el("th", {text: "axis"}), ...[1, 2, 3, 4, 5].map(i => el("th", {text: `A${i}`}))),
      el("tr", {}, el("td", {text: "max [deg]"}), ...d.axis_max.map(x => el("td", {text: fmt(x * 180 / Math.PI, 4)}))),
      el("tr", {}, el("td", {text: "RMS [deg]"}), ...d.axis_rms.map(x => el("td", {text: fmt(x * 180 / Math.PI, 4)}))));
    dev.append(tbl);
  } else dev.classList.add("hidden");
  renderRing(ex);
}

// ---------------------------------------------------------------------- the PLC ring (streaming)
// A streamed run's Progress carries the PLC ring (run_view.ring_json: ahead, capacity, low_water,
// streamed, in seconds too, and the tone the gauge takes). The gauge shows the newest; the plot
// the fill over the run: of a recording its ring_history, live (an execution or a replay) the
// rings of the progress events this page received (S.exec.ringSeries). The gauge is set at every
// progress event (a few style changes, painted with the next frame), the plot redrawn at most
// every RING_PLOT_MS.
const RING_PLOT_MS = 500;      // the fill plot is redrawn at most this often while live
const RING_SERIES_MAX = 4000;  // points kept live (beyond: every other one goes)
const RING_DRAWN_MAX = 2000;   // gauge states kept in S.exec.gaugeDrawn (for the tests)

function ringSeriesAdd(t, ring) {
  const rs = S.exec.ringSeries || (S.exec.ringSeries = {t: [], ahead: [], capacity: ring.capacity, low_water: ring.low_water});
  rs.t.push(t); rs.ahead.push(ring.ahead);
  rs.capacity = ring.capacity; rs.low_water = ring.low_water; rs.streamed = ring.streamed;
  if (rs.t.length > RING_SERIES_MAX) { rs.t = rs.t.filter((_, i) => i % 2 === 0); rs.ahead = rs.ahead.filter((_, i) => i % 2 === 0); }
}

function renderRing(ex) {
  const box = $("ring");
  const ring = ex && ex.ring;
  const history = (ex && ex.ring_history) || S.exec.ringSeries || null;
  const streaming = !!(ring || history || (ex && ex.streaming));
  box.classList.toggle("hidden", !streaming);
  if (!streaming) return;
  const samples = (ring && ring.samples) || (ex && ex.samples) || (S.plan && S.plan.samples);
  const streamed = ring ? ring.streamed : (history ? history.streamed : null);
  $("ring-streamed").textContent = streamed !== null && streamed !== undefined
    ? `${streamed} of ${samples} samples streamed into the PLC's ring` : "";
  const gauge = $("ring-gauge");
  gauge.classList.toggle("hidden", !ring);
  if (ring) {
    const frac = ring.capacity > 0 ? ring.ahead / ring.capacity : 0;
    gauge.className = `ring-gauge ${ring.tone}`;
    $("ring-fill").style.width = `${Math.max(0, Math.min(1, frac)) * 100}%`;
    $("ring-low").style.left = `${ring.capacity > 0 ? ring.low_water / ring.capacity * 100 : 0}%`;
    const secs = (x) => x !== null && x !== undefined ? ` (${fmt(x, 3)} s)` : "";
    $("ring-text").textContent = `${ring.ahead} samples${secs(ring.ahead_s)} ahead of ${ring.capacity}; low-water mark ${ring.low_water}${secs(ring.low_water_s)}`;
    gauge.dataset.ahead = String(ring.ahead); gauge.dataset.capacity = String(ring.capacity);
    gauge.dataset.lowWater = String(ring.low_water); gauge.dataset.tone = ring.tone;
    const drawn = S.exec.gaugeDrawn || (S.exec.gaugeDrawn = []);
    const last = drawn[drawn.length - 1];
    if (!last || last.index !== ex.index || last.ahead !== ring.ahead) {
      drawn.push({index: ex.index, ahead: ring.ahead, capacity: ring.capacity, low_water: ring.low_water, tone: ring.tone,
                  width: $("ring-fill").style.width, text: $("ring-text").textContent});
      if (drawn.length > RING_DRAWN_MAX) drawn.shift();
    }
  }
  const now = performance.now();
  if (history && history.t.length && (!S.exec.ringPlotAt || now - S.exec.ringPlotAt >= RING_PLOT_MS || (ex && runState(ex.state).terminal))) {
    S.exec.ringPlotAt = now;
    renderRingPlot(history);
  }
}

function renderRingPlot(h) {
  const t0 = h.t[0], t1 = h.t[h.t.length - 1];
  const traces = [
    {x: h.t, y: h.ahead, name: "Samples ahead", mode: "lines", line: {color: "#1f6feb", width: 2}},
    {x: [t0, t1], y: [h.low_water, h.low_water], name: "Low-water mark", mode: "lines", line: {color: "#c62828", width: 1.5, dash: "dash"}, hoverinfo: "skip"},
    {x: [t0, t1], y: [h.capacity, h.capacity], name: "Capacity", mode: "lines", line: {color: "#8c959f", width: 1, dash: "dot"}, hoverinfo: "skip"},
  ];
  Plotly.react("ring-plot", traces, {margin: {l: 60, r: 20, t: 10, b: 40}, xaxis: {title: {text: "time [s]"}},
    yaxis: {title: {text: "ahead [samples]"}, rangemode: "tozero"}, legend: {orientation: "h", x: 0, y: -0.35}, font: {size: 12}},
    {responsive: true, displaylogo: false});
}

async function plcCommand(what) {
  if (!S.plan) return;
  const run = S.plan.run;
  const r = await call("POST", `/api/plan/${encodeURIComponent(run)}/${what}`, {});
  if (!r.ok) { toast((r.data.error && (r.data.error.text || r.data.error.message)) || "failed"); return; }
  S.exec.run = run;
  S.exec.finishedAt = null;
  if (what === "upload" || what === "execute") {
    if (S.exec.last) { S.exec.last.command = what; if (what === "upload") { S.exec.last.state = null; S.exec.last.deviation = null; S.exec.last.trace = null; } }
  }
  // the stream of this run goes on (opened at the upload, it has every Progress of the execute)
  if (!S.exec.source || S.exec.watched !== run) startWatching();
  else renderPlc();
}

function settled(ex) {
  // nothing more is coming for the last command (the path then shows the trace)
  const st = ex.state;
  const rs = runState(st);
  if (ex.no_answer || (!!st && rs.terminal && st !== "done")) return true;
  if (ex.command === "upload") return st === "uploaded";
  if (ex.command === "execute") return st === "done" && !!ex.deviation && !!ex.trace;
  return (!!st && rs.terminal) || st === "uploaded";
}

// the run's execution, pushed by the server (server-sent events from GET /api/plan/<run>/events,
// fed by the bus): an "execution" event is the whole view, a "progress" event one Progress of the
// robot (100 a second from the gateway). The bar is drawn at most once a frame; the robot in the
// 3D view after a pause of LIVE_3D_MS, or twice as long as its last redraw took if longer (a WebGL
// redraw can cost more than a frame: on a busy machine it must not take every frame). No polling.
const LIVE_3D_MS = 150;
function startWatching() {
  stopWatching();
  const run = S.exec.run;
  if (!run) return;
  const url = `/api/plan/${encodeURIComponent(run)}/execution`;
  const es = new EventSource(`/api/plan/${encodeURIComponent(run)}/events`);
  S.exec.source = es; S.exec.watched = run;
  S.exec.progressEvents = 0;
  S.exec.ringSeries = null; S.exec.gaugeDrawn = []; S.exec.ringPlotAt = 0;
  let drawn = S.exec.last, drawnAt = 0, pause = LIVE_3D_MS, drawing = false;
  const draw = (now) => {
    S.exec.frame = null;
    const ex = S.exec.last;
    if (run !== S.exec.run || !ex) return;
    renderPlc();
    if (S.page !== "trajectory" || !S.plan) return;
    const newTrace = !!ex.trace && !(drawn && drawn.trace);
    if (!newTrace && drawn && String(drawn.tcp) === String(ex.tcp)) return;   // nothing moved
    if (!drawing && (now - drawnAt >= pause || newTrace)) {
      const t0 = performance.now();
      updateLive(drawn, ex);
      drawn = ex; drawing = true;
      S.exec.redraws = (S.exec.redraws || 0) + 1;
      // (the redraw has ended when the frame after it is painted)
      requestAnimationFrame(() => requestAnimationFrame(() => {
        drawnAt = performance.now(); drawing = false;
        pause = Math.max(LIVE_3D_MS, 2 * (drawnAt - t0));
      }));
    }
    later();   // the bar next frame, the robot's newest pose a little later
  };
  function later() { if (!S.exec.frame) S.exec.frame = requestAnimationFrame(draw); }
  es.addEventListener("execution", e => {
    if (run !== S.exec.run) return;
    const ex = JSON.parse(e.data);
    S.exec.last = ex;
    if (settled(ex)) {
      if (!S.exec.finishedAt) { S.exec.finishedAt = Date.now(); if (S.page === "trajectory" && S.plan) renderPath3d(); }
    } else S.exec.finishedAt = null;
    later();
  });
  es.addEventListener("progress", e => {
    if (run !== S.exec.run || !S.exec.last) return;
    const d = JSON.parse(e.data);
    S.exec.last = {...S.exec.last, ...d};
    S.exec.progressEvents += 1;
    if (d.ring) { ringSeriesAdd(d.t, d.ring); renderRing(S.exec.last); }   // cheap: each one, not each frame
    later();
  });
  // the stream ended (its "end" event: the session ended, the console is stopping) or the server
  // refused it (401, 403, 429: too many open): one plain request says how things stand. A 401
  // shows the login, and the stream opens again after it; else it is opened again later, twice
  // as late each time (5 s to 60 s). A dropped connection EventSource reopens by itself.
  const refused = async (why) => {
    if (run !== S.exec.run) return;
    stopWatching();
    const r = await call("GET", url);
    if (run !== S.exec.run || S.exec.source) return;
    if (r.status === 401) { S.exec.resume = true; return; }
    if (r.ok) { S.exec.last = r.data; renderPlc(); }
    const wait = S.exec.retry = Math.min(60000, (S.exec.retry || 2500) * 2);
    toast(`The live view of the run stopped${why ? ": " + why : ""}. It reconnects in ${Math.round(wait / 1000)} s.`, 4000);
    S.exec.retryTimer = setTimeout(() => { if (run === S.exec.run && !S.exec.source) startWatching(); }, wait);
  };
  es.addEventListener("open", () => { S.exec.retry = 0; });
  es.addEventListener("end", e => refused(JSON.parse(e.data).reason));
  es.onerror = () => { if (es.readyState === EventSource.CLOSED) refused(""); };
}
function stopWatching() {
  if (S.exec.source) S.exec.source.close();
  if (S.exec.frame) cancelAnimationFrame(S.exec.frame);
  if (S.exec.retryTimer) clearTimeout(S.exec.retryTimer);
  S.exec.source = null; S.exec.frame = null; S.exec.retryTimer = null;
}

function updateLive(prev, ex) {
  const div = $("path3d");
  if (!div.data) return;
  const live = div.data.findIndex(t => t.name === "Robot TCP"), actual = div.data.findIndex(t => t.name === "Actual (trace)");
  // the robot and its TCP marker in one redraw, both of the newest sample whose link poses came
  // (liveRobot asks them; a sample behind the progress); without the model the marker alone
  const robot = liveRobotUpdate(div);
  const tcp = robot ? robot.tcp : ex.tcp;
  const upd = {x: [], y: [], z: []}, idx = [];
  if (tcp && live >= 0) { upd.x.push([tcp[0]]); upd.y.push([tcp[1]]); upd.z.push([tcp[2]]); idx.push(live); }
  if (robot) { upd.x.push(robot.xyz.x); upd.y.push(robot.xyz.y); upd.z.push(robot.xyz.z); idx.push(robot.k); }
  if (idx.length) Plotly.restyle(div, {...upd, showlegend: true}, idx);
  if (ex.trace && !(prev && prev.trace) && actual >= 0) Plotly.restyle(div, {x: [ex.trace.tcp[0]], y: [ex.trace.tcp[1]], z: [ex.trace.tcp[2]], showlegend: true}, [actual]);
  liveRobot(ex);
}

// ====================================================================== runs

async function loadRuns() {
  const r = await call("GET", "/api/runs");
  const body = $("runs-body");
  body.textContent = "";
  if (!r.ok) { body.append(el("tr", {}, el("td", {colspan: "6", class: "bad-mark", text: r.data.error.message}))); return; }
  $("runs-folder").textContent = `folder: ${r.data.recordings}`;
  $("runs-empty").classList.toggle("hidden", r.data.runs.length > 0);
  const words = {planned: "planned", executed: "ran on the robot", uploaded: "uploaded", error: "planning error", incomplete: "incomplete"};
  for (const run of r.data.runs) {
    const when = run.when_ns ? new Date(run.when_ns / 1e6).toLocaleString() : "–";
    const dur = run.end_ns && run.start_ns ? fmt((run.end_ns - run.start_ns) / 1e9, 1) : "–";
    const cls = run.outcome === "error" ? "bad-mark" : (run.outcome === "executed" ? "ok-mark" : "");
    body.append(el("tr", {"data-run": run.run},
      el("td", {class: "num", text: when}),
      el("td", {}, el("code", {text: run.run}), run.robot !== (S.info && S.info.robot) ? el("span", {class: "kind", text: run.robot}) : null),
      el("td", {class: cls, text: (words[run.outcome] || run.outcome) + (run.complete ? "" : " (file not closed)")}),
      el("td", {class: "num", text: String(run.messages)}),
      el("td", {class: "num", text: dur}),
      el("td", {class: "acts"},
        el("button", {class: "btn small", onclick: () => openRun(run.robot, run.run)}, "Open"), " ",
        el("button", {class: "btn small", title: "Publish the recorded observations (report, status, progress, trace) on the bus again, as a replay: never its commands", disabled: isViewer(), onclick: () => replayRun(run.robot, run.run)}, "Replay"))));
  }
}

async function openRun(robot, run) {
  const r = await call("GET", `/api/runs/${encodeURIComponent(robot)}/${encodeURIComponent(run)}`);
  if (!r.ok) { toast(r.data.error.message); return; }
  const d = r.data;
  stopWatching();
  if (d.plan) {
    S.plan = d.plan; S.plan.recorded = true; S.planSegments = null; S.error = null; S.stale = false;
    S.recorded = {robot, run, rows: d.rows, settings: d.settings, frames: d.frames};
    S.exec = {run, source: null, last: {...d.execution, samples: d.plan.samples, command: null, tcp: null, index: null, t: null}, finishedAt: null};
    hideBanner();
    renderStatus();
    show("trajectory");
  } else if (d.error) {
    S.plan = null; S.error = d.error; S.planSegments = d.segments || null;
    S.recorded = {robot, run, rows: d.rows, settings: d.settings, frames: d.frames};
    showBanner(`Recorded run ${run} ended with an error: ${d.error.text || d.error.message}`, d.rows ? null : null);
    if (d.rows) loadRecordedPoints(true);
    renderAll();
  } else toast(`Run ${run} has no plan to show${d.problems.length ? ": " + d.problems.join("; ") : ""}.`, 4000);
}

function loadRecordedPoints(keepError) {
  const rec = S.recorded;
  if (!rec || !rec.rows) return;
  S.points = rec.rows.map(r => ({...r}));
  rec.loaded = true;
  S.reshaped = false;
  if (rec.settings) {
    for (const k of ["v_max", "a_max", "j_max"]) S.settings[k] = rec.settings[k] === null || rec.settings[k] === undefined ? "" : String(rec.settings[k]);
    S.settings.cycle = rec.settings.cycle ? String(rec.settings.cycle * 1000) : "";
    for (const k of ["strict", "path_limits"]) { S.settings[k] = !!rec.settings[k]; $(`set-${k}`).checked = S.settings[k]; }
    for (const k of ["v_max", "a_max", "j_max", "cycle"]) $(`set-${k}`).value = S.settings[k];
    for (const k of AXIS_SETTINGS) {
      const got = Array.isArray(rec.settings[k]) ? rec.settings[k] : [null, null, null, null, null];
      S.settings[k] = got.map(v => v === null || v === undefined ? "" : String(v));
      for (let i = 0; i < 5; i++) axisInput(k, i).value = S.settings[k][i];
    }
  }
  setFrames(rec.frames);
  if (!keepError) S.error = null;
  save();
  renderPoints();
  toast(`Loaded the ${S.points.length} points of run ${rec.run}.`);
  show("points");
}

async function replayRun(robot, run) {
  // the run is opened first: the console then holds its plan, whose cycle gives the replayed
  // ring's seconds
  await openRun(robot, run);
  const r = await call("POST", `/api/runs/${encodeURIComponent(robot)}/${encodeURIComponent(run)}/replay`, {speed: 1.0});
  if (!r.ok) { toast(r.data.error.text || r.data.error.message); return; }
  if (S.plan && S.plan.run === run) {
    S.exec.run = r.data.replay;   // the replay is watched under its own id, never as the run
    S.exec.last = null;
    startWatching();
  }
  toast(`Replaying run ${run} on the bus as replay ${r.data.replay}.`);
}

// ====================================================================== connection

async function refreshInfo() {
  const r = await call("GET", "/api/info");
  const dot = $("conn-dot"), text = $("conn-text"), box = $("conn");
  if (!r.ok) { dot.className = "dot bad"; text.textContent = "console not answering"; return; }
  S.info = r.data;
  if (!COLUMNS.length && Array.isArray(S.info.columns)) { setColumns(S.info.columns); renderPoints(); }
  settingsPlaceholders();
  const need = ["segmenter", "timescaler", "kinematics"];
  const have = S.info.services || [];
  const missing = need.filter(n => !have.some(s => s === n || s.startsWith(n + "-")));
  const degraded = Object.entries(S.info.health || {}).filter(([, h]) => h.health !== "ok");
  if (!S.info.bus) { dot.className = "dot bad"; text.textContent = "planning services not reachable"; box.title = S.info.bus_error || ""; }
  else if (missing.length) { dot.className = "dot warn"; text.textContent = `${S.info.robot}: missing ${missing.join(", ")}`; box.title = have.join(", "); }
  else if (degraded.length) {
    dot.className = "dot warn";
    text.textContent = `${S.info.robot}: ${degraded.map(([n]) => n).join(", ")} degraded`;
    box.title = degraded.map(([n, h]) => `${n}: ${h.detail}`).join("\n");
  }
  else { dot.className = "dot ok"; text.textContent = `${S.info.robot}: services ready`; box.title = have.join(", "); }
  if (S.page === "trajectory" && !S.exec.source) renderPlc();
}

// ====================================================================== start

async function init() {
  $("login-form").addEventListener("submit", login);
  $("logout-btn").addEventListener("click", logout);
  const r = await call("GET", "/api/session");
  S.who = r.ok ? r.data : null;
  if (S.who && S.who.login && !S.who.user) { showLogin(); return; }
  renderWho();
  startApp();
}

function startApp() {
  S.started = true;
  load();
  for (const t of document.querySelectorAll(".tab")) t.addEventListener("click", () => show(t.dataset.page));
  for (const a of document.querySelectorAll("[data-goto]")) a.addEventListener("click", (e) => { e.preventDefault(); show(a.dataset.goto); });
  $("plan-btn").addEventListener("click", plan);
  $("add-point").addEventListener("click", () => {
    const last = S.points[S.points.length - 1];
    const row = blankRow(nextName());
    if (last) { for (const c of ["x", "y", "z", "q4", "q5"]) row[c] = last[c]; }
    S.points.push(row);
    changed(true);
    const inputs = document.querySelectorAll(`#points-body tr[data-row="${S.points.length - 1}"] input[type=text]`);
    if (inputs[1]) inputs[1].focus();
  });
  $("import-file").addEventListener("change", (e) => { const f = e.target.files[0]; if (f) importFile(f); e.target.value = ""; });
  $("export-csv").addEventListener("click", exportCsv);
  $("load-example").addEventListener("click", loadExample);
  loadExampleList();
  $("clear-points").addEventListener("click", () => {
    if (S.points.length && !confirm("Delete all points from the table?")) return;
    S.points = []; S.error = null; S.plan = null; S.planSegments = null; S.recorded = null; S.stale = false;
    changed(true);
  });
  for (const b of document.querySelectorAll("#group-toggle button")) b.addEventListener("click", () => { S.group = b.dataset.group; if (S.plan) renderMotion(); });
  for (const b of document.querySelectorAll("#quantity-toggle button")) b.addEventListener("click", () => { S.quantity = b.dataset.quantity; if (S.plan) renderMotion(); });
  $("upload-btn").addEventListener("click", () => plcCommand("upload"));
  $("execute-btn").addEventListener("click", () => plcCommand("execute"));
  $("abort-btn").addEventListener("click", () => plcCommand("abort"));
  $("runs-refresh").addEventListener("click", loadRuns);
  loadRobot();
  bindSettings();
  renderPoints();
  renderStatus();
  show("points");
  renderWho();
  refreshInfo();
  setInterval(() => { if (!S.who || !S.who.login || S.who.user) refreshInfo(); }, 3000);
  window.deltaplanConsole = S;  // for the browser tests and the curious
}

document.addEventListener("DOMContentLoaded", init);
