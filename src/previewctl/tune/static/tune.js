// previewctl tune: the page. It edits one document (the TOML configuration as JSON), sends it
// whole to the server on every change and draws what comes back (docs/tune.md).
"use strict";

const TOKEN = new URLSearchParams(location.search).get("token") || "";
const SETTLE_MS = 400;          // the minimal gamma and the margins: computed once the controls settle
const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf",
                "#7f7f7f", "#bcbd22", "#393b79", "#637939"];
const PREVIEW_ONLY = ["form", "horizon", "gamma", "margin", "method", "preview_disturbance"];

let doc = null;            // the document the controls edit
let schema = null;         // the kind's controls (/api/schema)
let result = null;         // the last good run
let pinned = null;         // {result, doc}
let lastMinimal = null;    // the last settled minimal gamma (its provisional stand-in while dragging)
let analysis = null;       // minimal gamma and margins of the settled document
let stash = {};            // the preview keys kept while an MRAC design has none
const ui = {square: {low: 0, high: 1, period: 10}, factors: {}};
const plots = {};
let poleSets = [], poleR = 1.1;   // what the poles' figure draws (its draw hook reads them)
let runs = 0;
window.tuneStats = {runs: 0};
window.tuneHistory = [];

// -- the server ------------------------------------------------------------------------------
async function api(name, body) {
  const r = await fetch("/api/" + name, {method: "POST", body: JSON.stringify(body),
    headers: {"Content-Type": "application/json", "X-Tune-Token": TOKEN}});
  const out = await r.json();
  const timing = r.headers.get("Server-Timing");
  out._server_ms = timing ? parseFloat(timing.split("dur=")[1]) : null;
  return out;
}

function decode(a) {
  const bin = atob(a.b64), bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  return new Float64Array(bytes.buffer);
}

const clone = (x) => JSON.parse(JSON.stringify(x));
const $ = (id) => document.getElementById(id);

function setStatus(text, bad) {
  const s = $("status");
  s.textContent = text;
  s.classList.toggle("bad", !!bad);
}

function showError(message, warnings) {
  const e = $("error");
  const text = [message, ...(warnings || []).map((w) => "warning: " + w)].filter(Boolean).join("\n");
  e.hidden = !text;
  e.classList.toggle("warning", !message && !!text);
  e.textContent = text;
  for (const id of ["plots", "summary", "stability"]) $(id).classList.toggle("stale", !!message);
}

// -- running -----------------------------------------------------------------------------------
let busy = false, queued = null, settleTimer = null, progressTimer = null;

function changed(settled, t0) {
  const start = t0 === undefined ? performance.now() : t0;
  clearTimeout(settleTimer);
  if (settled) {
    requestRun(true, start);
  } else {
    requestRun(false, start);
    settleTimer = setTimeout(() => requestRun(true, performance.now()), SETTLE_MS);
  }
}

function requestRun(settled, t0) {
  queued = {doc: clone(doc), settled, t0};
  if (!busy) pump();
}

function isMinimal(d) { return d.design && d.design.gamma === "minimal"; }

async function pump() {
  busy = true;
  while (queued) {
    const job = queued;
    queued = null;
    const body = {document: job.doc};
    if (!job.settled && isMinimal(job.doc) && lastMinimal !== null) {
      body.provisional_gamma = (job.doc.design.margin || 1.1) * lastMinimal;
    }
    startProgress(job);
    let res;
    const tSend = performance.now();
    let tGot = tSend, tDrawn = tSend;
    try {
      res = await api("run", body);
      tGot = performance.now();
    } catch (err) {
      res = {error: "the server does not answer (" + err + "): is previewctl tune still running?"};
    }
    stopProgress();
    if (res.error && res.provisional) {
      // the last minimal gamma does not fit the weights being moved: wait for them to settle
      setStatus("gamma provisional and too small for these weights: the minimal gamma is recomputed " +
                "when they settle");
    } else if (res.error) {
      showError(res.error, res.warnings);
      setStatus("error", true);
    } else {
      showError(null, res.warnings);
      result = res;
      if (!res.provisional && res.minimal_gamma !== null) lastMinimal = res.minimal_gamma;
      drawAll();
      tDrawn = performance.now();
      setStatus(`${res.steps} samples, server ${res._server_ms.toFixed(1)} ms` +
                (res.provisional ? " (gamma provisional: the minimal gamma is recomputed when the weights settle)" : ""));
    }
    if (job.settled) runAnalysis(job.doc);
    await new Promise((ok) => requestAnimationFrame(() => {
      runs += 1;
      const now = performance.now();
      window.tuneStats = {runs, total_ms: now - job.t0, server_ms: res._server_ms, request_ms: tGot - tSend,
                          draw_ms: tDrawn - tGot, frame_ms: now - tDrawn, queued_ms: tSend - job.t0,
                          error: res.error || null, provisional: !!res.provisional, settled: job.settled};
      window.tuneHistory.push(window.tuneStats);   // read by benchmarks/bench_tune.py
      document.body.dataset.runs = String(runs);
      ok();
    }));
  }
  busy = false;
}

