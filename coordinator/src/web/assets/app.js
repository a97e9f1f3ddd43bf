// gprl's live page: listens to the server's `state` events (the whole page state as JSON, see
// coordinator/src/web/page.rs) and redraws plain SVG. No library, no network beyond this server.
"use strict";

const SVG = "http://www.w3.org/2000/svg";

// An SVG element with attributes.
function el(name, attrs, text) {
  const e = document.createElementNS(SVG, name);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  if (text !== undefined) e.textContent = text;
  return e;
}

// A number for people: 3 significant digits, thousands as k/M.
function fmt(x) {
  if (x === null || x === undefined || !isFinite(x)) return "–";
  const a = Math.abs(x);
  if (a >= 1e6) return (x / 1e6).toFixed(2) + "M";
  if (a >= 1e4) return (x / 1e3).toFixed(1) + "k";
  if (a >= 100) return x.toFixed(0);
  return x.toPrecision(3);
}

// Seconds as h:mm:ss.
function duration(s) {
  if (s === null || s === undefined || !isFinite(s)) return "–";
  s = Math.round(s);
  const h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60), r = s % 60;
  return (h > 0 ? h + ":" + String(m).padStart(2, "0") : String(m)) + ":" + String(r).padStart(2, "0");
}

// A linear scale from [lo, hi] to [a, b], widened when the domain is a point.
function scale(lo, hi, a, b) {
  if (!(hi > lo)) { const pad = Math.abs(lo) > 0 ? Math.abs(lo) * 0.1 : 1; lo -= pad; hi += pad; }
  return (v) => a + ((v - lo) / (hi - lo)) * (b - a);
}

// Axes with a few ticks in a W×H chart with margin M; returns the scales. The y axis spans `ys`, or `ydomain`
// ([lo, hi]) when given. Tick labels sit next to the axes and the axis labels beyond them (the x label under the
// x ticks, the y label turned along the left edge), so neither is drawn over the other; the margins leave room
// for both (see MARGIN).
function axes(svg, xs, ys, W, H, M, xlabel, ylabel, ydomain) {
  const [ylo, yhi] = ydomain || [Math.min(...ys), Math.max(...ys)];
  const x = scale(Math.min(...xs), Math.max(...xs), M.l, W - M.r);
  const y = scale(ylo, yhi, H - M.b, M.t);
  // On an axis of whole numbers (generations, complexity, counts), whole ticks a round step apart (1, 2 or 5
  // times a power of ten); on others n + 1 evenly spaced ticks from end to end.
  const ticks = (vals, lo, hi, n) => {
    if (!(hi > lo)) return [lo];
    const out = [];
    if (vals.every((v) => Number.isInteger(v))) {
      const raw = (hi - lo) / n, p = Math.pow(10, Math.floor(Math.log10(raw)));
      const step = Math.max(1, [1, 2, 5, 10].map((m) => m * p).find((k) => k >= raw));
      for (let t = Math.ceil(lo / step) * step; t <= hi; t += step) out.push(t);
      return out;
    }
    for (let i = 0; i <= n; i++) out.push(lo + ((hi - lo) * i) / n);
    return out;
  };
  const label = (t, vals) => (vals.every((v) => Number.isInteger(v)) && Math.abs(t) < 1e4 ? String(t) : fmt(t));
  for (const t of ticks(ys, ylo, yhi, 4)) {
    svg.appendChild(el("line", { class: "grid", x1: M.l, x2: W - M.r, y1: y(t), y2: y(t) }));
    svg.appendChild(el("text", { class: "ytick", x: M.l - 5, y: y(t) + 4, "text-anchor": "end" }, label(t, ys)));
  }
  const xt = ticks(xs, Math.min(...xs), Math.max(...xs), Math.max(2, Math.min(6, Math.floor((W - M.l - M.r) / 70))));
  xt.forEach((t) => {
    // A tick at the axis' right end ends there instead of being cut off by the edge.
    const anchor = x(t) > W - M.r - 12 ? "end" : "middle";
    svg.appendChild(el("text", { class: "xtick", x: x(t), y: H - M.b + 16, "text-anchor": anchor }, label(t, xs)));
  });
  svg.appendChild(el("line", { class: "axis", x1: M.l, x2: W - M.r, y1: H - M.b, y2: H - M.b }));
  svg.appendChild(el("line", { class: "axis", x1: M.l, x2: M.l, y1: M.t, y2: H - M.b }));
  if (xlabel) svg.appendChild(el("text", { class: "xlabel", x: (M.l + W - M.r) / 2, y: H - 6, "text-anchor": "middle" }, xlabel));
  if (ylabel) {
    const cy = (M.t + H - M.b) / 2;
    svg.appendChild(el("text", { class: "ylabel", x: 14, y: cy, "text-anchor": "middle", transform: `rotate(-90 14 ${cy})` }, ylabel));
  }
  return { x, y };
}

