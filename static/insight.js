// The insight panels (issue 33): what a SimCore agent imagines (truth, model and error rows of the next k steps),
// which earlier steps the answer rests on (shaded on the timeline), and editing an object of the room while the
// episode runs. Loaded after app.js: it uses its `state`, `api`, `frameBlobUrl` and `$`, and app.js calls
// insightRender(view, knowledge) after every render and shadeAttribution(view, canvas) after drawing the timeline.
"use strict";

const insight = { ready: false, imagines: null, attribution: null, objectsKey: null };

function insightView() { return state.views[0]; }

// The step a panel asks about: the rewound one, else now (null).
function insightStep(view) { return view.rewound ? view.rewound.step : null; }

function setupInsight() {
  if (insight.ready || state.compare || !state.views.length) return;
  insight.ready = true;
  const colors = $("edit-color"), shapes = $("edit-shape");
  fetch("/api/vocabulary").then((r) => r.json()).then((v) => {
    const add = (select, values) => values.forEach((x) => {
      const o = document.createElement("option"); o.value = x; o.textContent = x; select.appendChild(o);
    });
    add(colors, v.colors);
    add(shapes, v.shapes);  // the served agent's rooms' shapes
  }).catch(() => {});
  $("imagine").addEventListener("click", imagine);
  $("attribute").addEventListener("click", attribute);
  $("edit-apply").addEventListener("click", editRoom);
  // A click on an object of the knowledge list picks it for an edit too.
  $("objects").addEventListener("click", (e) => {
    const li = e.target.closest("li");
    if (li) $("edit-object").value = String([...li.parentNode.children].indexOf(li));
  });
}

// Called by app.js after every render of the single view: the panels follow the agent and the room's objects.
function insightRender(view, knowledge) {
  if (view !== insightView()) return;
  setupInsight();
  const imagines = !!(view.agent && view.agent.imagination);
  if (insight.imagines !== imagines) {
    insight.imagines = imagines;
    $("imagine").disabled = !imagines;
    $("imagination-caption").textContent = imagines ? ""
      : "This agent has no generative model, so it imagines nothing: only SimCore agents predict their frames.";
  }
  const objects = knowledge ? knowledge.objects : [];
  const key = objects.map((o) => `${o.color} ${o.shape}`).join("|");
  if (key !== insight.objectsKey) {
    insight.objectsKey = key;
    const select = $("edit-object"), keep = select.value;
    select.replaceChildren(...objects.map((o, i) => {
      const opt = document.createElement("option");
      opt.value = String(o.index === undefined ? i : o.index);
      opt.textContent = `${o.color} ${o.shape}`;
      return opt;
    }));
    if (keep && Number(keep) < objects.length) select.value = keep;
  }
  const a = insight.attribution, u = view.last;
  if (a && u && (a.episode !== u.episode || a.question !== u.question)) {
    insight.attribution = null;  // another room or another question: the shading no longer applies
    $("attribution-caption").textContent = "";
  }
}

async function imagine() {
  const view = insightView();
  const k = Math.max(1, Math.min(32, Number($("imagine-k").value) || 24));
  const params = new URLSearchParams({ k: String(k) });
  const action = $("imagine-actions").value;
  if (action) params.set("actions", Array(k).fill(action).join(","));
  const step = insightStep(view);
  if (step !== null) params.set("step", String(step));
  const base = `/api/sessions/${view.id}/imagination`;
  $("imagination-caption").textContent = "Imagining...";
  try {
    const report = await api("GET", `${base}.json?${params}`);
    const img = $("imagination");
    if (img.src.startsWith("blob:")) URL.revokeObjectURL(img.src);
    img.src = await frameBlobUrl(`${base}.png?${params}`, view.id);  // the token in a header, never in a URL
    img.hidden = false;
    const m = report.mean, f = (x) => x.toFixed(4);
    $("imagination-caption").textContent = `From step ${report.step}, ${report.k} steps ahead: mean error ` +
      `${f(m.own_state)} from its own state, ${f(m.other_room_state)} from its state in another room ` +
      `(seed ${report.other_room.seed}), ${f(m.copy_current_frame)} copying the current frame; what the state ` +
      `knows: ${f(report.state_gain)}. Trained to predict up to ${report.trained_overshoot} steps ahead.`;
  } catch (e) { $("imagination-caption").textContent = `Could not imagine: ${e.message}`; }
}

async function attribute() {
  const view = insightView(), u = view.last;
  if (!u || !u.question) { $("attribution-caption").textContent = "Ask a question first."; return; }
  const params = new URLSearchParams({ question: u.question });
  const step = insightStep(view);
  if (step !== null) params.set("step", String(step));
  $("attribution-caption").textContent = "Blanking one frame at a time...";
  try {
    const a = await api("GET", `/api/sessions/${view.id}/attribution?${params}`);
    insight.attribution = { ...a, episode: u.episode };
    const worst = [...a.steps].sort((x, y) => x.delta - y.delta).slice(0, 3).filter((s) => s.delta < 0);
    $("attribution-caption").textContent = `"${a.top_answer}" at step ${a.step} (${Math.round(a.p_top * 100)}%) ` +
      (worst.length ? `rests most on steps ${worst.map((s) => `${s.step} (${Math.round(s.delta * 100)} points)`).join(", ")}` +
        "; shaded on the timeline" : "rests on no single frame: blanking any one does not lower it");
    view.render();
  } catch (e) { $("attribution-caption").textContent = `Could not attribute: ${e.message}`; }
}

// Shade the steps whose blanked frame lowers P(top answer), darker the more it does (app.js calls this after
// drawing the question's timeline).
function shadeAttribution(view, canvas) {
  const a = insight.attribution;
  if (view !== insightView() || !a || !view.last) return;
  const steps = view.last.episode_steps;
  const width = canvas.clientWidth || canvas.width, height = canvas.clientHeight || canvas.height;
  const pad = { left: 28, right: 6, top: 6, bottom: 14 };  // timeline.js's probabilityAxes
  const x = (s) => pad.left + ((width - pad.left - pad.right) * s) / Math.max(1, steps);
  const most = Math.max(1e-6, ...a.steps.map((s) => -s.delta));
  const ctx = canvas.getContext("2d");
  canvas.dataset.shaded = "0";
  let shaded = 0;
  for (const s of a.steps) {
    if (s.delta >= 0) continue;
    ctx.fillStyle = `rgba(224, 138, 0, ${(0.6 * -s.delta) / most})`;
    const w = Math.max(2, x(1) - x(0));
    ctx.fillRect(x(s.step) - w / 2, pad.top, w, height - pad.top - pad.bottom);
    shaded += 1;
  }
  canvas.dataset.shaded = String(shaded);
}

async function editRoom() {
  const view = insightView();
  const body = { object: Number($("edit-object").value) };
  if ($("edit-color").value) body.color = $("edit-color").value;
  if ($("edit-shape").value) body.shape = $("edit-shape").value;
  try {
    const r = await api("POST", `/api/sessions/${view.id}/edit`, body);
    $("edit-status").textContent = `The ${r.previous.color} ${r.previous.shape} is now a ${r.color} ${r.shape} ` +
      `(step ${r.step}): the ground truth follows at once, the agent's state does not; it sees the change from ` +
      "its next frame on.";
  } catch (e) { $("edit-status").textContent = `Not changed: ${e.message}`; }
}