let analysisBusy = false;
async function runAnalysis(d) {
  analysisBusy = true;
  let out;
  try { out = await api("analysis", {document: d}); } finally { analysisBusy = false; }
  if (JSON.stringify(d) !== JSON.stringify(doc)) return;  // the controls moved on
  analysis = out.error ? null : out;
  if (!out.error && out.minimal_gamma !== null) lastMinimal = out.minimal_gamma;
  const g = $("minimal-gamma");
  if (g) g.textContent = out.error ? "" : (out.minimal_gamma === null ? "" :
    `minimal gamma = ${out.minimal_gamma.toPrecision(6)}: a smaller gamma is refused`);
  drawStability();
}

function startProgress(job) {
  const adaptive = schema && schema.adaptive;
  const t0 = performance.now();
  clearInterval(progressTimer);
  progressTimer = setTimeout(() => {   // only a run that takes a while shows it
    $("progress").hidden = false;
    const steps = result ? result.steps : "";
    const tick = () => {
      $("progress-text").textContent = `${adaptive ? "adaptive " : ""}${job.doc.design.kind || "preview"}: ` +
        `designing and simulating ${steps} samples, ${((performance.now() - t0) / 1000).toFixed(1)} s`;
    };
    tick();
    progressTimer = setInterval(tick, 200);
  }, 150);
}

function stopProgress() {
  clearTimeout(progressTimer);
  clearInterval(progressTimer);
  $("progress").hidden = true;
}

// -- the controls ----------------------------------------------------------------------------
function row(parent, label, title) {
  const r = document.createElement("div");
  r.className = "row";
  const l = document.createElement("label");
  l.textContent = label;
  l.title = title || label;
  r.appendChild(l);
  parent.appendChild(r);
  return r;
}

function fieldset(title) {
  const f = document.createElement("fieldset");
  const l = document.createElement("legend");
  l.textContent = title;
  f.appendChild(l);
  $("controls").appendChild(f);
  return f;
}

function el(tag, props, parent) {
  const e = Object.assign(document.createElement(tag), props || {});
  if (parent) parent.appendChild(e);
  return e;
}

function fmt(v) { return Math.abs(v) >= 1e4 || (Math.abs(v) < 1e-3 && v !== 0) ? v.toExponential(3) : v.toPrecision(4); }

// a log-scale slider over a positive value, its number box beside it
function logSlider(parent, id, label, value, onValue) {
  const r = row(parent, label);
  const lv = Math.log10(value);
  const s = el("input", {type: "range", id, min: String(Math.floor(lv) - 3), max: String(Math.ceil(lv) + 3),
                         step: "0.01", value: String(lv)}, r);
  const n = el("input", {type: "number", id: id + "-value", value: String(value), step: "any"}, r);
  s.addEventListener("input", () => {
    const v = Number(Math.pow(10, Number(s.value)).toPrecision(4));
    n.value = String(v);
    onValue(v, false);
  });
  s.addEventListener("change", () => changed(true));
  n.addEventListener("change", () => {
    const v = Number(n.value);
    if (v > 0) s.value = String(Math.log10(v));
    onValue(n.value === "" ? n.value : v, true);
  });
}

function diagonal(v, size) {
  if (typeof v === "number") return Array(size).fill(v);
  if (Array.isArray(v) && v.every((x) => typeof x === "number")) return v.slice();
  if (Array.isArray(v) && v.length === size && v.every((r, i) => Array.isArray(r) &&
      r.every((x, j) => i === j || x === 0))) return v.map((r, i) => r[i]);
  return null;
}

function weightControls(parent, key, names) {
  const d = diagonal(doc.design[key], names.length);
  if (d === null || d.some((x) => !(x > 0))) {
    textControl(parent, `ctl-${key}`, `${key} (TOML)`, doc.design[key], (v) => { doc.design[key] = v; });
    return;
  }
  names.forEach((name, j) => {
    logSlider(parent, `ctl-${key}-${j}`, `${key} ${name}`, d[j], (v, settled) => {
      const cur = diagonal(doc.design[key], names.length) || d;
      cur[j] = v;
      doc.design[key] = cur.length === 1 ? cur[0] : cur;
      changed(settled);
    });
  });
}