// Margins that leave room for tick labels and axis labels: `ylabel` adds a column for the turned y label.
function MARGIN(ylabel) {
  return { l: ylabel ? 70 : 52, r: 14, t: 12, b: 42 };
}

// The width in CSS pixels the element with id `id` gives a chart (at least `min`): charts are drawn at the
// size they are shown, so their text is the stylesheet's size at any window width.
function widthOf(id, min) {
  const box = document.getElementById(id);
  const w = box ? box.clientWidth : 0;
  return Math.max(min, Math.floor(w || min));
}

// A clip path for the plot area of `svg` (lines that leave the y range end at the axes).
let clips = 0;
function clip(svg, W, H, M) {
  const id = `clip${clips++}`;
  const c = el("clipPath", { id });
  c.appendChild(el("rect", { x: M.l, y: M.t, width: W - M.l - M.r, height: H - M.t - M.b }));
  svg.appendChild(c);
  return `url(#${id})`;
}

// Replaces the children of the element with id `id` by `node`.
function put(id, node) {
  const box = document.getElementById(id);
  box.replaceChildren(node);
}

// A grey note instead of a chart.
function empty(text) {
  const d = document.createElement("div");
  d.className = "empty";
  d.textContent = text;
  return d;
}

function drawFront(s) {
  const pts = s.front, prev = s.previous_front;
  if (pts.length === 0) { put("front", empty("no front yet")); return; }
  const W = widthOf("front", 320), H = 320, M = MARGIN(true);
  const svg = el("svg", { viewBox: `0 0 ${W} ${H}`, width: W, height: H, role: "img" });
  const chosen = s.chosen;
  // The pick is drawn even when the front does not list it (its evaluation floor can choose a dominated one).
  const all = pts.concat(prev, chosen ? [chosen] : []);
  const { x, y } = axes(svg, all.map((p) => p.complexity), all.map((p) => p.mean), W, H, M, "complexity", "mean return");
  for (const p of prev) svg.appendChild(el("circle", { class: "prev", cx: x(p.complexity), cy: y(p.mean), r: 4 }));
  // The front as a staircase: lower complexity, lower score.
  const sorted = pts.slice().sort((a, b) => a.complexity - b.complexity || b.mean - a.mean);
  let d = "";
  sorted.forEach((p, i) => { d += (i === 0 ? "M" : "H" + x(p.complexity) + "V") + (i === 0 ? x(p.complexity) + "," + y(p.mean) : y(p.mean)); });
  svg.appendChild(el("path", { class: "step", d }));
  const box = document.getElementById("formula");
  for (const p of pts) {
    const c = el("circle", { class: "pt", cx: x(p.complexity), cy: y(p.mean), r: 5, "data-id": p.id });
    c.appendChild(el("title", {}, `#${p.id}  mean ${fmt(p.mean)}  complexity ${p.complexity}  (${p.evaluations} episodes)\n${p.formula}`));
    c.addEventListener("mouseenter", () => { box.dataset.hovered = "1"; box.textContent = `#${p.id}: mean ${fmt(p.mean)}, complexity ${p.complexity}\n${p.formula}`; });
    svg.appendChild(c);
  }
  if (chosen) {
    if (!chosen.on_front) {
      const c = el("circle", { class: "off-front", cx: x(chosen.complexity), cy: y(chosen.mean), r: 5, "data-id": chosen.id });
      c.appendChild(el("title", {}, chosenText(chosen)));
      svg.appendChild(c);
    }
    svg.appendChild(el("circle", { class: "pick", cx: x(chosen.complexity), cy: y(chosen.mean), r: 9, "data-id": chosen.id }));
    if (!box.dataset.hovered) box.textContent = chosenText(chosen);
  }
  put("front", svg);
}

