// The ad web page: one WebSocket carries every view, pushed by the server; the page only draws them
// and sends the user's actions. No polling: the server pushes, the page reconnects if the socket drops.
"use strict";

const $ = (id) => document.getElementById(id);
const el = (tag, attrs = {}, text = "") => {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== "") node.textContent = text;
  return node;
};

// Seen by the tests: the states each skill went through, when a skill was first shown dead.
window.adStates = {};
window.adDeadAt = {};
window.adSocket = null;
window.adFramesReceived = 0;

let skills = [];
let schemas = {};
let requestId = 0;
let frames = [];
let lastImageUrl = null;
const logLines = [];

function showError(text) {
  const box = $("errors");
  box.textContent = text;
  box.dataset.count = String(Number(box.dataset.count || 0) + 1);
}

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.binaryType = "arraybuffer";
  window.adSocket = ws;
  ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "conn up"; };
  ws.onclose = () => {
    $("conn").textContent = "disconnected"; $("conn").className = "conn down";
    setTimeout(connect, 1000);
  };
  ws.onmessage = (msg) => {
    if (msg.data instanceof ArrayBuffer) { onCamera(msg.data); return; }
    const data = JSON.parse(msg.data);
    const handler = HANDLERS[data.type];
    if (handler) handler(data);
  };
}

const HANDLERS = {
  hello: (d) => { $("robot").textContent = `robot ${d.robot}`; },
  skills: onSkills,
  actuators: onActuators,
  robot: onRobot,
  learning: onLearning,
  log: onLog,
  result: onResult,
  error: (d) => showError(`the server refused a message: ${d.error}`),
};

// ------------------------------------------------------------------ skills and the tree
function onSkills(view) {
  skills = view.skills;
  const body = $("skills").querySelector("tbody");
  body.replaceChildren();
  for (const s of skills) {
    const shown = s.liveness === "alive" ? (s.state || "?") : s.liveness;
    const seen = (window.adStates[s.name] = window.adStates[s.name] || []);
    if (seen[seen.length - 1] !== shown) seen.push(shown);
    if (s.liveness === "dead" && !(s.name in window.adDeadAt)) window.adDeadAt[s.name] = Date.now();
    if (s.liveness !== "dead") delete window.adDeadAt[s.name];
    const row = el("tr", { "data-skill": s.name, "data-state": shown, "data-liveness": s.liveness, class: s.liveness });
    row.append(el("td", {}, s.step ? `${s.name} (step ${s.step})` : s.name), el("td", {}, s.level || ""),
      el("td", {}, s.kind || ""));
    const state = el("td");
    state.append(el("span", { class: `state state-${shown}` }, shown));
    row.append(state, el("td", {}, s.activated_by || ""));
    row.append(el("td", { class: "params" }, s.params ? JSON.stringify(s.params) : ""));
    row.append(el("td", { class: "data" }, (s.data || []).map((d) => `${d.name} ${d.rate}`).join(", ")));
    const r = s.report;
    row.append(el("td", {}, r ? `${r.state}${r.final ? " (final)" : ""}${r.detail ? ": " + r.detail : ""}` : ""));
    body.append(row);
  }
  const picker = $("action-skill");
  const known = new Set([...picker.options].map((o) => o.value));
  for (const s of skills) if (!known.has(s.name)) picker.append(el("option", { value: s.name }, s.name));
  if (picker.value && !schemas[picker.value]) requestSchema(picker.value);
  const filter = $("log-skill");
  const sources = new Set([...filter.options].map((o) => o.value));
  for (const s of skills) if (!sources.has(s.name)) filter.append(el("option", { value: s.name }, s.name));
  drawTree(view.edges);
}