// a TOML value typed as text (a number, a list, a matrix, a word); empty: the key is left out
function textControl(parent, id, label, value, set, title) {
  const r = row(parent, label, title);
  r.classList.add("wide");
  const t = el("input", {type: "text", id, value: value === undefined || value === null ? "" :
    (typeof value === "string" ? value : JSON.stringify(value))}, r);
  t.addEventListener("change", () => {
    const s = t.value.trim();
    let v;
    if (s === "") v = undefined;
    else {
      try { v = JSON.parse(s); } catch (err) { v = s; }   // a word ("auto", "none") stays a string
    }
    set(v);
    changed(true);
  });
}

function setKey(table, key, v) {
  if (v === undefined || v === "") delete table[key]; else table[key] = v;
}

function buildControls() {
  const form = $("controls");
  form.innerHTML = "";
  const d = doc.design;
  const has = (k) => schema.bundle.includes(k);

  const fd = fieldset("design");
  let r = row(fd, "kind", "the controller kind (previewctl.kinds)");
  r.classList.add("wide");
  const ks = el("select", {id: "ctl-kind"}, r);
  for (const k of schema.kinds) el("option", {value: k, textContent: k, selected: k === schema.kind}, ks);
  ks.addEventListener("change", async () => {
    const was = doc.design.kind || "preview";
    doc.design.kind = ks.value;
    delete doc.design.options;
    if (ks.value === "mrac") {
      for (const k of PREVIEW_ONLY) if (k in doc.design) { stash[k] = doc.design[k]; delete doc.design[k]; }
    } else if (was === "mrac") {
      Object.assign(doc.design, stash);
      stash = {};
    }
    await refreshSchema();
    changed(true);
  });

  if (has("Q")) weightControls(fd, "Q", schema.outputs);
  if (has("R")) weightControls(fd, "R", schema.inputs);
  if (has("horizon")) {
    const h = Number(d.horizon || 0);
    r = row(fd, "horizon h", "the preview length in samples");
    const s = el("input", {type: "range", id: "ctl-horizon", min: "0", max: String(Math.max(2 * h, 40)),
                           step: "1", value: String(h)}, r);
    const n = el("input", {type: "number", id: "ctl-horizon-value", min: "0", step: "1", value: String(h)}, r);
    s.addEventListener("input", () => { n.value = s.value; d.horizon = Number(s.value); changed(false); });
    s.addEventListener("change", () => changed(true));
    n.addEventListener("change", () => { s.value = n.value; d.horizon = Number(n.value); changed(true); });
    el("div", {className: "note", textContent: `${fmt(h * schema.dt)} s ahead at dt = ${schema.dt} s`,
               id: "horizon-note"}, fd);
    s.addEventListener("input", () => { $("horizon-note").textContent =
      `${fmt(Number(s.value) * schema.dt)} s ahead at dt = ${schema.dt} s`; });
  }
  if (has("gamma")) {
    const mode = d.gamma === undefined ? "lq" : d.gamma === "minimal" ? "minimal" : "value";
    r = row(fd, "gamma", "H-infinity level: none (LQ), margin x the minimal one, or a value");
    r.classList.add("wide");
    const gs = el("select", {id: "ctl-gamma-mode"}, r);
    for (const [v, t] of [["lq", "LQ (no gamma)"], ["minimal", "margin x minimal"], ["value", "a value"]]) {
      el("option", {value: v, textContent: t, selected: v === mode}, gs);
    }
    if (mode === "minimal") {
      r = row(fd, "margin", ">= 1");
      const s = el("input", {type: "range", id: "ctl-margin", min: "1", max: "3", step: "0.01",
                             value: String(d.margin || 1.1)}, r);
      const n = el("input", {type: "number", id: "ctl-margin-value", value: String(d.margin || 1.1),
                             step: "any"}, r);
      s.addEventListener("input", () => { n.value = s.value; d.margin = Number(s.value); changed(false); });
      s.addEventListener("change", () => changed(true));
      n.addEventListener("change", () => { s.value = n.value; d.margin = Number(n.value); changed(true); });
    } else if (mode === "value") {
      logSlider(fd, "ctl-gamma", "gamma value", Number(d.gamma) > 0 ? Number(d.gamma) : 10,
                (v, settled) => { d.gamma = v; changed(settled); });
    }
    el("div", {className: "note", id: "minimal-gamma"}, fd);
    gs.addEventListener("change", () => {
      delete d.margin;
      if (gs.value === "lq") delete d.gamma;
      else if (gs.value === "minimal") { d.gamma = "minimal"; d.margin = 1.1; }
      else d.gamma = lastMinimal !== null ? Number((1.1 * lastMinimal).toPrecision(4)) : 10;
      buildControls();
      changed(true);
    });
  }
  for (const [key, values] of [["form", ["integral", "plain"]], ["method", ["structured", "augmented"]]]) {
    if (!has(key)) continue;
    r = row(fd, key);
    r.classList.add("wide");
    const sel = el("select", {id: `ctl-${key}`}, r);
    for (const v of values) el("option", {value: v, textContent: v, selected: (d[key] || values[0]) === v}, sel);
    sel.addEventListener("change", () => { setKey(d, key, sel.value); changed(true); });
  }
  if (has("Qx")) textControl(fd, "ctl-Qx", "Qx (TOML)", d.Qx, (v) => setKey(d, "Qx", v),
                             "the state weight: a number, a diagonal or a matrix; empty for none");
  if (has("preview_disturbance") && schema.has_disturbance) {
    r = row(fd, "preview d");
    const c = el("input", {type: "checkbox", id: "ctl-preview_disturbance", checked: !!d.preview_disturbance}, r);
    c.addEventListener("change", () => { setKey(d, "preview_disturbance", c.checked || undefined); changed(true); });
  }

  // the kind's own options, from its schema: a new kind gets its controls with no edit here
  if (schema.options.length) {
    const fo = fieldset(`${schema.kind} options`);
    const opts = () => (d.options = d.options || {});
    optionRows(fo, schema.options, "ctl-opt-", (name) => (d.options ? d.options[name] : undefined),
               (name, v) => setKey(opts(), name, v));
    if (d.options && !Object.keys(d.options).length) delete d.options;
  }

  estimatorControls();
  mismatchControls();
  referenceControls();
}

