// How far to trust what the probe says (issue 33), in the single-agent page:
// * the reliability diagram beside the bars: for the asked question's level, the probe's stated confidence against
//   how often it is right on held-out questions (bins sized by their counts; before calibration faint, after solid),
//   the diagonal (a calibrated probe) and the question-only line, from GET /api/agents' "calibration";
// * the memory plot: for the asked question, the probe's P(right answer) at every step of the episode so far
//   against the steps since the question's objects were last in view (GET .../memory), over the agent's held-out
//   accuracy per recency bin;
// * the gallery of failures, linked from the accuracy line (GET /api/agents/{name}/failures), and opening one of
//   its moments: a moment link ?agent=&seed=&level=&probe=&q=&step= (moments.js opens it: the server replays it).
// app.js calls trust.render(view, update) after each render of the single view; nothing here changes app.js state
// except through its own functions (api, control, onQuestionInput).
"use strict";

const TRUST_COLORS = { after: "#4c7ea8", before: "#c9c9c9", diagonal: "#888", guess: "#e8590c", grid: "#e4e4e4",
  text: "#555", point: "#9aa7b1", now: "#c92a2a", recency: "rgba(29, 122, 49, 0.28)" };
const RECENCY_RANGES = { "0": [0, 0], "1-4": [1, 4], "5-9": [5, 9], "10+": [10, Infinity] };

const trust = {
  failures: {},  // "agent|probe" -> the route's reply, or null where there is none (404)
  memory: { key: null, at: 0, reply: null, pending: false },

  render(view, u) {
    if (state.compare || view !== state.views[0]) return;
    const asked = Boolean(u && u.question && u.level);
    const figures = trustFigures(view.agent, u && u.probe);
    drawReliability($("reliability"), $("reliability-caption"), figures, asked ? u : null);
    this.updateFailuresLink(view.agent, u && u.probe, asked);
    this.updateMemory(view, asked && !view.rewound ? u : null);
  },

  async updateFailuresLink(agent, probe, asked) {
    const link = $("failures-link");
    if (!agent || !probe || !asked) { link.hidden = true; return; }
    const key = `${agent.name}|${probe}`;
    if (!(key in this.failures)) {
      this.failures[key] = undefined;  // asked for once
      try {
        this.failures[key] = await api("GET", `/api/agents/${encodeURIComponent(agent.name)}/failures?probe=${probe}&limit=20`);
      } catch (e) { this.failures[key] = null; }
    }
    const reply = this.failures[key];
    link.hidden = !reply || !reply.failures.length;
    if (reply) link.textContent = `Where it fails (${reply.failures.length} confident wrong answers)`;
    link.dataset.key = key;
  },

  toggleFailures() {
    const box = $("failures");
    const reply = this.failures[$("failures-link").dataset.key];
    if (!box.hidden || !reply) { box.hidden = true; return; }
    renderFailures(box, reply);
    box.hidden = false;
  },

  // At most one request in flight and two a second: the plot follows the episode closely enough.
  async updateMemory(view, u) {
    const canvas = $("memory"), caption = $("memory-caption");
    if (!u || !u.ground_truth) {
      canvas.hidden = true;
      caption.textContent = "";
      this.memory.reply = null;
      return;
    }
    const key = `${view.id}|${u.episode}|${u.question}|${u.probe}`;
    const now = performance.now();
    const fresh = this.memory.reply && this.memory.key === key && this.memory.reply.step === u.step;
    if (!fresh && !this.memory.pending && (this.memory.key !== key || now - this.memory.at > 500)) {
      this.memory.pending = true;
      this.memory.at = now;
      try {
        const reply = await api("GET", `/api/sessions/${view.id}/memory?question=${encodeURIComponent(u.question)}`);
        this.memory.key = key;
        this.memory.reply = reply;
      } catch (e) { this.memory.reply = null; } finally { this.memory.pending = false; }
    }
    const reply = this.memory.key === key ? this.memory.reply : null;
    canvas.hidden = !reply;
    if (reply) drawMemory(canvas, caption, reply);
  },
};