function drawTree(edges) {
  const svg = $("tree");
  svg.replaceChildren();
  const names = skills.map((s) => s.name);
  const parents = {};
  for (const e of edges) (parents[e.to] = parents[e.to] || new Set()).add(e.from);
  const depth = {};
  const depthOf = (n, seen = new Set()) => {
    if (n in depth) return depth[n];
    if (seen.has(n)) return 0;
    seen.add(n);
    const ps = [...(parents[n] || [])];
    return (depth[n] = ps.length ? 1 + Math.max(...ps.map((p) => depthOf(p, seen))) : 0);
  };
  const all = [...new Set([...names, ...edges.flatMap((e) => [e.from, e.to])])];
  const rows = {};
  for (const n of all) (rows[depthOf(n)] = rows[depthOf(n)] || []).push(n);
  const pos = {};
  const w = Number(svg.getAttribute("width"));
  const levels = Object.keys(rows).length;
  svg.setAttribute("height", String(Math.max(120, 60 * levels + 20)));
  for (const [d, ns] of Object.entries(rows)) {
    ns.forEach((n, i) => { pos[n] = [((i + 0.5) * w) / ns.length, 30 + 60 * Number(d)]; });
  }
  const ns = "http://www.w3.org/2000/svg";
  const make = (tag, attrs, text) => {
    const node = document.createElementNS(ns, tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
    if (text) node.textContent = text;
    svg.append(node);
  };
  for (const e of edges) {
    const [a, b] = [pos[e.from], pos[e.to]];
    if (a && b) make("line", { x1: a[0], y1: a[1] + 10, x2: b[0], y2: b[1] - 10, stroke: "#555", "marker-end": "" });
  }
  const colour = { active: "#1f7ae0", succeeded: "#2e9b4f", failed: "#d2372c", idle: "#8a96a3", dead: "#000" };
  for (const n of all) {
    const s = skills.find((k) => k.name === n);
    const state = s ? (s.liveness === "dead" ? "dead" : s.state) : "idle";
    const [x, y] = pos[n];
    make("rect", { x: x - 55, y: y - 11, width: 110, height: 22, rx: 6, fill: colour[state] || "#888",
      "data-node": n });
    make("text", { x, y: y + 4, "text-anchor": "middle", fill: "#fff", "font-size": 11 }, s && s.step ? `${n}: ${s.step}` : n);
  }
}

// ------------------------------------------------------------------ actuators and fusion
function onActuators(view) {
  const box = $("actuators");
  box.replaceChildren();
  for (const [name, a] of Object.entries(view.actuators)) {
    const div = el("div", { class: "actuator", "data-actuator": name });
    div.append(el("b", {}, name));
    div.append(el("div", {}, `owner ${a.owner || "none"} · reflex ${a.reflex || "none"} · watchdog ${
      a.stopped_by_watchdog ? "STOPPED" : "ok"} · saturated ${a.saturated ? "yes" : "no"} · last command ${
      a.last_command_age == null ? "-" : a.last_command_age.toFixed(2) + " s"} ago`));
    if (a.last_command) div.append(el("div", {}, `command ${JSON.stringify(a.last_command)}`));
    if (a.fusion) {
      const f = a.fusion;
      div.append(el("div", {}, `fusion by ${f.skill}: ${f.method}${f.winner ? ", winner " + f.winner : ""} -> ${
        f.result.map((c) => `${c.channel}=${c.value.toFixed(3)}`).join(" ")}`));
      for (const i of f.inputs) {
        const weight = i.priority != null ? `priority ${i.priority}` : i.weights.map((w) => `w=${w.weight}`).join(" ");
        div.append(el("div", { class: `use-${i.use}` }, `  ${i.child}: ${i.use} ${weight}${
          i.age != null ? ` age ${i.age.toFixed(2)} s` : ""}`));
      }
    }
    box.append(div);
  }
}

// ------------------------------------------------------------------ camera
// A frame is decoded off-screen and swapped in whole, so the panel never shows a
// half-loaded image; while one decodes only the newest arrival waits, older ones are
// dropped (a viewer wants the latest frame, not a backlog).
let decoding = false;
let waiting = null;

function onCamera(buffer) {
  const bytes = new Uint8Array(buffer);
  const magic = String.fromCharCode(...bytes.slice(0, 4));
  if (magic !== "ADJ1") return;
  window.adFramesReceived += 1;
  const length = new DataView(buffer).getUint32(4);
  const header = JSON.parse(new TextDecoder().decode(bytes.slice(8, 8 + length)));
  const blob = new Blob([bytes.slice(8 + length)], { type: "image/jpeg" });
  if (decoding) { waiting = { blob, header }; return; }
  showFrame(blob, header);
}

async function showFrame(blob, header) {
  decoding = true;
  const url = URL.createObjectURL(blob);
  const next = new Image();
  next.src = url;
  try {
    await next.decode();
    const shown = $("camera");
    next.id = shown.id; next.alt = shown.alt;
    next.width = header.width; next.height = header.height;
    shown.replaceWith(next);
    if (lastImageUrl) URL.revokeObjectURL(lastImageUrl);
    lastImageUrl = url;
    const counter = $("camera-frame");
    counter.textContent = String(header.frame);
    counter.dataset.frame = String(header.frame);
    const now = performance.now();
    frames.push(now);
    frames = frames.filter((t) => now - t < 2000);
    $("camera-fps").textContent = (frames.length / 2).toFixed(1);
  } catch (err) {
    URL.revokeObjectURL(url);
    console.warn(`camera frame ${header.frame} could not be decoded: ${err}`);
  } finally {
    decoding = false;
    if (waiting) { const w = waiting; waiting = null; showFrame(w.blob, w.header); }
  }
}

// ------------------------------------------------------------------ robot
function onRobot(view) {
  if (view.clock) $("clock").textContent = `sim t=${view.clock.time.toFixed(1)} s${view.clock.paused ? " (paused)" : ""}`;
  const truth = view.truth;
  const tgt = (view.objects || []).find((o) => o.name.includes("target")) || (view.objects || [])[0];
  const label = $("truth");
  if (truth) {
    label.textContent = `truth x=${truth.x.toFixed(2)} y=${truth.y.toFixed(2)}`;
    label.dataset.x = String(truth.x); label.dataset.y = String(truth.y);
  }
  const canvas = $("map");
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, canvas.width, canvas.height);
  const points = [...view.trail, ...view.truth_trail, ...(truth ? [[truth.x, truth.y]] : []), ...(tgt ? [[tgt.x, tgt.y]] : [])];
  if (!points.length) return;
  const xs = points.map((p) => p[0]), ys = points.map((p) => p[1]);
  const span = Math.max(2, Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys)) * 1.3;
  const cx = (Math.max(...xs) + Math.min(...xs)) / 2, cy = (Math.max(...ys) + Math.min(...ys)) / 2;
  const k = canvas.width / span;
  const P = (x, y) => [canvas.width / 2 + (x - cx) * k, canvas.height / 2 - (y - cy) * k];
  g.strokeStyle = "#ddd";
  for (let m = Math.floor(cx - span); m <= cx + span; m++) { const [a] = P(m, 0); g.beginPath(); g.moveTo(a, 0); g.lineTo(a, canvas.height); g.stroke(); }
  for (let m = Math.floor(cy - span); m <= cy + span; m++) { const [, b] = P(0, m); g.beginPath(); g.moveTo(0, b); g.lineTo(canvas.width, b); g.stroke(); }
  const pose = truth || view.odometry;  // the rays start where the robot is
  if (pose && view.ranges) {
    g.strokeStyle = "#c9a400";
    const r = view.ranges;
    r.ranges.forEach((d, i) => {
      const a = pose.theta + r.angle_min + i * r.angle_increment;
      const [x0, y0] = P(pose.x, pose.y), [x1, y1] = P(pose.x + d * Math.cos(a), pose.y + d * Math.sin(a));
      g.globalAlpha = d >= r.max_range ? 0.2 : 0.8;
      g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke();
    });
    g.globalAlpha = 1;
  }
  g.strokeStyle = "#1f7ae0"; g.lineWidth = 2; g.beginPath();
  view.trail.forEach(([x, y], i) => { const [a, b] = P(x, y); if (i) g.lineTo(a, b); else g.moveTo(a, b); });
  g.stroke();
  g.strokeStyle = "#2e9b4f"; g.setLineDash([4, 3]); g.beginPath();
  view.truth_trail.forEach(([x, y], i) => { const [a, b] = P(x, y); if (i) g.lineTo(a, b); else g.moveTo(a, b); });
  g.stroke(); g.setLineDash([]); g.lineWidth = 1;
  const dot = (x, y, colour, r) => { const [a, b] = P(x, y); g.fillStyle = colour; g.beginPath(); g.arc(a, b, r, 0, 7); g.fill(); };
  if (truth) {
    dot(truth.x, truth.y, "#2e9b4f", 6);
    const [a, b] = P(truth.x, truth.y), [c, d] = P(truth.x + 0.4 * Math.cos(truth.theta), truth.y + 0.4 * Math.sin(truth.theta));
    g.strokeStyle = "#2e9b4f"; g.beginPath(); g.moveTo(a, b); g.lineTo(c, d); g.stroke();
  }
  if (tgt) dot(tgt.x, tgt.y, "#d2372c", 5);
}

