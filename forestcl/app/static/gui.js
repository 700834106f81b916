// forestcl's window: builds the panel from /api/settings, posts jobs, follows their events.
// Plain script, no build step and nothing from the network: it is served from package data.
"use strict";

const $ = (id) => document.getElementById(id);
const picture = $("picture");
const controls = {};      // setting name -> {row, get(), set(value), hint(value)}
let panel = null;         // what /api/settings described
let current = 0;          // the newest job's id: events of older ones are ignored
let source = null;        // the newest job's event stream
let view = null;          // camera and look-at of the picture shown, for orbiting
let liveTimer = null;
let pictureLoaded = Promise.resolve();

function el(tag, attrs = {}, text) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== undefined) node.textContent = text;
  return node;
}

function setState(state, message) {
  document.body.dataset.state = state;
  if (message !== undefined) $("message").textContent = message;
}

// ---- the panel -------------------------------------------------------------------------

// "(40)" at the end of a flag's help is its default when the recipe leaves it None; a longer
// rule ("-40,-40,40,40 up to 20 trees; ...") stays in the label's tooltip.
function helpDefault(help) {
  const found = ((help || "").match(/\(([^()]*)\)$/) || [])[1];
  return found && found.length > 18 ? "auto" : found;
}

// A number box, with a slider before it where there is a range [lo, hi, step], the two kept
// in step; `label` names the box for assistive technology where no <label> does.
function numberBox(box, id, range, label) {
  const number = el("input", {type: "number", step: "any", id, name: id, ...(label ? {"aria-label": label} : {})});
  let slider = null;
  if (range) {
    const [lo, hi, step] = range;
    slider = el("input", {type: "range", min: lo, max: hi, step, id: id + "-slider",
                          "aria-label": (label || id) + " slider"});
    slider.addEventListener("input", () => {
      number.value = slider.value;
      number.dispatchEvent(new Event("input", {bubbles: true}));
    });
    number.addEventListener("input", () => { if (number.value !== "") slider.value = number.value; });
    box.append(slider);
  }
  box.append(number);
  const set = (v) => { number.value = v ?? ""; if (slider && v != null && v !== "") slider.value = v; };
  return {number, slider, set};
}

function numberControl(s, box) {
  const {number, slider, set} = numberBox(box, s.name, s.slider);
  return {
    get: () => number.value.trim(),
    set,
    hint: (v) => {
      number.placeholder = v ?? "";
      if (slider && number.value === "" && v != null && !isNaN(v)) slider.value = v;
    },
  };
}

function colourControl(s, box) {
  const picker = el("input", {type: "color", id: s.name, name: s.name, class: "unset"});
  const clear = el("button", {type: "button", class: "small", title: "back to the preset's colour"}, "×");
  let given = false;
  const mark = (on) => { given = on; picker.classList.toggle("unset", !on); };
  picker.addEventListener("input", () => mark(true));
  clear.addEventListener("click", () => {
    mark(false);
    refreshHints();
    picker.dispatchEvent(new Event("change", {bubbles: true}));
  });
  box.append(picker, clear);
  return {
    get: () => (given ? picker.value : ""),
    set: (v) => { mark(Boolean(v)); if (v) picker.value = v; },
    hint: (v) => { if (!given) picker.value = v || "#000000"; },
  };
}

function choiceControl(s, box) {
  const select = el("select", {id: s.name, name: s.name});
  if (s.default == null) select.append(el("option", {value: ""}, helpDefault(s.help) || "default"));
  for (const choice of s.choices) select.append(el("option", {value: choice}, choice));
  box.append(select);
  return {
    get: () => select.value,
    set: (v) => { select.value = v ?? (s.default ?? ""); },
    hint: () => {},
  };
}

