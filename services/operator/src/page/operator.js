// The operator page: polls /api/state, shows it, draws the plots, and sends HOLD and
// DISARM. Every POST carries X-Dynreg-Operator and a JSON body: the server refuses any
// other (docs/operator.md, "Security").
"use strict";

const POLL_MS = 250;
const WINDOW_S = 20;

function $(id) { return document.getElementById(id); }

function text(el, value) { if (el.textContent !== value) el.textContent = value; }

function fmt(v, digits) { return v === null || v === undefined ? "-" : v.toFixed(digits); }

function row(cells, cls) {
  const tr = document.createElement("tr");
  if (cls) tr.className = cls;
  for (const [value, num] of cells) {
    const td = document.createElement("td");
    td.textContent = value;
    if (num) td.className = "num";
    tr.appendChild(td);
  }
  return tr;
}

function showGate(s) {
  const g = s.gate;
  const el = $("gate-state");
  text(el, g.state);
  el.className = "gate-state " + g.state;
  text($("gate-mode"), "mode " + g.mode + ", " + g.holds + " holds since the gate started");
  const list = $("reasons");
  list.replaceChildren(...g.reasons.map((r) => {
    const li = document.createElement("li");
    const code = document.createElement("code");
    code.textContent = r.name;
    li.append(code, ": " + r.words);
    return li;
  }));
  text($("limiter"), g.limiter.length ? "limiter active: " + g.limiter.join(", ") : "");
  text($("registration"), s.registration_to_arm || "none");
  text($("armed-with"), s.gate_armed_with || "nothing");
}

function showCalibration(s) {
  const body = $("calibration").tBodies[0];
  if (!s.calibration.length) {
    body.replaceChildren(row([["none: the configuration's nominal [cell] values"]]));
    return;
  }
  body.replaceChildren(...s.calibration.map((c) => row([
    [c.key], [c.kind], [c.id], [c.created], [fmt(c.rms_mm, 3), true], [String(c.kept), true], [c.path],
  ])));
}

function showStages(s) {
  const body = $("stages").tBodies[0];
  body.replaceChildren(...s.stages.map((v) => {
    let state = v.state;
    if (v.detail) state += (state ? " — " : "") + v.detail;
    return row([
      [v.stage], [v.pid === null ? "-" : String(v.pid), true], [v.alive ? "yes" : "no"],
      [v.health], [fmt(v.rate_hz, 1), true], [fmt(v.input_age_ms, 1), true], [v.scheduling],
      [fmt(v.heartbeat_age_ms, 0), true], [state],
    ], v.alive ? "" : "down");
  }));
}

// A line plot of [seconds before now, value] points on a canvas, x from -WINDOW_S to 0.
function plot(canvas, points, unit, color) {
  const ratio = window.devicePixelRatio || 1;
  const w = canvas.clientWidth || canvas.width, h = canvas.clientHeight || canvas.height;
  if (canvas.width !== Math.round(w * ratio)) {
    canvas.width = Math.round(w * ratio);
    canvas.height = Math.round(h * ratio);
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  ctx.clearRect(0, 0, w, h);
  const left = 66, right = 10, top = 8, bottom = 20;
  let max = 0;
  for (const [, v] of points) if (v > max) max = v;
  max = max > 0 ? max * 1.1 : 1;
  const x = (t) => left + (t + WINDOW_S) / WINDOW_S * (w - left - right);
  const y = (v) => h - bottom - v / max * (h - top - bottom);
  ctx.strokeStyle = "#d8dce3";
  ctx.fillStyle = "#6b7380";
  ctx.font = "11px system-ui, sans-serif";
  ctx.lineWidth = 1;
  for (let i = 0; i <= 4; i++) {
    const v = max * i / 4;
    ctx.beginPath(); ctx.moveTo(left, y(v)); ctx.lineTo(w - right, y(v)); ctx.stroke();
    ctx.fillText(v.toPrecision(3) + " " + unit, 2, y(v) + 4);
  }
  for (let t = -WINDOW_S; t <= 0; t += 5) ctx.fillText(t + " s", x(t) - 10, h - 5);
  if (!points.length) {
    ctx.fillText("no data", left + 10, top + 14);
    return;
  }
  ctx.strokeStyle = color;
  ctx.lineWidth = 1.5;
  ctx.beginPath();
  let last = null;
  for (const [t, v] of points) {
    // A gap of more than 0.1 s is drawn as a gap, not a line across it.
    if (last === null || t - last > 0.1) ctx.moveTo(x(t), y(v)); else ctx.lineTo(x(t), y(v));
    last = t;
  }
  ctx.stroke();
}

function showPlots(s) {
  plot($("plot-error"), s.plots.tracking_error_mm, "mm", "#1f5fbf");
  plot($("plot-lag"), s.plots.e2e_lag_ms, "ms", "#8a3fb0");
  plot($("plot-jaw"), s.plots.jaw_speed_mm_s, "mm/s", "#1f8a4c");
}

let polls = 0;
async function poll() {
  try {
    const r = await fetch("/api/state", { cache: "no-store" });
    if (!r.ok) throw new Error("HTTP " + r.status);
    const s = await r.json();
    text($("instance"), s.instance);
    showGate(s);
    showCalibration(s);
    showStages(s);
    showPlots(s);
    polls += 1;
    const link = $("link");
    link.className = "link";
    link.dataset.polls = String(polls);
    text(link, "live · updated " + new Date().toLocaleTimeString());
  } catch (e) {
    const link = $("link");
    link.className = "link lost";
    text(link, "no answer from dynreg-operator (" + e.message + "): the state shown is old");
  } finally {
    setTimeout(poll, POLL_MS);
  }
}

async function press(op) {
  const reply = $("reply");
  const buttons = document.querySelectorAll(".buttons button");
  buttons.forEach((b) => { b.disabled = true; });
  try {
    const r = await fetch("/api/" + op, {
      method: "POST",
      headers: { "Content-Type": "application/json", "X-Dynreg-Operator": "1" },
      body: "{}",
    });
    const body = await r.json();
    if (body.accepted) {
      reply.className = "reply";
      reply.textContent = op + ": ok" + (body.message ? " — " + body.message : "");
    } else {
      reply.className = "reply refused";
      reply.textContent = op + ": refused — " + (body.message || body.error || ("HTTP " + r.status));
    }
    reply.dataset.op = op;
    reply.dataset.accepted = String(!!body.accepted);
  } catch (e) {
    reply.className = "reply refused";
    reply.textContent = op + ": not sent (" + e.message + ")";
  } finally {
    buttons.forEach((b) => { b.disabled = false; });
  }
}

$("hold").addEventListener("click", () => press("hold"));
$("disarm").addEventListener("click", () => press("disarm"));
poll();
