// siloheap serve: the page. The case's tables are edited in the form (and the inlets by
// dragging them on the cross-section); each change is sent to POST /api/solve, whose answer
// is drawn: the heap as a 3D surface, the cross-section with the walls and the inlets, a
// section through the heap, and the fill numbers. A bad value shows the CLI's line.
"use strict";

const SHAPES = {
  disk: (e) => ({ radius: e / 2, center: "0, 0" }),
  rectangle: (e) => ({ size: `${e}, ${e}` }),
  ellipse: (e) => ({ semi_axes: `${e / 2}, ${e / 4}`, center: "0, 0" }),
  annulus: (e) => ({ radius: e / 2, inner_radius: e / 10, center: "0, 0" }),
};
const DRAG_PIXELS = 14;
const state = { tables: null, answer: null, solves: 0, pending: null, busy: false, drag: null };

function shown(value) {
  if (Array.isArray(value)) {
    return value.every((v) => typeof v === "number") ? value.join(", ") : JSON.stringify(value);
  }
  return String(value);
}

function field(parent, name, value, onchange) {
  const label = document.createElement("label");
  label.textContent = name.replace(/_/g, " ");
  const input = document.createElement("input");
  input.name = name;
  input.value = shown(value);
  input.addEventListener("change", () => onchange(input.value));
  label.appendChild(input);
  parent.appendChild(label);
  return input;
}

function extent() {
  const a = state.answer;
  if (!a || !a.ok) return 1;
  const xs = a.surface.x, ys = a.surface.y;
  return Math.max(Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys));
}

function buildSilo() {
  const box = document.getElementById("silo");
  box.querySelectorAll("label").forEach((n) => n.remove());
  const silo = state.tables.silo;
  const label = document.createElement("label");
  label.textContent = "shape";
  const select = document.createElement("select");
  select.name = "shape";
  const shapes = Object.keys(SHAPES).includes(silo.shape) ? Object.keys(SHAPES) : [silo.shape, ...Object.keys(SHAPES)];
  for (const s of shapes) {
    const option = document.createElement("option");
    option.value = option.textContent = s;
    select.appendChild(option);
  }
  select.value = silo.shape;
  select.addEventListener("change", () => {
    state.tables.silo = { shape: select.value, ...SHAPES[select.value](extent()) };
    buildSilo();
    solve();
  });
  label.appendChild(select);
  box.appendChild(label);
  for (const [key, value] of Object.entries(silo)) {
    if (key === "shape") continue;
    field(box, key, value, (text) => { silo[key] = text; solve(); });
  }
}

function buildTable(id, table) {
  const box = document.getElementById(id);
  box.querySelectorAll("label").forEach((n) => n.remove());
  for (const [key, value] of Object.entries(table)) {
    field(box, key, value, (text) => { table[key] = text; solve(); });
  }
}

function buildSources() {
  const box = document.getElementById("sources");
  box.innerHTML = "";
  state.tables.source.forEach((term, k) => {
    const set = document.createElement("fieldset");
    set.id = `source-${k}`;
    const legend = document.createElement("legend");
    legend.textContent = `inlet ${k + 1} (${term.kind})`;
    set.appendChild(legend);
    for (const [key, value] of Object.entries(term)) {
      if (key === "kind") continue;
      field(set, key, value, (text) => { term[key] = text; solve(); });
    }
    box.appendChild(set);
  });
}

function buildForm() {
  if (!state.tables.material) state.tables.material = {};
  document.getElementById("title").textContent = state.tables.title || "siloheap";
  buildSilo();
  buildTable("material", state.tables.material);
  buildSources();
}

function showNumbers(answer) {
  const table = document.getElementById("numbers");
  table.innerHTML = "";
  for (const row of answer.numbers) {
    const tr = document.createElement("tr");
    tr.dataset.key = row.key;
    tr.innerHTML = `<td>${row.label}</td><td class="value">${row.text ?? "—"}</td><td>${row.unit}</td>`;
    table.appendChild(tr);
  }
  document.getElementById("note").textContent = `${answer.note}; mesh h = ${answer.h.toPrecision(3)}, ${answer.nodes} nodes`;
}