function presetControl(s, box) {
  // A dropdown of the presets, or a species mix typed in.
  const select = el("select", {id: s.name, name: s.name});
  for (const [name, p] of Object.entries(panel.presets)) {
    select.append(el("option", {value: name, title: p.summary}, name));
  }
  select.append(el("option", {value: "mix"}, "species mix…"));
  const mix = el("input", {type: "text", id: "preset-mix", placeholder: "northern:0.6,birch:0.4",
                           "aria-label": "species mix", hidden: ""});
  select.addEventListener("change", () => { mix.hidden = select.value !== "mix"; refreshHints(); });
  mix.addEventListener("input", refreshHints);
  box.append(select, mix);
  return {
    get: () => (select.value === "mix" ? mix.value.trim() : select.value),
    set: (v) => {
      const known = v in panel.presets;
      select.value = known ? v : "mix";
      mix.value = known ? "" : v;
      mix.hidden = known;
    },
    hint: () => {},
  };
}

function windControl(s, box) {
  // SPEED[,DIRECTION]: a speed and a compass direction, each a slider with its number box.
  const part = (id, range, label) => {
    const line = el("span", {class: "part"});
    box.append(line);
    const made = numberBox(line, id, range, label);
    line.append(el("span", {class: "unit"}, label));
    return made;
  };
  box.classList.add("parts");
  const speed = part(s.name, s.slider, "m/s");
  const direction = part(s.name + "-direction", [0, 360, 5], "from °");
  return {
    get: () => {
      const v = speed.number.value.trim(), d = direction.number.value.trim();
      return v === "" ? "" : (d === "" ? v : `${v},${d}`);
    },
    set: (v) => {
      const [a, b] = (v ?? "").toString().split(",");
      speed.set(a);
      direction.set(b);
    },
    hint: () => {
      speed.number.placeholder = "still";
      direction.number.placeholder = "270";
      if (direction.number.value === "") direction.slider.value = 270;
      if (speed.number.value === "") speed.slider.value = 0;
    },
  };
}

function textControl(s, box) {
  // Lists (point lights) are written one after another, separated by ";".
  const input = el("input", {type: "text", id: s.name, name: s.name,
                             placeholder: s.repeats ? "x,y,z[:intensity]; ..." : (helpDefault(s.help) || "auto")});
  box.append(input);
  return {
    get: () => (s.repeats ? input.value.split(";").map((t) => t.trim()).filter(Boolean) : input.value.trim()),
    set: (v) => { input.value = Array.isArray(v) ? v.join("; ") : (v ?? ""); },
    hint: () => {},
  };
}

function row(s) {
  const r = el("div", {class: "row", id: "row-" + s.name});
  const allowed = s.range ? ` — allowed ${s.range[2] ? "(" : "["}${s.range[0]}, ${s.range[1]}${s.range[3] ? ")" : "]"}` : "";
  r.append(el("label", {for: s.name, title: `${s.flag}: ${s.help || ""}${allowed}`}, s.name.replace(/_/g, " ")));
  const box = el("div", {class: "control"});
  r.append(box);
  const make = s.name === "preset" ? presetControl
    : s.kind === "choice" ? choiceControl
    : s.kind === "colour" ? colourControl
    : s.kind === "wind" ? windControl
    : (s.kind === "int" || s.kind === "real") ? numberControl : textControl;
  const control = make(s, box);
  if (s.name === "seed") {
    const dice = el("button", {type: "button", id: "random-seed", class: "small", title: "a random seed"}, "random");
    dice.addEventListener("click", () => {
      control.set(String(Math.floor(Math.random() * 2 ** 31)));
      dice.dispatchEvent(new Event("input", {bubbles: true}));
    });
    box.append(dice);
  }
  if (s.name === "time") {
    const play = el("button", {type: "button", id: "play", class: "small",
                               title: "draw drafts one after another, the clock running"}, "play");
    play.addEventListener("click", () => (playing ? stopPlaying() : startPlaying()));
    box.append(play);
  }
  control.row = r;
  control.spec = s;
  control.error = el("div", {class: "error", id: "error-" + s.name});
  r.append(control.error);
  controls[s.name] = control;
  return r;
}

function build() {
  const form = $("settings");
  panel.sections.forEach((section, k) => {
    const details = el("details", {id: "section-" + section.title.toLowerCase().replace(/\W+/g, "-")});
    details.open = k < 2;
    details.append(el("summary", {}, section.title));
    const body = el("div");
    for (const s of section.settings) body.append(row(s));
    details.append(body);
    form.append(details);
  });
  form.addEventListener("input", changed);
  form.addEventListener("change", changed);
  form.addEventListener("keydown", (e) => { if (e.key === "Enter") { e.preventDefault(); run("generate"); } });
  defaults();
}