// controls for a list of options (a kind's [design.options], the [estimator] table): one row each,
// drawn from the option's type; get(name) is the current value, set(name, v) sets it (undefined: unset)
function optionRows(parent, options, prefix, get, set) {
  for (const o of options) {
    const cur = get(o.name);
    const title = `${o.doc} (default ${o.required ? "none: required" : JSON.stringify(o.default)})`;
    const id = prefix + o.name;
    let r;
    if (o.type === "boolean") {
      r = row(parent, o.name, title);
      const c = el("input", {type: "checkbox", id, checked: cur === undefined ? !!o.default : !!cur}, r);
      c.addEventListener("change", () => { set(o.name, c.checked); changed(true); });
    } else if (o.type === "choice") {
      r = row(parent, o.name, title);
      r.classList.add("wide");
      const sel = el("select", {id}, r);
      if (o.default === null) el("option", {value: "", textContent: "none", selected: cur === undefined}, sel);
      for (const v of o.values) {
        el("option", {value: v, textContent: v, selected: (cur === undefined ? o.default : cur) === v}, sel);
      }
      sel.addEventListener("change", () => { set(o.name, sel.value === "" ? undefined : sel.value); changed(true); });
    } else if (o.type === "number" || o.type === "integer") {
      r = row(parent, o.name, title);
      r.classList.add("wide");
      const n = el("input", {type: o.values.length ? "text" : "number", id,
                             step: o.type === "integer" ? "1" : "any",
                             placeholder: o.default === null ? "" : String(o.default),
                             value: cur === undefined ? "" : String(cur)}, r);
      n.addEventListener("change", () => {
        const t = n.value.trim();
        set(o.name, t === "" ? undefined : (isNaN(Number(t)) ? t : Number(t)));
        changed(true);
      });
    } else if (o.type === "array" && typeof cur === "number" && cur > 0) {
      // a positive number (a covariance w I, a variance): a log slider
      logSlider(parent, id, o.name, cur, (v, settled) => { set(o.name, v === "" ? undefined : v); changed(settled); });
    } else {
      textControl(parent, id, o.name, cur, (v) => set(o.name, v), title +
                  (o.required ? "" : "; empty for the default"));
    }
  }
}

// -- the estimator panel: the [estimator] table, from its schema (estimator/table.py) -----------
let estimatorStash = null;     // the table kept while a kind that does not read the state is chosen

function estimatorControls() {
  const est = schema.estimator;
  if (!est.available) {
    if (doc.estimator) { estimatorStash = doc.estimator; delete doc.estimator; }
    return;
  }
  if (estimatorStash && !doc.estimator) { doc.estimator = estimatorStash; estimatorStash = null; }
  const fe = fieldset("estimator (read the outputs through a Kalman filter)");
  const r = row(fe, "output feedback", "the law reads only the measured outputs, through a steady-state " +
                "Kalman filter (docs/estimation.md); off: it reads the state");
  const on = el("input", {type: "checkbox", id: "ctl-est-on", checked: !!doc.estimator}, r);
  on.addEventListener("change", () => {
    if (on.checked) {
      // a start that makes sense for noisy outputs: V the noise's variance, W on the inputs
      const std = doc.noise && typeof doc.noise.std === "number" ? doc.noise.std : 0.01;
      doc.estimator = {V: Number((std * std).toPrecision(4)), W: 1e-5, G: "B"};
      if (!doc.noise) doc.noise = {std, seed: 1};
    } else {
      delete doc.estimator;
    }
    buildControls();
    changed(true);
  });
  if (!doc.estimator && !doc.noise) return;
  // the measurement noise of the run ([noise] std on the measured outputs)
  const noise = doc.noise || {};
  logSlider(fe, "ctl-noise-std", "noise std (y)", typeof noise.std === "number" && noise.std > 0 ? noise.std : 0.01,
            (v, settled) => { doc.noise = Object.assign(doc.noise || {seed: 1}, {std: v}); changed(settled); });
  if (!doc.estimator) return;
  optionRows(fe, est.options, "ctl-est-", (name) => doc.estimator[name],
             (name, v) => setKey(doc.estimator, name, v));
}