// What the box under the front says of the pick: its point, its test once there is one, and why it may lie
// off the front.
function chosenText(c) {
  const test = c.test ? `; test ${fmt(c.test.mean)} ± ${fmt(c.test.std)} over ${c.test.episodes} episodes` : "";
  const off = c.on_front ? "" : " (not on the front: the pick considers only policies evaluated enough, see min_evaluations in docs/runs.md)";
  return `${c.test ? "chosen" : "pick"} #${c.id}: mean ${fmt(c.mean)} over ${c.evaluations} episodes, complexity ${c.complexity}${test}${off}\n${c.formula}`;
}

// The colours of a chart's series, in order (app.css's path.c0, c1, c2).
const SERIES = ["#0969da", "#bf8700", "#8c959f"];

// One small chart of several series over the generations, `W` pixels wide. With `robust`, when a series'
// generation-0 value lies outside the range of every later generation (the initial population's mean is far
// below what selection keeps), the y axis spans the later generations only and the caption says what is off it.
function curve(title, gens, series, W, robust) {
  const fig = document.createElement("figure");
  const cap = document.createElement("figcaption");
  cap.textContent = title;
  series.forEach((s, i) => {
    const key = document.createElement("span");
    key.className = "legend";
    key.innerHTML = `<i style="background:${SERIES[i]}"></i>`;
    key.appendChild(document.createTextNode(s.name));
    cap.appendChild(key);
  });
  fig.appendChild(cap);
  const H = 170, M = MARGIN(false);
  const svg = el("svg", { viewBox: `0 0 ${W} ${H}`, width: W, height: H });
  const finite = (v) => v !== null && isFinite(v);
  const ys = [];
  for (const s of series) for (const v of s.values) if (finite(v)) ys.push(v);
  if (gens.length === 0 || ys.length === 0) { fig.appendChild(empty("no generation yet")); return fig; }
  let ydomain = null;
  if (robust && gens.length >= 3 && gens[0] === 0) {
    const later = [];
    for (const s of series) for (const v of s.values.slice(1)) if (finite(v)) later.push(v);
    const lo = Math.min(...later), hi = Math.max(...later);
    const off = series.filter((s) => finite(s.values[0]) && (s.values[0] < lo || s.values[0] > hi));
    if (later.length && hi > lo && off.length) {
      ydomain = [lo, hi];
      const note = document.createElement("div");
      note.className = "clipped";
      note.textContent = "y axis from generation 1 on; off it: " +
        off.map((s) => `${s.name} at generation 0 (${fmt(s.values[0])}, ${s.values[0] < lo ? "below" : "above"})`).join(", ");
      fig.appendChild(note);
    }
  }
  const { x, y } = axes(svg, gens, ys, W, H, M, "generation", "", ydomain);
  const clipped = clip(svg, W, H, M);
  series.forEach((s, i) => {
    let d = "", pen = "M", n = 0;
    s.values.forEach((v, j) => {
      if (!finite(v)) { pen = "M"; return; }
      d += `${pen}${x(gens[j]).toFixed(1)},${y(v).toFixed(1)}`;
      pen = "L";
      n++;
    });
    svg.appendChild(el("path", { class: `line c${i} ${s.cls || ""}`, d, "data-n": n, "clip-path": clipped }));
  });
  fig.appendChild(svg);
  return fig;
}