function draw(answer) {
  const s = answer.surface;
  Plotly.react("surface", [{
    type: "mesh3d", x: s.x, y: s.y, z: s.z, i: s.i, j: s.j, k: s.k, intensity: s.z,
    colorscale: "Viridis", colorbar: { title: { text: "u" } }, name: "heap",
  }], {
    title: { text: "the heap when it first touches the top" }, margin: { l: 0, r: 0, t: 40, b: 0 },
    scene: { xaxis: { title: { text: "x" } }, yaxis: { title: { text: "y" } }, zaxis: { title: { text: "u" } }, aspectmode: "data" },
  });
  const inlets = answer.inlets;
  Plotly.react("cross", [
    { type: "scatter", mode: "lines", x: answer.outline.x, y: answer.outline.y, line: { color: "#444" }, name: "wall", hoverinfo: "skip" },
    { type: "scatter", mode: "lines", x: [Math.min(...s.x), Math.max(...s.x)], y: [answer.section.y, answer.section.y],
      line: { color: "#999", dash: "dot" }, name: "section", hoverinfo: "skip" },
    { type: "scatter", mode: "markers", x: inlets.map((p) => p.x), y: inlets.map((p) => p.y),
      marker: { size: 14, color: "#d62728", symbol: "circle-open", line: { width: 3 } }, name: "inlets (drag)" },
  ], {
    title: { text: "cross-section: drag an inlet" }, dragmode: false, showlegend: false,
    margin: { l: 50, r: 10, t: 40, b: 40 },
    xaxis: { title: { text: "x" }, fixedrange: true }, yaxis: { title: { text: "y" }, fixedrange: true, scaleanchor: "x" },
  }, { displayModeBar: false });
  Plotly.react("section", [
    { type: "scatter", mode: "lines", x: answer.section.x, y: answer.section.z, name: "heap", line: { color: "#1f77b4" } },
    { type: "scatter", mode: "lines", x: [Math.min(...s.x), Math.max(...s.x)], y: [answer.height, answer.height],
      name: "top", line: { color: "#444", dash: "dash" } },
  ], {
    title: { text: `section at y = ${answer.section.y.toPrecision(3)}` }, margin: { l: 50, r: 10, t: 40, b: 40 },
    xaxis: { title: { text: "x" } }, yaxis: { title: { text: "u" } }, showlegend: false,
  }, { displayModeBar: false });
}

async function solve() {
  if (state.busy) { state.pending = true; return; }
  state.busy = true;
  document.body.dataset.state = "solving";
  const started = performance.now();
  try {
    const height = document.getElementById("height").value;
    const response = await fetch("/api/solve", {
      method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ tables: state.tables, height }),
    });
    const answer = await response.json();
    document.getElementById("error").textContent = answer.ok ? "" : answer.error;
    if (answer.ok) {
      state.answer = answer;
      showNumbers(answer);
      draw(answer);
    }
    const seconds = ((performance.now() - started) / 1000).toFixed(2);
    document.getElementById("status").textContent = answer.ok ? `answered in ${seconds} s` : "";
  } catch (err) {
    document.getElementById("error").textContent = `siloheap: error: the server did not answer (${err})`;
  } finally {
    state.busy = false;
    state.solves += 1;
    document.body.dataset.solves = String(state.solves);
    if (state.pending) { state.pending = false; solve(); } else { document.body.dataset.state = "ready"; }
  }
}

// Dragging an inlet: pixels to data through plotly's axes.
function axes() {
  const gd = document.getElementById("cross");
  return { gd, xa: gd._fullLayout.xaxis, ya: gd._fullLayout.yaxis, rect: gd.getBoundingClientRect() };
}

function inletPixel(k) {
  const { xa, ya, rect } = axes();
  const p = state.answer.inlets[k];
  return { x: rect.left + xa._offset + xa.d2p(p.x), y: rect.top + ya._offset + ya.d2p(p.y) };
}

function toData(event) {
  const { xa, ya, rect } = axes();
  return { x: xa.p2d(event.clientX - rect.left - xa._offset), y: ya.p2d(event.clientY - rect.top - ya._offset) };
}

function nearestInlet(event) {
  if (!state.answer || !state.answer.ok) return null;
  let best = null;
  state.answer.inlets.forEach((p, k) => {
    const q = inletPixel(k);
    const d = Math.hypot(q.x - event.clientX, q.y - event.clientY);
    if (d < DRAG_PIXELS && (best === null || d < best.d)) best = { k, d };
  });
  return best;
}

function setupDrag() {
  const cross = document.getElementById("cross");
  cross.addEventListener("mousedown", (event) => {
    const hit = nearestInlet(event);
    if (hit) { state.drag = hit.k; event.preventDefault(); event.stopPropagation(); }
  }, true);
  window.addEventListener("mousemove", (event) => {
    if (state.drag === null) return;
    const p = toData(event), inlet = state.answer.inlets[state.drag];
    inlet.x = p.x; inlet.y = p.y;
    Plotly.restyle("cross", { x: [state.answer.inlets.map((q) => q.x)], y: [state.answer.inlets.map((q) => q.y)] }, [2]);
  });
  window.addEventListener("mouseup", () => {
    if (state.drag === null) return;
    const inlet = state.answer.inlets[state.drag];
    state.drag = null;
    const term = state.tables.source[inlet.term];
    term[inlet.key] = `${Number(inlet.x.toPrecision(4))}, ${Number(inlet.y.toPrecision(4))}`;
    buildSources();
    solve();
  });
}

async function start() {
  const response = await fetch("/api/case");
  const initial = await response.json();
  state.tables = initial.tables;
  document.getElementById("height").value = String(initial.height);
  document.getElementById("height").addEventListener("change", solve);
  buildForm();
  setupDrag();
  await solve();
}

window.siloheap = { state, inletPixel, solve };
start();