// The calibration and question-only figures of the probe answering (the post-hoc one's where it answers).
function trustFigures(agent, probe) {
  if (!agent) return null;
  if (probe === "posthoc" && agent.posthoc) return agent.posthoc;
  return { calibration: agent.calibration, calibration_source: agent.calibration_source, question_only: agent.question_only };
}

// A square plot with axes 0..1 both ways; returns the context and the maps.
function unitAxes(canvas, xLabel) {
  const { ctx, width, height } = clearedCanvas(canvas);  // timeline.js
  const pad = { left: 26, right: 6, top: 6, bottom: 24 };
  const w = width - pad.left - pad.right, h = height - pad.top - pad.bottom;
  const y = (p) => pad.top + h * (1 - p);
  ctx.font = "10px system-ui, sans-serif";
  ctx.lineWidth = 1;
  ctx.strokeStyle = TRUST_COLORS.grid;
  ctx.fillStyle = TRUST_COLORS.text;
  for (const p of [0, 0.5, 1]) {
    ctx.beginPath(); ctx.moveTo(pad.left, y(p)); ctx.lineTo(pad.left + w, y(p)); ctx.stroke();
    ctx.fillText(`${p * 100}%`, 0, y(p) + 3);
  }
  ctx.fillText(xLabel, pad.left, height - 2);
  return { ctx, w, h, y, pad, width, height };
}

function drawReliability(canvas, caption, figures, u) {
  const level = u && u.level;
  const cal = figures && figures.calibration && level ? figures.calibration[level] : null;
  canvas.hidden = !cal;
  if (!cal) {
    caption.textContent = u && level ? "Calibration on this level: not measured." : "";
    return;
  }
  const { ctx, w, y, pad } = unitAxes(canvas, "stated confidence \u2192");
  const x = (p) => pad.left + w * p;
  ctx.strokeStyle = TRUST_COLORS.diagonal;  // a calibrated probe is right as often as it says
  ctx.setLineDash([3, 3]);
  ctx.beginPath(); ctx.moveTo(x(0), y(0)); ctx.lineTo(x(1), y(1)); ctx.stroke();
  const guess = figures.question_only && figures.question_only[level];
  if (guess !== undefined && guess !== null) {
    ctx.strokeStyle = TRUST_COLORS.guess;
    ctx.beginPath(); ctx.moveTo(x(0), y(guess)); ctx.lineTo(x(1), y(guess)); ctx.stroke();
  }
  ctx.setLineDash([]);
  const top = u.answers && u.answers.length ? u.answers[0].probability : null;
  if (top !== null) {  // where the top bar's confidence reads on the diagram
    ctx.strokeStyle = TRUST_COLORS.now;
    ctx.beginPath(); ctx.moveTo(x(top), y(0)); ctx.lineTo(x(top), y(1)); ctx.stroke();
  }
  const most = Math.max(1, ...[...cal.before.reliability, ...cal.after.reliability].map((b) => b.n));
  const radius = (n) => 1.5 + 6 * Math.sqrt(n / most);
  for (const [bins, color, filled] of [[cal.before.reliability, TRUST_COLORS.before, false], [cal.after.reliability, TRUST_COLORS.after, true]]) {
    ctx.strokeStyle = color; ctx.fillStyle = color; ctx.lineWidth = 1.2;
    ctx.beginPath();
    bins.forEach((b, i) => (i ? ctx.lineTo(x(b.confidence), y(b.accuracy)) : ctx.moveTo(x(b.confidence), y(b.accuracy))));
    ctx.stroke();
    for (const b of bins) {
      ctx.beginPath(); ctx.arc(x(b.confidence), y(b.accuracy), radius(b.n), 0, 2 * Math.PI);
      if (filled) ctx.fill(); else ctx.stroke();
    }
  }
  const ece = (f) => (f.ece === null || f.ece === undefined ? "n/a" : f.ece.toFixed(3));
  caption.textContent = `Reliability on ${cal.after.n} held-out questions of this level: accuracy (up) against ` +
    `stated confidence (across), circles sized by count; ECE ${ece(cal.after)} (before calibration ` +
    `${ece(cal.before)}, grey). Dashed: calibrated; orange: guessing from the question alone` +
    `${top !== null ? `; red: the top bar now (${percent(top)})` : ""}.`;
  caption.title = figures.calibration_source || "";
}