// -- the plant-mismatch panel: scale factors on the model's parameters or matrices -----------
function scaled(p, f) {
  if (!p.matrix) return p.nominal * f;
  if (p.name === "A" && !p.continuous) {   // A = I + f (A - I): the sampled dynamics scaled
    return p.nominal.map((rw, i) => rw.map((x, j) => (i === j ? 1 : 0) + f * (x - (i === j ? 1 : 0))));
  }
  const deep = (x) => (Array.isArray(x) ? x.map(deep) : x * f);
  return deep(p.nominal);
}

function mismatchControls() {
  if (!schema.parameters.length) return;
  const fm = fieldset("plant mismatch (x nominal)");
  el("div", {className: "note", textContent: "the simulated plant, [plant] in the TOML; the design " +
    "keeps the model" + (schema.parameters.some((p) => p.name === "A" && !p.continuous) ?
    " (A as I + f (A - I))" : "")}, fm);
  const plant = doc.plant || {};
  for (const p of schema.parameters) {
    let f = ui.factors[p.name];
    if (f === undefined) {
      f = (!p.matrix && p.name in plant && p.nominal !== 0) ? plant[p.name] / p.nominal : 1;
    }
    const r = row(fm, p.name);
    const s = el("input", {type: "range", id: `ctl-plant-${p.name}`, min: "-0.7", max: "0.7", step: "0.005",
                           value: String(Math.log10(f))}, r);
    const v = el("span", {className: "val", textContent: "x" + f.toFixed(3)}, r);
    s.addEventListener("input", () => {
      const f2 = Number(Math.pow(10, Number(s.value)).toFixed(3));
      ui.factors[p.name] = f2;
      v.textContent = "x" + f2.toFixed(3);
      doc.plant = doc.plant || {};
      if (f2 === 1) delete doc.plant[p.name]; else doc.plant[p.name] = scaled(p, f2);
      if (!Object.keys(doc.plant).length) delete doc.plant;
      changed(false);
    });
    s.addEventListener("change", () => changed(true));
  }
}

