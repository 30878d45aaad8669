// hide planner viewer: draw a maze, place start and goal, ask the server for the subgoal chain
// (POST /v1/plan_path) and draw the value map, the attention windows and the path.
// Self-contained: no libraries, nothing fetched from outside this server.
"use strict";

const state = {
  rows: [],          // array of strings, north row first ('#', '.', 'S', 'G')
  start: null,       // [row, col] cell
  goal: null,
  result: null,      // last /v1/plan_path response
  planSeq: 0,        // ignore answers to superseded requests
};

const $ = (id) => document.getElementById(id);
const canvas = $("maze");
const ctx = canvas.getContext("2d");

function setStatus(text, isError = false) {
  const el = $("status");
  el.textContent = text;
  el.classList.toggle("error", isError);
}

async function getJSON(url, options) {
  const resp = await fetch(url, options);
  let body = null;
  try { body = await resp.json(); } catch (e) { /* non-JSON error */ }
  if (!resp.ok) {
    const msg = body && body.error ? `${body.error.code}: ${body.error.message}` : `HTTP ${resp.status}`;
    throw new Error(msg);
  }
  return body;
}

// ---------------------------------------------------------------- maze model
function cellSize() {
  // Sent as typed (the server names a bad value); only an empty field falls back to 4 m.
  const v = parseFloat($("cell").value);
  return Number.isFinite(v) ? v : 4;
}
function nRows() { return state.rows.length; }
function nCols() { return state.rows.length ? state.rows[0].length : 0; }

function setRows(rows) {
  // Keep S/G as the start/goal markers, but store the grid with them as free cells.
  state.start = null; state.goal = null;
  state.rows = rows.map((row, i) => {
    let out = "";
    for (let j = 0; j < row.length; j++) {
      const c = row[j];
      if (c === "S") state.start = [i, j];
      if (c === "G") state.goal = [i, j];
      out += c === "#" ? "#" : ".";
    }
    return out;
  });
  state.result = null;
}

function emptyMaze(r, c) {
  const rows = [];
  for (let i = 0; i < r; i++) {
    let row = "";
    for (let j = 0; j < c; j++) row += (i === 0 || j === 0 || i === r - 1 || j === c - 1) ? "#" : ".";
    rows.push(row);
  }
  setRows(rows);
}

function cellCentre(i, j) {
  // World frame: metres, origin at the grid centre, +x east, +y north; row 0 is the north row.
  const cs = cellSize();
  return [(j + 0.5) * cs - nCols() * cs / 2, nRows() * cs / 2 - (i + 0.5) * cs];
}

function setCell(i, j, ch) {
  const row = state.rows[i];
  state.rows[i] = row.slice(0, j) + ch + row.slice(j + 1);
}

// ---------------------------------------------------------------- drawing
function scale() { return Math.min(canvas.width / nCols(), canvas.height / nRows()); }

function worldToCanvas(x, y) {
  const cs = cellSize(), s = scale();
  return [(x + nCols() * cs / 2) / cs * s, (nRows() * cs / 2 - y) / cs * s];
}

function valueColour(v, lo, hi) {
  // v in [lo, hi] (within [-1, 0]): dark blue far from the goal .. yellow at the goal. Stretched to
  // the map's own range so that small differences (an untrained planner's) stay visible.
  const t = hi > lo ? Math.max(0, Math.min(1, (v - lo) / (hi - lo))) : 1;
  const r = Math.round(40 + 215 * t), g = Math.round(40 + 190 * t), b = Math.round(140 - 110 * t);
  return `rgb(${r},${g},${b})`;
}

function drawEllipse(cx, cy, cov, k, style) {
  // cov: 2x2 world covariance (m²). Eigen-decomposition; canvas y points down, so the angle flips.
  const a = cov[0][0], b = cov[0][1], d = cov[1][1];
  const tr = a + d, det = a * d - b * b;
  const disc = Math.sqrt(Math.max(0, tr * tr / 4 - det));
  const l1 = tr / 2 + disc, l2 = Math.max(0, tr / 2 - disc);
  const angle = Math.abs(b) > 1e-12 ? Math.atan2(l1 - a, b) : (a >= d ? 0 : Math.PI / 2);
  const px = scale() / cellSize();
  ctx.save();
  ctx.strokeStyle = style;
  ctx.lineWidth = 1.5;
  ctx.beginPath();
  ctx.ellipse(cx, cy, k * Math.sqrt(l1) * px, k * Math.sqrt(l2) * px, -angle, 0, 2 * Math.PI);
  ctx.stroke();
  ctx.restore();
}