// ------------------------------------------------------------------ learning
function onLearning(view) {
  const canvas = $("learning");
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, canvas.width, canvas.height);
  const colours = ["#1f7ae0", "#d2372c", "#2e9b4f", "#8a2be2"];
  const legend = $("learning-legend");
  legend.replaceChildren();
  const entries = Object.entries(view.learning);
  const all = entries.flatMap(([, c]) => c.points);
  if (!all.length) { legend.textContent = "no learning skill has stepped yet"; return; }
  const t0 = Math.min(...all.map((p) => p[0])), t1 = Math.max(...all.map((p) => p[0]), t0 + 1);
  const maxSize = Math.max(1, ...all.map((p) => p[2]));
  const X = (t) => 30 + ((t - t0) / (t1 - t0)) * (canvas.width - 40);
  const h = canvas.height - 20;
  entries.forEach(([name, curve], i) => {
    const colour = colours[i % colours.length];
    g.strokeStyle = colour; g.setLineDash([]); g.beginPath();
    curve.points.filter((p) => p[1] != null).forEach((p, j) => { const y = 10 + (1 - p[1]) * h; if (j) g.lineTo(X(p[0]), y); else g.moveTo(X(p[0]), y); });
    g.stroke();
    g.setLineDash([4, 3]); g.beginPath();
    curve.points.forEach((p, j) => { const y = 10 + (1 - p[2] / maxSize) * h; if (j) g.lineTo(X(p[0]), y); else g.moveTo(X(p[0]), y); });
    g.stroke();
    const last = curve.points[curve.points.length - 1];
    legend.append(el("span", { style: `color:${colour}` },
      `${name}: reward ${last[1] == null ? "-" : last[1].toFixed(2)} (solid, 0..1), network ${last[2]} units (dashed, max ${maxSize})`));
  });
  g.setLineDash([]);
}

