// The top-answer timeline: the probability of the probe's most likely answer at each step, drawn on a canvas.
// Points are [step, answer, probability]; with the ground truth shown, steps whose top answer is right are green.
"use strict";

const TIMELINE_COLORS = { line: "#4c7ea8", right: "#1d7a31", wrong: "#b0b0b0", grid: "#ddd", text: "#555" };

// A canvas sized to its CSS box in device pixels and cleared, its context drawing in CSS pixels (also trust.js).
function clearedCanvas(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const width = canvas.clientWidth || canvas.width, height = canvas.clientHeight || canvas.height;
  if (canvas.width !== Math.round(width * dpr) || canvas.height !== Math.round(height * dpr)) {
    canvas.width = Math.round(width * dpr);
    canvas.height = Math.round(height * dpr);
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, width, height);
  return { ctx, width, height };
}

// A cleared, device-pixel-sized canvas with the probability axes drawn (0, 50 and 100% and the last step):
// its context and the step -> x and probability -> y maps.
function probabilityAxes(canvas, episodeSteps) {
  const { ctx, width, height } = clearedCanvas(canvas);
  const pad = { left: 28, right: 6, top: 6, bottom: 14 };
  const w = width - pad.left - pad.right, h = height - pad.top - pad.bottom;
  const x = (step) => pad.left + (w * step) / Math.max(1, episodeSteps);
  const y = (p) => pad.top + h * (1 - p);
  ctx.strokeStyle = TIMELINE_COLORS.grid;
  ctx.fillStyle = TIMELINE_COLORS.text;
  ctx.font = "10px system-ui, sans-serif";
  ctx.lineWidth = 1;
  for (const p of [0, 0.5, 1]) {
    ctx.beginPath(); ctx.moveTo(pad.left, y(p)); ctx.lineTo(pad.left + w, y(p)); ctx.stroke();
    ctx.fillText(`${p * 100}%`, 0, y(p) + 3);
  }
  ctx.fillText(`step ${episodeSteps}`, pad.left + w - 44, height - 2);
  return { ctx, x, y, h, height, pad };
}

function drawTimeline(canvas, points, episodeSteps, truth) {
  const { ctx, x, y, height, pad } = probabilityAxes(canvas, episodeSteps);
  ctx.fillText("0", pad.left, height - 2);
  if (!points.length) return;
  ctx.strokeStyle = TIMELINE_COLORS.line;
  ctx.lineWidth = 1.5;
  ctx.beginPath();
  points.forEach(([step, , p], i) => (i ? ctx.lineTo(x(step), y(p)) : ctx.moveTo(x(step), y(p))));
  ctx.stroke();
  if (truth !== undefined && truth !== null) {
    for (const [step, answer, p] of points) {
      ctx.fillStyle = answer === truth ? TIMELINE_COLORS.right : TIMELINE_COLORS.wrong;
      ctx.fillRect(x(step) - 1, y(p) - 1, 2.5, 2.5);
    }
  }
}

// Merge an incremental timeline update ({generation, start, points}) into a view's points; returns them.
function mergeTimeline(view, update) {
  if (!update) { view.timeline = []; view.generation = null; return view.timeline; }
  if (update.start === 0 || update.generation !== view.generation) view.timeline = update.points.slice();
  else if (update.start === view.timeline.length) view.timeline.push(...update.points);
  view.generation = update.generation;
  return view.timeline;
}

// Several probability series on one canvas (the followed object's colour and shape): [{color, points, seen}],
// points [step, p]; the steps at which the object was in view are ticked along the bottom.
function drawSeries(canvas, series, episodeSteps) {
  const { ctx, x, y, h, pad } = probabilityAxes(canvas, episodeSteps);
  for (const s of series) {
    ctx.fillStyle = s.color;
    for (const step of s.seen) ctx.fillRect(x(step) - 1, pad.top + h + 2, 2, 3);
    if (s.points.length < 1) continue;
    ctx.strokeStyle = s.color;
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    s.points.forEach(([step, p], i) => (i ? ctx.lineTo(x(step), y(p)) : ctx.moveTo(x(step), y(p))));
    ctx.stroke();
  }
}

// The step a rewound page shows: a vertical orange line across the plot drawn last.
function markStep(canvas, step, episodeSteps) {
  const width = canvas.clientWidth || canvas.width, height = canvas.clientHeight || canvas.height;
  const pad = { left: 28, right: 6, top: 6, bottom: 14 };
  const x = pad.left + ((width - pad.left - pad.right) * step) / Math.max(1, episodeSteps);
  const ctx = canvas.getContext("2d");
  ctx.strokeStyle = "#e08a00";
  ctx.lineWidth = 2;
  ctx.beginPath(); ctx.moveTo(x, pad.top); ctx.lineTo(x, height - pad.bottom); ctx.stroke();
}
