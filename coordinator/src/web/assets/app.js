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

// Axes with a few ticks in a W×H chart with margin M; returns the scales.
function axes(svg, xs, ys, W, H, M, xlabel, ylabel) {
  const x = scale(Math.min(...xs), Math.max(...xs), M.l, W - M.r);
  const y = scale(Math.min(...ys), Math.max(...ys), H - M.b, M.t);
  // Evenly spaced ticks; on an axis of whole numbers (generations, complexity, counts) only whole ticks.
  const ticks = (vals, n) => {
    const lo = Math.min(...vals), hi = Math.max(...vals);
    if (!(hi > lo)) return [lo];
    const whole = vals.every((v) => Number.isInteger(v));
    const out = [];
    for (let i = 0; i <= n; i++) {
      const t = lo + ((hi - lo) * i) / n;
      const r = whole ? Math.round(t) : t;
      if (!out.includes(r)) out.push(r);
    }
    return out;
  };
  const label = (t, vals) => (vals.every((v) => Number.isInteger(v)) && Math.abs(t) < 1e4 ? String(t) : fmt(t));
  for (const t of ticks(ys, 4)) {
    svg.appendChild(el("line", { class: "grid", x1: M.l, x2: W - M.r, y1: y(t), y2: y(t) }));
    svg.appendChild(el("text", { class: "ytick", x: M.l - 4, y: y(t) + 4, "text-anchor": "end" }, label(t, ys)));
  }
  const xt = ticks(xs, 5);
  xt.forEach((t, i) => {
    // The last tick ends at the axis' end instead of being cut off by the edge.
    const anchor = i === xt.length - 1 && xt.length > 1 ? "end" : "middle";
    svg.appendChild(el("text", { class: "xtick", x: x(t), y: H - M.b + 14, "text-anchor": anchor }, label(t, xs)));
  });
  svg.appendChild(el("line", { class: "axis", x1: M.l, x2: W - M.r, y1: H - M.b, y2: H - M.b }));
  svg.appendChild(el("line", { class: "axis", x1: M.l, x2: M.l, y1: M.t, y2: H - M.b }));
  if (xlabel) svg.appendChild(el("text", { x: (M.l + W - M.r) / 2, y: H - 2, "text-anchor": "middle" }, xlabel));
  if (ylabel) svg.appendChild(el("text", { x: 4, y: M.t - 4 }, ylabel));
  return { x, y };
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
  const W = 900, H = 320, M = { l: 56, r: 16, t: 14, b: 30 };
  const svg = el("svg", { viewBox: `0 0 ${W} ${H}`, role: "img" });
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

// One small chart of several series over the generations.
function curve(title, gens, series) {
  const fig = document.createElement("figure");
  const cap = document.createElement("figcaption");
  cap.textContent = title;
  series.forEach((s, i) => {
    const key = document.createElement("span");
    key.className = "legend";
    key.innerHTML = `<i style="background:${["#0969da", "#bf8700", "#8c959f"][i]}"></i>`;
    key.appendChild(document.createTextNode(s.name));
    cap.appendChild(key);
  });
  fig.appendChild(cap);
  const W = 300, H = 150, M = { l: 46, r: 8, t: 10, b: 22 };
  const svg = el("svg", { viewBox: `0 0 ${W} ${H}` });
  const ys = [];
  for (const s of series) for (const v of s.values) if (v !== null && isFinite(v)) ys.push(v);
  if (gens.length === 0 || ys.length === 0) { fig.appendChild(empty("no generation yet")); return fig; }
  const { x, y } = axes(svg, gens, ys, W, H, M, "generation", "");
  series.forEach((s, i) => {
    let d = "", pen = "M", n = 0;
    s.values.forEach((v, j) => {
      if (v === null || !isFinite(v)) { pen = "M"; return; }
      d += `${pen}${x(gens[j]).toFixed(1)},${y(v).toFixed(1)}`;
      pen = "L";
      n++;
    });
    svg.appendChild(el("path", { class: `line c${i} ${s.cls || ""}`, d, "data-n": n }));
  });
  fig.appendChild(svg);
  return fig;
}

function drawCurves(s) {
  const h = s.history;
  const g = h.map((p) => p.generation);
  const box = document.createElement("div");
  box.className = "curves";
  box.appendChild(curve("score", g, [
    { name: "best mean", values: h.map((p) => p.best_mean), cls: "best" },
    { name: "population mean", values: h.map((p) => p.population_mean) },
  ]));
  box.appendChild(curve("front size", g, [{ name: "policies", values: h.map((p) => p.front_size) }]));
  box.appendChild(curve("episodes / s", g, [{ name: "this generation", values: h.map((p) => p.episodes_per_second) }]));
  box.appendChild(curve("episodes", g, [
    { name: "spent", values: h.map((p) => p.episodes) },
    { name: "planned", values: h.map((p) => p.planned_episodes) },
  ]));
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
    const W = 420, H = 150, M = { l: 40, r: 6, t: 14, b: 30 };
    const svg = el("svg", { viewBox: `0 0 ${W} ${H}` });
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

function drawArchive(s) {
  const a = s.archive;
  const panel = document.getElementById("archive-panel");
  if (!a || !Array.isArray(a.features) || a.features.length < 1 || !Array.isArray(a.cells)) { panel.hidden = true; return; }
  panel.hidden = false;
  const fx = a.features[0], fy = a.features[1] || { name: "", bins: 1, low: 0, high: 1 };
  const best = (members) => members.reduce((m, x) => (m === null || x.mean > m.mean ? x : m), null);
  const cells = a.cells.map((c) => ({ i: c.cell[0], j: c.cell.length > 1 ? c.cell[1] : 0, best: best(c.members || []), n: (c.members || []).length }))
    .filter((c) => c.best !== null);
  const means = cells.map((c) => c.best.mean);
  const lo = Math.min(...means), hi = Math.max(...means);
  const W = 900, H = 360, M = { l: 60, r: 12, t: 10, b: 34 };
  const svg = el("svg", { viewBox: `0 0 ${W} ${H}` });
  const cw = (W - M.l - M.r) / fx.bins, ch = (H - M.t - M.b) / fy.bins;
  for (let i = 0; i < fx.bins; i++) for (let j = 0; j < fy.bins; j++) {
    svg.appendChild(el("rect", { x: M.l + i * cw, y: H - M.b - (j + 1) * ch, width: cw - 1, height: ch - 1, fill: "#f0f2f4" }));
  }
  for (const c of cells) {
    const t = hi > lo ? (c.best.mean - lo) / (hi - lo) : 1;
    const fill = `hsl(${210 - 170 * t}, 70%, ${70 - 30 * t}%)`;
    const r = el("rect", { class: "cell", x: M.l + c.i * cw, y: H - M.b - (c.j + 1) * ch, width: cw - 1, height: ch - 1, fill });
    r.appendChild(el("title", {}, `cell [${c.i}, ${c.j}]: ${c.n} member(s); best #${c.best.id} mean ${fmt(c.best.mean)}, complexity ${c.best.complexity}` +
      (c.best.id === a.chosen ? " (chosen)" : "") + `\n${c.best.formula}`));
    svg.appendChild(r);
    if (c.best.id === a.chosen) svg.appendChild(el("rect", { x: M.l + c.i * cw + 1, y: H - M.b - (c.j + 1) * ch + 1, width: cw - 3, height: ch - 3, fill: "none", stroke: "#cf222e", "stroke-width": 2 }));
  }
  svg.appendChild(el("text", { x: M.l, y: H - 18 }, `${fx.name}: ${fmt(fx.low)}`));
  svg.appendChild(el("text", { x: W - M.r, y: H - 18, "text-anchor": "end" }, fmt(fx.high)));
  svg.appendChild(el("text", { x: (M.l + W) / 2, y: H - 4, "text-anchor": "middle" }, `${fx.name} (${fx.bins} bins)`));
  if (a.features[1]) svg.appendChild(el("text", { x: 2, y: M.t + 10 }, `${fy.name} (${fy.bins} bins, ${fmt(fy.low)} to ${fmt(fy.high)})`));
  svg.appendChild(el("text", { x: W - M.r, y: M.t + 10, "text-anchor": "end" }, `generation ${a.generation}; best mean ${fmt(lo)} to ${fmt(hi)}`));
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

const source = new EventSource("events");
source.addEventListener("state", (m) => {
  const s = JSON.parse(m.data);
  draw(s);
  // A run that is over changes no more: stop listening (the server closes the stream too).
  if (s.ended) source.close();
});