// ------------------------------------------------------------------ log
function onLog(view) {
  logLines.push(...view.lines);
  if (logLines.length > 500) logLines.splice(0, logLines.length - 500);
  drawLog();
}

function drawLog() {
  const skill = $("log-skill").value, name = $("log-name").value.trim();
  const list = $("log");
  const atBottom = list.scrollTop + list.clientHeight >= list.scrollHeight - 4;
  list.replaceChildren();
  for (const l of logLines) {
    if (skill && l.source !== skill) continue;
    if (name && !l.name.includes(name)) continue;
    const when = new Date(l.stamp * 1000).toISOString().slice(11, 23);
    list.append(el("li", { class: `${l.kind} ${l.state || ""}`, "data-source": l.source, "data-name": l.name },
      `${when} ${l.source} ${l.kind} ${l.name}: ${l.text}`));
  }
  if (atBottom) list.scrollTop = list.scrollHeight;
}

// ------------------------------------------------------------------ actions
function send(request) {
  request.id = ++requestId;
  if (!window.adSocket || window.adSocket.readyState !== WebSocket.OPEN) { showError("not connected: the action was not sent"); return; }
  window.adSocket.send(JSON.stringify(request));
}

const pendingSchemas = new Set();
function requestSchema(skill) {
  if (pendingSchemas.has(skill)) return;
  pendingSchemas.add(skill);
  send({ op: "schema", skill });
}

function resolve(schema, root) {
  if (schema.$ref) return resolve(root.$defs[schema.$ref.split("/").pop()], root);
  if (schema.allOf && schema.allOf.length === 1) return { ...resolve(schema.allOf[0], root), ...schema, allOf: undefined };
  if (schema.anyOf) {
    const options = schema.anyOf.filter((s) => s.type !== "null");
    if (options.length === 1) return { ...resolve(options[0], root), nullable: true, default: schema.default, description: schema.description };
  }
  return schema;
}