// -- the reference editor ------------------------------------------------------------------
function referenceControls() {
  const fr = fieldset("reference");
  const ref = doc.reference;
  const sim = doc.simulation = doc.simulation || {};
  let kind = ref.kind;
  if (kind === "setpoints" && ref._square) kind = "square";
  let r = row(fr, "kind");
  r.classList.add("wide");
  const ks = el("select", {id: "ctl-ref-kind"}, r);
  for (const k of ["step", "ramp", "square", "setpoints", "csv"]) {
    if (k === "setpoints" && ref.kind !== "setpoints") continue;
    el("option", {value: k, textContent: k === "square" ? "square wave" : k, selected: k === kind}, ks);
  }
  const num = (label, obj, key, dflt, id) => {
    const rr = row(fr, label);
    rr.classList.add("wide");
    const n = el("input", {type: "number", step: "any", id, value: String(obj[key] === undefined ? dflt : obj[key])},
                 rr);
    n.addEventListener("change", () => {
      setKey(obj, key, n.value === "" ? undefined : Number(n.value));
      if (kind === "square") square();
      changed(true);
    });
  };
  const duration = () => Number(sim.duration || (sim.steps ? ((sim.steps - 1) * schema.dt).toPrecision(12) : 10));
  const square = () => {
    const q = ui.square, T = duration(), times = [], values = [];
    for (let k = 0, t = 0; t <= T; k++, t = k * q.period / 2) {
      times.push(Number(t.toPrecision(12)));
      values.push(k % 2 === 0 ? q.high : q.low);
    }
    doc.reference = {kind: "setpoints", times, values};
  };
  ks.addEventListener("change", async () => {
    const k = ks.value;
    if (k === "step") doc.reference = {kind: "step", value: 1.0, time: 0.0};
    else if (k === "ramp") doc.reference = {kind: "ramp", slope: 0.1, start: 0.0};
    else if (k === "square") { kind = "square"; square(); }
    else if (k === "csv") {
      if (!schema.csv) { $("ctl-ref-file").click(); return; }
      doc.reference = {kind: "csv", path: "reference.csv"};
    }
    referenceRebuild();
    changed(true);
  });
  if (kind === "step") {
    num("value", ref, "value", 1.0, "ctl-ref-value");
    num("time [s]", ref, "time", 0.0, "ctl-ref-time");
  } else if (kind === "ramp") {
    num("slope [/s]", ref, "slope", 0.1, "ctl-ref-slope");
    num("start [s]", ref, "start", 0.0, "ctl-ref-start");
    num("stop [s]", ref, "stop", "", "ctl-ref-stop");
  } else if (kind === "square") {
    num("low", ui.square, "low", 0, "ctl-ref-low");
    num("high", ui.square, "high", 1, "ctl-ref-high");
    num("period [s]", ui.square, "period", 10, "ctl-ref-period");
  } else if (kind === "setpoints") {
    textControl(fr, "ctl-ref-times", "times", ref.times, (v) => { ref.times = v; });
    textControl(fr, "ctl-ref-values", "values", ref.values, (v) => { ref.values = v; });
  } else if (kind === "csv") {
    r = row(fr, "interpolation");
    r.classList.add("wide");
    const sel = el("select", {id: "ctl-ref-interp"}, r);
    for (const v of ["hold", "linear"]) el("option", {value: v, textContent: v,
      selected: (ref.interpolation || "hold") === v}, sel);
    sel.addEventListener("change", () => { ref.interpolation = sel.value; changed(true); });
  }
  r = row(fr, "CSV file", "time in s, then one column per output");
  r.classList.add("wide");
  const file = el("input", {type: "file", id: "ctl-ref-file", accept: ".csv,text/csv"}, r);
  file.addEventListener("change", () => {
    const f = file.files[0];
    if (!f) return;
    const reader = new FileReader();
    reader.onload = async () => {
      const out = await api("csv", {text: reader.result});
      if (out.error) { showError(out.error); return; }
      schema.csv = true;
      doc.reference = {kind: "csv", path: out.path};
      referenceRebuild();
      changed(true);
    };
    reader.readAsText(f);
  });
  if (doc.reference.kind !== "csv" || sim.duration !== undefined) {
    num("duration [s]", sim, "duration", duration(), "ctl-duration");
    if (sim.steps !== undefined && sim.duration === undefined) {
      // one of the two: a duration typed here replaces steps
      $("ctl-duration").addEventListener("change", () => { delete sim.steps; }, {capture: true});
    }
  }
}

function referenceRebuild() { buildControls(); }

// -- drawing -----------------------------------------------------------------------------------
function plotXY(id, title, xlabel, ylabel, xs, series, opts) {
  // series: [{label, data, color, dash}]; one uPlot per figure, kept while its series stay the same
  const key = title + "|" + series.map((s) => s.label + (s.dash ? "-" : "")).join("|") + "|" + xs.length;
  const box = $(id);
  const data = [xs, ...series.map((s) => s.data)];
  const width = opts && opts.width ? opts.width : Math.max(300, box.clientWidth || 480);
  if (plots[id] && plots[id].key === key && plots[id].width === width) {
    plots[id].u.setData(data);
    return plots[id].u;
  }
  if (plots[id]) plots[id].u.destroy();
  const u = new uPlot(Object.assign({
    title, width, height: 230,
    scales: {x: {time: false}},
    axes: [{label: xlabel}, {label: ylabel, size: 60}],
    legend: {live: false},
    series: [{label: xlabel}, ...series.map((s) => ({label: s.label, stroke: s.color, width: 1.5,
                                                     dash: s.dash ? [6, 4] : undefined,
                                                     points: {show: false}}))],
  }, opts || {}), data, box);
  plots[id] = {u, key, width};
  return u;
}

function timeSeries(res, which, label) {
  const names = which === "u" ? res.inputs : res.outputs;
  return names.map((n, j) => {
    let data = decode(res[which === "e" ? "y" : which][j]);
    if (which === "e") { const r = decode(res.r[j]); data = data.map((v, k) => v - r[k]); }
    return {name: n, label: label ? label(n) : n, data};
  });
}

function withPinned(id, title, ylabel, cur, pin, extra) {
  // the current run's curves, the pinned run's dashed (joined on their time axes when they differ)
  const t = decode(result.t);
  let series = cur.map((s, i) => ({label: s.label, data: s.data, color: COLORS[i % COLORS.length]}));
  series = series.concat(extra || []);
  let xs = t;
  if (pin) {
    const tp = decode(pin.res.t);
    const ps = pin.curves.map((s, i) => ({label: `${s.label} (pinned)`, data: s.data,
                                          color: COLORS[i % COLORS.length] + "99", dash: true}));
    if (tp.length === t.length && tp.every((v, k) => v === t[k])) {
      series = series.concat(ps);
    } else {
      const joined = uPlot.join([[t, ...series.map((s) => s.data)], [tp, ...ps.map((s) => s.data)]]);
      xs = joined[0];
      series = series.concat(ps).map((s, i) => Object.assign({}, s, {data: joined[i + 1]}));
    }
  }
  plotXY(id, title, "t [s]", ylabel, xs, series);
}