function draw() {
  const s = scale();
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  const res = state.result;
  if (res && res.value_map && $("showvalue").checked) {
    const vm = res.value_map, ppc = res.pixels_per_cell, ps = s / ppc;
    let lo = Infinity, hi = -Infinity;
    for (const row of vm) for (const v of row) if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    for (let r = 0; r < vm.length; r++) {
      for (let c = 0; c < vm[r].length; c++) {
        const v = vm[r][c];
        ctx.fillStyle = v === null ? "#333" : valueColour(v, lo, hi);
        ctx.fillRect(c * ps, r * ps, ps + 0.5, ps + 0.5);
      }
    }
  }
  for (let i = 0; i < nRows(); i++) {
    for (let j = 0; j < nCols(); j++) {
      if (state.rows[i][j] === "#") {
        ctx.fillStyle = "#111";
        ctx.fillRect(j * s, i * s, s, s);
      } else {
        ctx.strokeStyle = "rgba(0,0,0,0.15)";
        ctx.strokeRect(j * s, i * s, s, s);
      }
    }
  }
  if (res && res.steps.length) {
    if ($("showwindow").checked) {
      res.steps.forEach((st, k) => {
        const [cx, cy] = worldToCanvas(st.pose[0], st.pose[1]);
        const alpha = k === 0 ? 0.95 : 0.35;
        drawEllipse(cx, cy, st.covariance, 1, `rgba(0,170,255,${alpha})`);
        drawEllipse(cx, cy, st.covariance, 2, `rgba(0,170,255,${alpha * 0.6})`);
      });
    }
    ctx.strokeStyle = "#ff7a00";
    ctx.lineWidth = 3;
    ctx.beginPath();
    const p0 = worldToCanvas(res.steps[0].pose[0], res.steps[0].pose[1]);
    ctx.moveTo(p0[0], p0[1]);
    for (const st of res.steps) {
      const p = worldToCanvas(st.absolute[0], st.absolute[1]);
      ctx.lineTo(p[0], p[1]);
    }
    ctx.stroke();
    ctx.fillStyle = "#ff7a00";
    for (const st of res.steps) {
      const p = worldToCanvas(st.absolute[0], st.absolute[1]);
      ctx.beginPath();
      ctx.arc(p[0], p[1], 4, 0, 2 * Math.PI);
      ctx.fill();
    }
  }
  for (const [cell, colour] of [[state.start, "#1a9e3a"], [state.goal, "#d62728"]]) {
    if (!cell) continue;
    const [x, y] = cellCentre(cell[0], cell[1]);
    const [cx, cy] = worldToCanvas(x, y);
    ctx.fillStyle = colour;
    ctx.beginPath();
    ctx.arc(cx, cy, Math.max(5, s * 0.22), 0, 2 * Math.PI);
    ctx.fill();
  }
}

function updateSummary() {
  const fmt = (xy) => xy ? `(${xy[0].toFixed(2)}, ${xy[1].toFixed(2)})` : "–";
  $("start-xy").textContent = state.start ? fmt(cellCentre(...state.start)) : "–";
  $("goal-xy").textContent = state.goal ? fmt(cellCentre(...state.goal)) : "–";
  const res = state.result;
  $("path-steps").textContent = res ? String(res.steps.length) : "0";
  $("path-stop").textContent = res ? res.stop : "–";
  $("model").textContent = res ? `${res.model.ref} ${res.model.sha256.slice(0, 10)}…` : "–";
  const ol = $("steps");
  ol.innerHTML = "";
  if (res) {
    for (const st of res.steps) {
      const li = document.createElement("li");
      li.textContent = `→ ${fmt(st.absolute)}  Δ ${fmt(st.subgoal)}`;
      ol.appendChild(li);
    }
  }
}