function buildForm(skill) {
  const form = $("action-form");
  form.replaceChildren();
  const entry = schemas[skill];
  if (!entry) return;
  const status = skills.find((s) => s.name === skill);
  if (!entry.schema) {
    const wrap = el("div", { class: "field", "data-field": "" });
    wrap.append(el("label", {}, "parameters (JSON)"), el("textarea", { name: "__json__", rows: 4 }, "{}"), el("div", { class: "field-error" }));
    form.append(el("p", {}, entry.note), wrap);
    return;
  }
  const root = entry.schema;
  for (const [name, raw] of Object.entries(root.properties || {})) {
    const field = resolve(raw, root);
    const wrap = el("div", { class: "field", "data-field": name });
    const label = el("label", { for: `param-${name}`, title: field.description || "" }, name);
    let input;
    const value = status && status.params && name in status.params ? status.params[name] : field.default;
    if (field.enum) {
      input = el("select", { id: `param-${name}`, name, "data-kind": "enum" });
      for (const v of field.enum) input.append(el("option", { value: JSON.stringify(v) }, String(v)));
      if (value !== undefined) input.value = JSON.stringify(value);
    } else if (field.type === "boolean") {
      input = el("input", { id: `param-${name}`, name, type: "checkbox", "data-kind": "boolean" });
      input.checked = Boolean(value);
    } else {
      const kind = field.type === "number" || field.type === "integer" ? "number" : field.type === "string" ? "string" : "json";
      input = el("input", { id: `param-${name}`, name, type: "text", "data-kind": kind });
      input.value = value === undefined || value === null ? "" : kind === "json" ? JSON.stringify(value) : String(value);
      if (field.nullable) input.dataset.nullable = "1";
    }
    wrap.append(label, input, el("div", { class: "field-error", "data-error-for": name }));
    form.append(wrap);
  }
}

function formValues() {
  const params = {};
  for (const input of $("action-form").querySelectorAll("input, select, textarea")) {
    if (input.name === "__json__") {
      try { return JSON.parse(input.value || "{}"); } catch (e) { return { __invalid_json__: input.value }; }
    }
    const kind = input.dataset.kind;
    if (kind === "boolean") params[input.name] = input.checked;
    else if (kind === "enum") params[input.name] = JSON.parse(input.value);
    else if (input.value === "" && input.dataset.nullable) params[input.name] = null;
    else if (input.value === "" && kind !== "string") continue;  // left out: the skill's default applies
    else if (kind === "number") params[input.name] = Number.isFinite(Number(input.value)) ? Number(input.value) : input.value;
    else if (kind === "json") { try { params[input.name] = JSON.parse(input.value); } catch (e) { params[input.name] = input.value; } }
    else params[input.name] = input.value;
  }
  return params;
}

function clearFieldErrors() {
  for (const e of document.querySelectorAll(".field-error")) e.textContent = "";
  for (const e of document.querySelectorAll(".bad")) e.classList.remove("bad");
}

function onResult(r) {
  if (r.op === "schema" && r.ok) {
    schemas[r.value.skill] = r.value;
    if ($("action-skill").value === r.value.skill) buildForm(r.value.skill);
    return;
  }
  const box = $("action-result");
  box.className = r.ok ? "ok" : "bad";
  box.textContent = r.ok ? `${r.op}: done${r.value && r.value.activation_id ? " (activation " + r.value.activation_id + ")" : ""}` : `${r.op}: ${r.error}`;
  if (r.op === "activate") {
    clearFieldErrors();
    for (const [path, message] of Object.entries(r.field_errors || {})) {
      const top = path.split(".")[0];
      const slot = document.querySelector(`.field-error[data-error-for="${CSS.escape(top)}"]`) ||
        document.querySelector('.field[data-field=""] .field-error');
      if (slot) { slot.textContent = path === top ? message : `${path}: ${message}`; }
      const input = document.querySelector(`#param-${CSS.escape(top)}`);
      if (input) input.classList.add("bad");
    }
  }
}

$("action-skill").addEventListener("change", (e) => {
  const skill = e.target.value;
  if (schemas[skill]) buildForm(skill); else requestSchema(skill);
});
$("activate").addEventListener("click", () => send({ op: "activate", skill: $("action-skill").value, params: formValues() }));
$("deactivate").addEventListener("click", () => send({ op: "deactivate", skill: $("action-skill").value }));
for (const service of ["reset", "pause", "resume"]) {
  $(`sim-${service}`).addEventListener("click", () => send({ op: "sim", service }));
}
$("log-skill").addEventListener("change", drawLog);
$("log-name").addEventListener("input", drawLog);

connect();