function unitOf(name) { return schema.units[name] ? ` [${schema.units[name]}]` : ""; }

function drawAll() {
  const res = result;
  const pin = pinned ? pinned.result : null;
  $("describe").textContent = res.describe + (res.provisional ? " (provisional gamma)" : "");
  $("summary").textContent = res.summary.join("\n");
  const ylabel = res.outputs.length === 1 ? res.labels.outputs[0] : "outputs";
  const y = timeSeries(res, "y");
  const refs = timeSeries(res, "r").map((s) => ({label: `r ${s.name}`, data: s.data, color: "#888"}));
  withPinned("plot-response", "response y and reference r", ylabel, y,
             pin && {res: pin, curves: timeSeries(pin, "y")}, refs);
  withPinned("plot-error", "tracking error e = y - r", res.outputs.length === 1 ? `e${unitOf(res.outputs[0])}` :
             "errors", timeSeries(res, "e", (n) => `e ${n}`),
             pin && {res: pin, curves: timeSeries(pin, "e", (n) => `e ${n}`)});
  withPinned("plot-input", "control input u", res.inputs.length === 1 ? res.labels.inputs[0] : "inputs",
             timeSeries(res, "u"), pin && {res: pin, curves: timeSeries(pin, "u")});
  drawGains(res, pin);
  drawPoles(res, pin);
  drawStability();
}

function drawGains(res, pin) {
  const box = $("plot-gains");
  if (!res.gains) { box.textContent = "no preview gains (this kind has no preview law)"; delete plots["plot-gains"]; return; }
  if (!plots["plot-gains"]) box.textContent = "";
  const n = Math.max(res.gains.lag, pin && pin.gains ? pin.gains.lag : 0);
  const xs = Float64Array.from({length: n}, (_, i) => i * res.dt);
  const pad = (a) => { const out = new Float64Array(n).fill(NaN); out.set(a.subarray(0, n)); return out; };
  const series = [];
  Object.entries(res.gains.initial).forEach(([name, a], i) => {
    series.push({label: name, data: pad(decode(a)), color: COLORS[i % COLORS.length]});
  });
  if (res.gains.final) {
    Object.entries(res.gains.final).forEach(([name, a], i) => {
      series.push({label: `${name} (end of run)`, data: pad(decode(a)), color: COLORS[(i + 4) % COLORS.length]});
    });
  }
  if (pin && pin.gains) {
    Object.entries(pin.gains.initial).forEach(([name, a], i) => {
      series.push({label: `${name} (pinned)`, data: pad(decode(a)), color: COLORS[i % COLORS.length] + "99",
                   dash: true});
    });
  }
  plotXY("plot-gains", "preview gains Kd(i) (u <- r(k+i))", "time ahead i dt [s]", "gain", xs, series);
}