function drawMemory(canvas, caption, reply) {
  const points = reply.points;
  const far = Math.max(10, ...points.map((p) => (p.steps_since || 0) + 1));
  const { ctx, w, y, pad, height } = unitAxes(canvas, "steps since last in view \u2192");
  const never = pad.left + w - 8;  // a column of its own for steps before the objects were in view
  const x = (s) => pad.left + (w - 22) * (s / far);
  ctx.fillStyle = TRUST_COLORS.text;
  ctx.fillText("not yet", never - 30, y(1) + 9);
  ctx.fillText(String(far), x(far) - 8, height - 12);
  for (const [bin, [lo, hi]] of Object.entries(RECENCY_RANGES)) {  // the agent's held-out accuracy at that recency
    const entry = reply.by_recency && reply.by_recency[bin];
    if (!entry || entry.accuracy === null || entry.accuracy === undefined) continue;
    ctx.fillStyle = TRUST_COLORS.recency;
    const left = x(lo) - 3, right = x(Math.min(hi, far)) + 3;
    ctx.fillRect(left, y(entry.accuracy) - 2, right - left, 4);
  }
  const last = points[points.length - 1];
  for (const p of points) {
    const px = p.steps_since === null ? never : x(p.steps_since);
    const current = p === last;
    ctx.fillStyle = current ? TRUST_COLORS.now : TRUST_COLORS.point;
    ctx.beginPath(); ctx.arc(px, y(p.p_right), current ? 4 : 2.2, 0, 2 * Math.PI); ctx.fill();
  }
  const what = reply.objects.length === 1 ? "its object was" : `its ${reply.objects.length} objects were`;
  const now = last ? ` Now (red): ${percent(last.p_right)} at step ${last.step}, ` +
    `${last.steps_since === null ? "not all in view yet" : `${last.steps_since} step${last.steps_since === 1 ? "" : "s"} since`}.` : "";
  caption.textContent = `P(right answer) at each step of this episode against the steps since ${what} last in ` +
    `view${reply.by_recency ? "; green: the agent's held-out accuracy at that recency" : ""}.${now}`;
}

function describeFailure(f) {
  const seen = f.recency === null ? "an object it asks about was never in view" : f.recency === 0
    ? "all in view at that step" : `last in view ${f.recency} steps before`;
  return `"${f.question}" said "${f.answer}" at ${percent(f.confidence)} (right: "${f.truth}", ` +
    `${percent(f.p_truth)}); room seed ${f.seed}, step ${f.step}; ${seen}`;
}

function renderFailures(box, reply) {
  box.replaceChildren();
  const head = document.createElement("p");
  head.className = "caption";
  head.textContent = `Held-out moments where the ${reply.probe === "posthoc" ? "post-hoc " : ""}probe was most ` +
    `confident and wrong (${reply.failures.length} of ${reply.total} kept; ${reply.source}). Open one to watch it.`;
  const list = document.createElement("ol");
  for (const f of reply.failures) {
    const li = document.createElement("li");
    const a = document.createElement("a");
    a.href = f.url;  // the moment's page URL (the server writes its format: app/routes/trust.py, moment_url)
    a.className = "failure";
    a.textContent = describeFailure(f);
    li.appendChild(a);
    list.appendChild(li);
  }
  box.append(head, list);
}

window.trust = trust;
$("failures-link").addEventListener("click", (event) => { event.preventDefault(); trust.toggleFailures(); });