function drawCurves(s) {
  const h = s.history;
  const g = h.map((p) => p.generation);
  const box = document.createElement("div");
  box.className = "curves";
  // As many columns of at least 280 px as fit, each chart drawn at its column's width.
  const gap = 8, width = widthOf("curves", 280);
  const columns = Math.max(1, Math.min(4, Math.floor((width + gap) / (280 + gap))));
  const W = Math.floor((width - gap * (columns - 1)) / columns);
  box.style.gridTemplateColumns = `repeat(${columns}, 1fr)`;
  box.appendChild(curve("score", g, [
    { name: "best mean", values: h.map((p) => p.best_mean), cls: "best" },
    { name: "population mean", values: h.map((p) => p.population_mean) },
  ], W, true));
  box.appendChild(curve("front size", g, [{ name: "policies", values: h.map((p) => p.front_size) }], W));
  box.appendChild(curve("episodes / s", g, [{ name: "this generation", values: h.map((p) => p.episodes_per_second) }], W));
  box.appendChild(curve("episodes", g, [
    { name: "spent", values: h.map((p) => p.episodes) },
    { name: "planned", values: h.map((p) => p.planned_episodes) },
  ], W));
  document.getElementById("curves").replaceWith(box);
  box.id = "curves";
}

function drawBandit(s) {
  const b = s.bandit;
  if (!b) { put("bandit", empty("no generation yet")); return; }
  const wrap = document.createElement("div");
  const total = b.spread.reduce((a, p) => a + p[1], 0);
  const head = document.createElement("div");
  head.textContent = `generation ${b.generation}: budget ${b.budget} rounds` + (b.spread.length ? `, ${total} episodes over ${b.spread.length} policies` : "");
  wrap.appendChild(head);
  if (b.spread.length) {
    const W = widthOf("bandit", 280), H = 170, M = MARGIN(true);
    const svg = el("svg", { viewBox: `0 0 ${W} ${H}`, width: W, height: H });
    const max = Math.max(...b.spread.map((p) => p[1]), 1);
    const bw = (W - M.l - M.r) / b.spread.length;
    const y = scale(0, max, H - M.b, M.t);
    axes(svg, [0, b.spread.length], [0, max], W, H, M, "policies, most episodes first", "episodes");
    b.spread.forEach((p, i) => {
      const r = el("rect", { class: "bar", x: M.l + i * bw, y: y(p[1]), width: Math.max(bw - 1, 0.5), height: H - M.b - y(p[1]) });
      r.appendChild(el("title", {}, `policy #${p[0]}: ${p[1]} episodes`));
      svg.appendChild(r);
    });
    wrap.appendChild(svg);
  }
  put("bandit", wrap);
}

function drawWorkers(s) {
  const w = s.workers;
  if (!w) { put("workers", empty(`no remote workers (${s.evaluator || "embedded"})`)); return; }
  const t = document.createElement("table");
  const rows = [
    ["connected (remote)", w.connected], ["local threads", w.local], ["slots", w.slots],
    ["busy", (100 * w.busy).toFixed(0) + " %"], ["jobs queued", w.queued], ["episodes / s (5 s)", fmt(w.episodes_per_second)],
    ["lost", w.lost], ["quarantined", w.quarantined], ["re-queued leases", w.requeued],
  ];
  for (const [k, v] of rows) {
    const tr = t.insertRow();
    tr.insertCell().textContent = k;
    const c = tr.insertCell();
    c.className = "n";
    c.textContent = v;
  }
  put("workers", t);
}

// archive.svg's palette (coordinator/src/output/archive.rs: `colour`), viridis-like: dark blue for the lowest
// best mean, through green, to yellow for the highest; it reads in grey too.
const VIRIDIS = [[0, [68, 1, 84]], [0.25, [59, 82, 139]], [0.5, [33, 145, 140]], [0.75, [94, 201, 98]], [1, [253, 231, 37]]];
function viridis(t) {
  t = Math.min(1, Math.max(0, t));
  let k = VIRIDIS.findIndex((s) => s[0] >= t);
  k = Math.max(1, k < 0 ? VIRIDIS.length - 1 : k);
  const [t0, a] = VIRIDIS[k - 1], [t1, b] = VIRIDIS[k];
  const u = (t - t0) / (t1 - t0);
  const c = (i) => Math.round(a[i] + (b[i] - a[i]) * u);
  return `rgb(${c(0)}, ${c(1)}, ${c(2)})`;
}