function defaults() {
  for (const c of Object.values(controls)) c.set(c.spec.default);
  refreshHints();
}

// Settings left to the preset show the preset's value (the first species' for a mix).
function refreshHints() {
  const preset = controls.preset.get().split(",")[0].split(":")[0];
  const values = panel.presets[preset] || panel.presets.ordinary;
  for (const [name, c] of Object.entries(controls)) {
    c.hint(name in values ? values[name] : name === "ground_color" ? panel.ground_color : helpDefault(c.spec.help));
  }
}

function settings() {
  const out = {};
  for (const [name, c] of Object.entries(controls)) {
    const v = c.get();
    if (v !== "" && !(Array.isArray(v) && v.length === 0)) out[name] = v;
  }
  return out;
}

function apply(values) {
  defaults();
  for (const [name, v] of Object.entries(values)) if (controls[name]) controls[name].set(v);
  refreshHints();
}

function clearErrors() {
  for (const c of Object.values(controls)) { c.row.classList.remove("bad"); c.error.textContent = ""; }
}

function showError(body) {
  stopPlaying();
  const c = body.field && controls[body.field];
  if (c) {
    c.row.classList.add("bad");
    c.error.textContent = body.error || body.message;
    c.row.closest("details").open = true;
    c.row.scrollIntoView({block: "nearest"});
  }
  setState("error", body.error || body.message);
}

function changed() {
  if (!$("live").checked) return;
  clearTimeout(liveTimer);
  liveTimer = setTimeout(() => run("draw", true), 250);
}

// ---- jobs ------------------------------------------------------------------------------

let started = 0;          // when the newest request was made, for the time it took

async function run(action, preview = false) {
  clearErrors();
  started = performance.now();
  setState("working", action === "grow" ? "growing…" : "working…");
  let response, body;
  try {
    response = await fetch("/api/jobs", {method: "POST", headers: {"Content-Type": "application/json"},
                                         body: JSON.stringify({action, preview, settings: settings()})});
    body = await response.json();
  } catch (e) {
    setState("error", "the server does not answer: is forestcl gui still running?");
    return;
  }
  if (!response.ok) { showError(body); return; }
  if (body.job < current) return;
  follow(body.job, body.events);
}

function follow(job, url) {
  if (source) source.close();
  current = job;
  source = new EventSource(url);
  const mine = (handler) => (event) => {
    const data = JSON.parse(event.data);
    if (data.job === current) handler(data);
  };
  const finish = () => { source.close(); source = null; };
  source.addEventListener("progress", mine((d) => {
    $("progress").value = d.total ? d.done / d.total : 0;
    $("stage-name").textContent = `${d.stage} ${d.done}/${d.total}`;
  }));
  const show = (d) => {
    view = {camera: d.camera, look_at: d.look_at};
    pictureLoaded = new Promise((resolve) => { picture.onload = picture.onerror = resolve; });
    picture.src = d.url;
    picture.dataset.kind = d.kind;
  };
  source.addEventListener("draft", mine((d) => show({...d, kind: "draft"})));
  source.addEventListener("final", mine((d) => show({...d, kind: "final"})));
  source.addEventListener("done", mine(async () => {
    finish();
    await pictureLoaded;
    $("progress").value = 1;
    $("stage-name").textContent = "done";
    document.querySelectorAll("footer a.button").forEach((a) => a.classList.remove("disabled"));
    const seconds = ((performance.now() - started) / 1000).toFixed(2);
    if (current === job) setState("done", `${picture.dataset.kind} ${picture.naturalWidth}×${picture.naturalHeight} in ${seconds} s`);
    if (current === job) nextMoment();
  }));
  source.addEventListener("error", (event) => {
    if (event.data) { mine((d) => { finish(); showError(d); })(event); return; }
    // No data: the connection itself failed.
    if (source && job === current) { finish(); setState("error", "lost the server"); }
  });
  // Only another window's request can supersede this page's newest one.
  source.addEventListener("superseded", mine(() => { finish(); setState("idle", "superseded by another window's request"); }));
}