// ---------------------------------------------------------------- server calls
async function plan() {
  if (!state.start || !state.goal) {
    setStatus("place a start and a goal");
    document.body.dataset.state = "waiting";
    state.result = null;
    updateSummary(); draw();
    return;
  }
  const seq = ++state.planSeq;
  document.body.dataset.state = "planning";
  setStatus("planning…");
  const body = {
    planner: $("planner").value || "ball",
    grid: state.rows,
    cell_size: cellSize(),
    pose: cellCentre(...state.start),
    goal: cellCentre(...state.goal),
    max_steps: parseInt($("maxsteps").value, 10) || 32,
    return_value_map: true,
  };
  try {
    const res = await getJSON("/v1/plan_path", {
      method: "POST", headers: {"content-type": "application/json"}, body: JSON.stringify(body),
    });
    if (seq !== state.planSeq) return;
    state.result = res;
    setStatus(`${res.steps.length} subgoal(s), ${res.stop}`);
    document.body.dataset.state = "planned";
  } catch (err) {
    if (seq !== state.planSeq) return;
    state.result = null;
    setStatus(String(err.message || err), true);
    document.body.dataset.state = "error";
  }
  updateSummary(); draw();
}

async function loadPlanners() {
  const data = await getJSON("/v1/models?kind=planner");
  const sel = $("planner");
  sel.innerHTML = "";
  for (const m of data.models) {
    for (const v of [...m.versions].reverse()) {
      const opt = document.createElement("option");
      opt.value = `planner/${m.name}@${v}`;
      opt.textContent = `${m.name}@${v}${v === m.latest ? " (latest)" : ""}`;
      sel.appendChild(opt);
    }
  }
  if (!sel.options.length) setStatus("no planners in this registry", true);
  // start on what the server plans with by default (hide serve --default-planner: its stable version)
  try {
    const ready = await getJSON("/readyz");
    const ref = ready.planner && ready.planner.ref;
    if (ref && [...sel.options].some((o) => o.value === ref)) sel.value = ref;
  } catch (err) { /* not ready: keep the first planner listed */ }
}

async function loadPresets() {
  const data = await getJSON("/v1/layouts");
  const sel = $("preset");
  state.presets = data.layouts;
  data.layouts.forEach((lay, k) => {
    const opt = document.createElement("option");
    opt.value = String(k);
    opt.textContent = `${lay.suite} / ${lay.variant}`;
    sel.appendChild(opt);
  });
}

// ---------------------------------------------------------------- events
canvas.addEventListener("click", (ev) => {
  const rect = canvas.getBoundingClientRect();
  const s = scale();
  const j = Math.floor((ev.clientX - rect.left) * (canvas.width / rect.width) / s);
  const i = Math.floor((ev.clientY - rect.top) * (canvas.height / rect.height) / s);
  if (i < 0 || j < 0 || i >= nRows() || j >= nCols()) return;
  const mode = document.querySelector("input[name=mode]:checked").value;
  const same = (a) => a && a[0] === i && a[1] === j;
  if (mode === "wall") {
    if (same(state.start) || same(state.goal)) return;
    setCell(i, j, state.rows[i][j] === "#" ? "." : "#");
  } else {
    if (state.rows[i][j] === "#") setCell(i, j, ".");
    state[mode] = [i, j];
  }
  plan();
});

$("preset").addEventListener("change", () => {
  const k = $("preset").value;
  if (k === "") return;
  setRows(state.presets[parseInt(k, 10)].rows);
  plan();
});
$("empty").addEventListener("click", () => {
  emptyMaze(parseInt($("rows").value, 10) || 8, parseInt($("cols").value, 10) || 8);
  plan();
});
$("plan").addEventListener("click", plan);
$("planner").addEventListener("change", plan);
$("cell").addEventListener("change", plan);
$("showvalue").addEventListener("change", draw);
$("showwindow").addEventListener("change", draw);

(async function init() {
  emptyMaze(8, 8);
  draw();
  try {
    await Promise.all([loadPlanners(), loadPresets()]);
    setStatus("ready: choose a preset or draw walls, then place start and goal");
    document.body.dataset.state = "ready";
  } catch (err) {
    setStatus(`cannot reach the server: ${err.message || err}`, true);
    document.body.dataset.state = "error";
  }
  updateSummary();
})();