function drawArchive(s) {
  const a = s.archive;
  const panel = document.getElementById("archive-panel");
  if (!a || !Array.isArray(a.features) || a.features.length < 1 || !Array.isArray(a.cells)) { panel.hidden = true; return; }
  panel.hidden = false;
  const fx = a.features[0], fy = a.features[1] || { name: "", bins: 1, low: 0, high: 1 };
  const best = (members) => members.reduce((m, x) => (m === null || x.mean > m.mean ? x : m), null);
  const cells = a.cells.map((c) => ({ i: c.cell[0], j: c.cell.length > 1 ? c.cell[1] : 0, best: best(c.members || []), members: c.members || [] }))
    .filter((c) => c.best !== null);
  const means = cells.map((c) => c.best.mean);
  const lo = Math.min(...means), hi = Math.max(...means);
  // The heatmap on the left, the colour scale on the right (as archive.svg).
  const W = widthOf("archive", 420), H = 380, M = { l: 70, r: 96, t: 26, b: 42 };
  const svg = el("svg", { viewBox: `0 0 ${W} ${H}`, width: W, height: H });
  const pw = W - M.l - M.r, ph = H - M.t - M.b;
  const cw = pw / fx.bins, ch = ph / fy.bins;
  for (let i = 0; i < fx.bins; i++) for (let j = 0; j < fy.bins; j++) {
    svg.appendChild(el("rect", { x: M.l + i * cw, y: H - M.b - (j + 1) * ch, width: cw - 1, height: ch - 1, fill: "#f0f2f4" }));
  }
  const t = (mean) => (hi > lo ? (mean - lo) / (hi - lo) : 1);
  for (const c of cells) {
    const r = el("rect", { class: "cell", x: M.l + c.i * cw, y: H - M.b - (c.j + 1) * ch, width: cw - 1, height: ch - 1, fill: viridis(t(c.best.mean)) });
    const holds = c.members.some((m) => m.id === a.chosen);
    r.appendChild(el("title", {}, `cell [${c.i}, ${c.j}]: ${c.members.length} member(s); best #${c.best.id} mean ${fmt(c.best.mean)}, complexity ${c.best.complexity}` +
      (holds ? ` (holds the chosen #${a.chosen})` : "") + `\n${c.best.formula}`));
    svg.appendChild(r);
  }
  // The chosen policy's cell (whether or not it is the cell's best), crossed in red as in archive.svg.
  const home = cells.find((c) => c.members.some((m) => m.id === a.chosen));
  if (home) {
    const cx = M.l + (home.i + 0.5) * cw - 0.5, cy = H - M.b - (home.j + 0.5) * ch - 0.5, k = Math.min(cw, ch, 24) * 0.35;
    const g = el("g", { class: "chosen-mark", "data-cell": `${home.i},${home.j}` });
    g.appendChild(el("line", { x1: cx - k, y1: cy - k, x2: cx + k, y2: cy + k }));
    g.appendChild(el("line", { x1: cx - k, y1: cy + k, x2: cx + k, y2: cy - k }));
    g.appendChild(el("title", {}, `the chosen policy #${a.chosen}`));
    svg.appendChild(g);
  }
  // Ticks at the bins' edges: the low end, the middle and the high end of each feature.
  const edges = (f) => [0, 0.5, 1].map((u) => [u, f.low + u * (f.high - f.low)]);
  for (const [u, v] of edges(fx)) {
    const anchor = u === 0 ? "start" : u === 1 ? "end" : "middle";
    svg.appendChild(el("text", { class: "xtick", x: M.l + u * pw, y: H - M.b + 16, "text-anchor": anchor }, fmt(v)));
  }
  svg.appendChild(el("text", { class: "xlabel", x: M.l + pw / 2, y: H - 6, "text-anchor": "middle" }, `mean |${fx.name}| (${fx.bins} bins)`));
  if (a.features[1]) {
    for (const [u, v] of edges(fy)) {
      svg.appendChild(el("text", { class: "ytick", x: M.l - 5, y: H - M.b - u * ph + (u === 0 ? 0 : u === 1 ? 9 : 4), "text-anchor": "end" }, fmt(v)));
    }
    const cy = M.t + ph / 2;
    svg.appendChild(el("text", { class: "ylabel", x: 14, y: cy, "text-anchor": "middle", transform: `rotate(-90 14 ${cy})` }, `mean |${fy.name}| (${fy.bins} bins)`));
  }
  // The colour scale: 20 bands from the lowest best mean (bottom) to the highest (top), labelled at both ends.
  const sx = W - M.r + 16, sw = 16;
  const scaleBox = el("g", { class: "scale" });
  for (let i = 0; i < 20; i++) {
    scaleBox.appendChild(el("rect", { x: sx, y: H - M.b - ((i + 1) * ph) / 20, width: sw, height: ph / 20 + 0.5, fill: viridis((i + 0.5) / 20) }));
  }
  scaleBox.appendChild(el("text", { class: "scale-hi", x: sx + sw + 4, y: M.t + 9 }, fmt(hi)));
  scaleBox.appendChild(el("text", { class: "scale-lo", x: sx + sw + 4, y: H - M.b }, fmt(lo)));
  scaleBox.appendChild(el("text", { x: sx - 2, y: M.t - 8 }, "best mean"));
  svg.appendChild(scaleBox);
  const chosenKey = home ? "; ×: the chosen policy's cell" : "";
  svg.appendChild(el("text", { x: M.l, y: M.t - 8 }, `generation ${a.generation}; best mean per cell, ${fmt(lo)} to ${fmt(hi)}${chosenKey}`));
  put("archive", svg);
}

