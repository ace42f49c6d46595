// Moments you can link to, and exports for a talk (issue 32, items 3 and 4).
// A moment link (/?agent=...&probe=...&seed=...&policy_seed=...&actions=...&q=...&step=...) holds no token: opening
// it starts a session that replays that episode to the step (POST /api/sessions with the link's fields) and shows the
// question there. "Copy link" asks the server for the moment of the step shown (the rewound one, else the live one);
// the export buttons download the episode's clip (MP4, GIF) and its answer-over-time plot (PNG, SVG), fetched with
// the session's token in the X-Session-Token header. Uses api(), $(), state and showError() of app.js.
"use strict";

const MOMENT_INTEGERS = ["seed", "policy_seed", "step"];

// The POST /api/sessions fields a page address names (seed, and a moment's policy_seed, probe, actions, q, step),
// checked: a link with a malformed number says so rather than opening some other room.
function momentBody(params) {
  const body = {};
  for (const key of MOMENT_INTEGERS) {
    if (!params.has(key)) continue;
    const text = params.get(key).trim();
    if (!/^\d{1,10}$/.test(text)) {
      throw new Error(`this link's ${key} "${params.get(key).slice(0, 40)}" is not a whole number >= 0`);
    }
    body[key] = Number(text);
  }
  if (params.has("actions")) body.actions = params.get("actions");
  if (params.has("q")) body.question = params.get("q");
  if (params.has("probe")) body.probe = params.get("probe");
  return body;
}

const moments = { session: null, opened: null };

// The step the page shows: the rewound one, else the live one.
function shownStep(view) {
  if (view.rewound) return view.rewound.step;
  return view.last ? view.last.step : 0;
}

function askedQuestion(view) {
  return (view.last && view.last.question) || null;
}

async function copyMomentLink() {
  const view = state.views[0];
  const params = new URLSearchParams({ step: String(shownStep(view)) });
  const question = askedQuestion(view);
  if (question) params.set("question", question);
  try {
    const m = await api("GET", `/api/sessions/${moments.session}/moment?${params}`);
    const url = `${location.origin}${m.url}`;
    const box = $("moment-link");
    box.value = url;
    box.hidden = false;
    let copied = false;
    try { await navigator.clipboard.writeText(url); copied = true; } catch (e) { /* no clipboard: select it */ }
    if (!copied) { box.focus(); box.select(); }
    $("moment-status").textContent = copied ? `Link to step ${m.step} copied` : `Link to step ${m.step}: copy it from the box`;
    showError("");
  } catch (e) { showError(`Copy link: ${e.message}`); }
}

async function downloadExport(kind, format) {
  const question = askedQuestion(state.views[0]);
  const query = question ? `?question=${encodeURIComponent(question)}` : "";
  const path = `/api/sessions/${moments.session}/${kind}.${format}${query}`;
  $("moment-status").textContent = `Drawing the ${kind === "export" ? "clip" : "timeline"} (${format.toUpperCase()})...`;
  try {
    const r = await fetch(path, { headers: { "X-Session-Token": state.tokens[moments.session] || "" } });
    if (!r.ok) {
      let detail = `HTTP ${r.status}`;
      try { const d = (await r.json()).detail; detail = typeof d === "string" ? d : (d && d.message) || detail; } catch (e) { /* not JSON */ }
      throw new Error(detail);
    }
    const blob = await r.blob();
    const disposition = r.headers.get("Content-Disposition") || "";
    const name = (disposition.match(/filename="([^"]+)"/) || [])[1] || `${kind}.${format}`;
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = name;
    document.body.appendChild(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
    $("moment-status").textContent = `Saved ${name} (${Math.max(1, Math.round(blob.size / 1e3))} kB)`;
    showError("");
  } catch (e) {
    $("moment-status").textContent = "";
    showError(`Export: ${e.message}`);
  }
}

// After the page's session started: the buttons, and for a moment link its question in the box and its probe.
function setupMoments(session, params) {
  moments.session = session.id;
  $("moments").hidden = false;
  $("copy-link").addEventListener("click", copyMomentLink);
  for (const [id, kind, format] of [["export-mp4", "export", "mp4"], ["export-gif", "export", "gif"],
    ["timeline-png", "timeline", "png"], ["timeline-svg", "timeline", "svg"]]) {
    $(id).addEventListener("click", () => downloadExport(kind, format));
  }
  if (params.has("q")) $("question").value = params.get("q");
  if (params.has("probe")) $("probe").value = session.probe;
  if (params.has("step")) {
    moments.opened = session.step;
    $("moment-status").textContent = `Opened a moment: step ${session.step} of room seed ${session.seed} ` +
      `(policy seed ${session.policy_seed}), paused; Play goes on from here`;
  }
}