// ---- play: the wind's clock runs; each draft is drawn at the moment it is asked for ------

let playing = null;       // {from: the time field's seconds, at: when play began}

function startPlaying() {
  if (!controls.wind.get()) {
    showError({field: "wind", error: "give the wind a speed to play it"});
    return;
  }
  playing = {from: parseFloat(controls.time.get()) || 0, at: performance.now()};
  $("play").textContent = "pause";
  nextMoment();
}

function stopPlaying() {
  playing = null;
  $("play").textContent = "play";
}

function nextMoment() {
  if (!playing) return;
  const seconds = playing.from + (performance.now() - playing.at) / 1000;
  controls.time.set(seconds.toFixed(3));
  run("draw", true);
}

// ---- orbit: drag around the look-at point, scroll to move closer ------------------------

let drag = null;
let lastDraft = 0;

function orbit(dx, dy, zoom) {
  const [cx, cy, cz] = drag.camera, [lx, ly, lz] = drag.look_at;
  const [ox, oy, oz] = [cx - lx, cy - ly, cz - lz];
  const r = Math.hypot(ox, oy, oz) * zoom;
  const azimuth = Math.atan2(ox, oz) - dx * 0.008;
  const limit = Math.PI / 2 - 0.01;
  const elevation = Math.max(-limit, Math.min(limit, Math.asin(oy / Math.hypot(ox, oy, oz)) + dy * 0.006));
  const eye = [lx + r * Math.cos(elevation) * Math.sin(azimuth), ly + r * Math.sin(elevation),
               lz + r * Math.cos(elevation) * Math.cos(azimuth)];
  controls.camera.set(eye.map((v) => v.toFixed(3)).join(","));
  controls.look_at.set(drag.look_at.map((v) => v.toFixed(3)).join(","));
}

function draftSoon() {
  const now = performance.now();
  if (now - lastDraft > 120) { lastDraft = now; run("draw", true); }
}

picture.addEventListener("pointerdown", (e) => {
  if (!view) return;
  drag = {x: e.clientX, y: e.clientY, camera: view.camera, look_at: view.look_at, moved: false};
  picture.setPointerCapture(e.pointerId);
  picture.classList.add("dragging");
});
picture.addEventListener("pointermove", (e) => {
  if (!drag) return;
  drag.moved = true;
  orbit(e.clientX - drag.x, e.clientY - drag.y, 1);
  draftSoon();
});
picture.addEventListener("pointerup", () => {
  if (!drag) return;
  const moved = drag.moved;
  drag = null;
  picture.classList.remove("dragging");
  if (moved) run("draw");
});
let wheelTimer = null;
picture.addEventListener("wheel", (e) => {
  if (!view) return;
  e.preventDefault();
  drag = {x: 0, y: 0, camera: view.camera, look_at: view.look_at};
  orbit(0, 0, Math.exp(e.deltaY * 0.001));
  drag = null;
  draftSoon();
  clearTimeout(wheelTimer);
  wheelTimer = setTimeout(() => run("draw"), 400);
}, {passive: false});

// ---- buttons ---------------------------------------------------------------------------

$("generate").addEventListener("click", () => run("generate"));
$("grow").addEventListener("click", () => run("grow"));
$("defaults").addEventListener("click", () => { defaults(); clearErrors(); changed(); });
$("export-command").addEventListener("click", async () => {
  const response = await fetch("/api/export/command.txt");
  const box = $("command");
  box.value = response.ok ? await response.text() : (await response.json()).error;
  box.hidden = false;
  box.select();
});
$("load").addEventListener("change", async (e) => {
  const file = e.target.files[0];
  e.target.value = "";
  if (!file) return;
  const response = await fetch("/api/load", {method: "POST", body: await file.text()});
  const body = await response.json();
  if (!response.ok) { clearErrors(); showError(body); return; }
  apply(body.settings);
  clearErrors();
  setState("idle", `loaded ${file.name}: Generate to draw it`);
});
document.querySelectorAll("footer a.button").forEach((a) => a.classList.add("disabled"));

fetch("/api/settings").then((r) => r.json()).then((p) => { panel = p; build(); });