function drawEvents(s) {
  const box = document.createElement("div");
  for (const e of s.events.slice().reverse()) {
    const d = document.createElement("div");
    const rest = Object.keys(e).filter((k) => k !== "time" && k !== "event" && k !== "generation")
      // Ids and counts are whole numbers: written in full, not as 23.4k or 2.00.
      .map((k) => `${k}=${typeof e[k] === "number" ? (Number.isInteger(e[k]) ? String(e[k]) : fmt(e[k])) : JSON.stringify(e[k])}`).join(" ");
    d.textContent = `${e.time}  gen ${e.generation === null ? "–" : e.generation}  ${e.event}  ${rest}`;
    box.appendChild(d);
  }
  if (!s.events.length) box.appendChild(empty("no events yet"));
  put("events", box);
}

function drawSummary(s) {
  document.getElementById("title").textContent = `gprl: ${s.env || "…"}`;
  document.title = `gprl ${s.env} (${s.status})`;
  const last = s.history.length ? s.history[s.history.length - 1] : null;
  const parts = [
    `status: ${s.status}`,
    last ? `generation ${last.generation} of ${s.generations}` : `generation – of ${s.generations}`,
    last ? `episodes ${fmt(last.episodes)} of ${fmt(s.planned_episodes)}` : `planned episodes ${fmt(s.planned_episodes)}`,
    last && !s.ended ? `ETA ${duration(last.eta_seconds)}` : "",
    // The evaluator as the run started it, and while it runs the workers it has now (the start's line says
    // "0 workers" for a run that waited for them).
    s.evaluator ? `evaluator: ${s.evaluator}` + (s.workers && !s.ended ? ` (now ${s.workers.connected} remote, ${s.workers.slots} slots)` : "") : "",
  ].filter((x) => x);
  const box = document.getElementById("summary");
  box.replaceChildren();
  for (const p of parts) { const sp = document.createElement("span"); sp.textContent = p; box.appendChild(sp); }
  if (s.messages.length) { const sp = document.createElement("span"); sp.textContent = s.messages[s.messages.length - 1]; box.appendChild(sp); }
}

function draw(s) {
  drawSummary(s);
  drawFront(s);
  drawCurves(s);
  drawBandit(s);
  drawWorkers(s);
  drawArchive(s);
  drawEvents(s);
  document.body.dataset.status = s.status;
  document.body.dataset.generations = String(s.history.length);
  document.body.dataset.front = String(s.front.length);
}

// The last state drawn, drawn again when the window's width changes (charts are drawn at their shown size).
let shown = null;
window.addEventListener("resize", () => { if (shown) draw(shown); });

const source = new EventSource("events");
source.addEventListener("state", (m) => {
  const s = JSON.parse(m.data);
  shown = s;
  draw(s);
  // A run that is over changes no more: stop listening (the server closes the stream too).
  if (s.ended) source.close();
});