function drawPoles(res, pin) {
  const box = $("plot-poles");
  if (!res.poles) { box.textContent = "no closed-loop poles (no fixed preview law)"; delete plots["plot-poles"]; return; }
  if (!plots["plot-poles"]) box.textContent = "";
  const sets = poleSets = [{z: res.poles, color: COLORS[0], mark: "x", label: "design model"}];
  if (res.plant_poles) sets.push({z: res.plant_poles, color: COLORS[1], mark: "o", label: "simulated plant"});
  if (pin && pin.poles) sets.push({z: pin.poles, color: "#888", mark: "+", label: "pinned"});
  const R = poleR = Math.max(1.1, ...sets.flatMap((s) => s.z.map(([a, b]) => 1.05 * Math.hypot(a, b))));
  const draw = (u) => {
    const ctx = u.ctx, px = (x) => u.valToPos(x, "x", true), py = (y) => u.valToPos(y, "y", true);
    ctx.save();
    ctx.strokeStyle = "#999";
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (let k = 0; k <= 200; k++) {
      const a = 2 * Math.PI * k / 200;
      k ? ctx.lineTo(px(Math.cos(a)), py(Math.sin(a))) : ctx.moveTo(px(1), py(0));
    }
    ctx.stroke();
    const s = 4 * devicePixelRatio;
    for (const set of poleSets) {
      ctx.strokeStyle = set.color;
      ctx.lineWidth = 1.5;
      for (const [a, b] of set.z) {
        const x = px(a), y = py(b);
        ctx.beginPath();
        if (set.mark === "x") { ctx.moveTo(x - s, y - s); ctx.lineTo(x + s, y + s); ctx.moveTo(x - s, y + s); ctx.lineTo(x + s, y - s); }
        else if (set.mark === "+") { ctx.moveTo(x - s, y); ctx.lineTo(x + s, y); ctx.moveTo(x, y - s); ctx.lineTo(x, y + s); }
        else ctx.arc(x, y, s, 0, 2 * Math.PI);
        ctx.stroke();
      }
    }
    ctx.restore();
  };
  const u = plotXY("plot-poles", "closed-loop poles: " +
                   sets.map((s) => `${s.mark} ${s.label}`).join(", ") + (res.plant_poles_note ? ` (${res.plant_poles_note})` : ""),
                   "Re z", "Im z",
                   Float64Array.from([-R, R]), [{label: "unit circle", data: Float64Array.from([NaN, NaN]), color: "#999"}],
                   {scales: {x: {time: false, range: (v) => {   // as wide as the box: the unit circle round
                      const a = v.bbox && v.bbox.height ? v.bbox.width / v.bbox.height : 1;
                      return [-poleR * a, poleR * a];
                    }}, y: {range: () => [-poleR, poleR]}},
                    hooks: {draw: [draw]}, legend: {show: false}, height: 360});
  u.setData([Float64Array.from([-R, R]), Float64Array.from([NaN, NaN])]);
  u.redraw(true, true);   // the x range follows the box's aspect, known once laid out
}

function stabilityText(res, an) {
  const lines = [];
  if (res.design_radius !== null && res.design_radius !== undefined) {
    lines.push(`spectral radius of the designed loop = ${res.design_radius.toPrecision(6)}`);
  }
  if (res.radius !== null) lines.push(`spectral radius of the simulated loop = ${res.radius.toPrecision(6)}` +
                                      (res.radius < 1 ? " (stable)" : " (unstable)"));
  if (an && an.margins) {
    const m = an.margins, db = (g) => (g === null ? "inf" : (20 * Math.log10(g)).toFixed(2) + " dB");
    lines.push(`margins at the plant input (python-control margin): gain ${m.gain_margin === null ? "inf" :
      m.gain_margin.toPrecision(4)} (${db(m.gain_margin)}), phase ${m.phase_margin_deg === null ? "inf" :
      m.phase_margin_deg.toFixed(2) + " deg"}`);
  } else if (an && !an.margins) {
    lines.push("margins: defined for one input and a fixed preview law on a linear plant");
  }
  return lines.join("\n");
}

function drawStability() {
  if (!result) return;
  $("stability").textContent = stabilityText(result, analysis);
  if (pinned) $("pinned-stability").textContent = stabilityText(pinned.result, pinned.analysis);
}

// -- pin, export ---------------------------------------------------------------------------
function setPinned(p) {
  pinned = p;
  $("pinned-col").hidden = !p;
  $("unpin").disabled = !p;
  if (p) {
    $("pinned-describe").textContent = p.result.describe;
    $("pinned-summary").textContent = p.result.summary.join("\n");
  }
  for (const id of Object.keys(plots)) { plots[id].u.destroy(); delete plots[id]; }
  for (const id of ["plot-response", "plot-error", "plot-input", "plot-gains", "plot-poles"]) $(id).textContent = "";
  if (result) drawAll();
}

async function doExport() {
  const out = await api("export", {document: doc, name: "tuned"});
  if (out.error) { showError(out.error); return; }
  $("export-box").hidden = false;
  $("export-toml").value = out.toml;
  $("export-python").value = out.python;
  const link = (id, text, type) => { $(id).href = URL.createObjectURL(new Blob([text], {type})); };
  link("download-toml", out.toml, "application/toml");
  link("download-py", out.python, "text/x-python");
  $("download-csv").hidden = !out.csv;
  if (out.csv) link("download-csv", out.csv, "text/csv");
  $("export-box").scrollIntoView();
}

async function refreshSchema() {
  const s = await api("schema", {document: doc});
  if (s.error) { showError(s.error); return; }
  schema = s;
  buildControls();
}

async function init() {
  const r = await fetch("/api/document", {headers: {"X-Tune-Token": TOKEN}});
  const got = await r.json();
  if (got.error) { showError(got.error); setStatus("error", true); return; }
  doc = got.document;
  $("source").textContent = got.source ? got.source : "a document given in Python";
  $("pin").addEventListener("click", () => { if (result) setPinned({result, analysis, doc: clone(doc)}); });
  $("unpin").addEventListener("click", () => setPinned(null));
  $("export").addEventListener("click", doExport);
  await refreshSchema();
  changed(true);
}

init();
