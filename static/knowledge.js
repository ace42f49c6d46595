// What the agent knows, on the map: each object of the room drawn over the top-down map with two rings, the
// outer filled by the probability the probe gives its right colour, the inner by its right shape (a grey dashed
// ring where the question is not valid), solid once the agent has seen the object, dotted before. A list under
// the map names the objects; clicking one makes the timeline follow it (its two probabilities over the episode).
"use strict";

const RING_COLORS = { color: "#ff7a1a", shape: "#3b9bff", track: "rgba(255,255,255,0.7)", unseen: "#868e96" };

function drawKnowledgeRings(canvas, img, knowledge, followed) {
  const w = img.clientWidth, h = img.clientHeight;
  const dpr = window.devicePixelRatio || 1;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
    canvas.style.width = `${w}px`;
    canvas.style.height = `${h}px`;
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  if (!knowledge) return;
  const side = Math.min(w, h), x0 = (w - side) / 2, y0 = (h - side) / 2;  // the map is square, object-fit: contain
  const radius = Math.max(7, side * 0.045);
  for (const o of knowledge.objects) {
    const x = x0 + o.map[0] * side, y = y0 + o.map[1] * side;
    ring(ctx, x, y, radius + 5, o.p_color, RING_COLORS.color, o.seen);
    ring(ctx, x, y, radius, o.p_shape, RING_COLORS.shape, o.seen);
    if (followed === o.index) {
      ctx.strokeStyle = "#fff"; ctx.lineWidth = 2; ctx.setLineDash([]);
      ctx.beginPath(); ctx.arc(x, y, radius + 10, 0, 2 * Math.PI); ctx.stroke();
    }
  }
}

function ring(ctx, x, y, r, p, color, seen) {
  ctx.setLineDash(seen ? [] : [2, 3]);
  ctx.lineWidth = 6;  // a dark rim under the ring keeps it readable over any object's colour
  ctx.strokeStyle = "rgba(0,0,0,0.55)";
  ctx.beginPath(); ctx.arc(x, y, r, 0, 2 * Math.PI); ctx.stroke();
  ctx.lineWidth = 4;
  ctx.strokeStyle = p === null ? RING_COLORS.unseen : RING_COLORS.track;
  ctx.beginPath(); ctx.arc(x, y, r, 0, 2 * Math.PI); ctx.stroke();
  if (p === null) return;
  ctx.setLineDash([]);
  ctx.strokeStyle = color;
  ctx.beginPath(); ctx.arc(x, y, r, -Math.PI / 2, -Math.PI / 2 + 2 * Math.PI * p); ctx.stroke();
}

function pct(p) { return p === null ? "n/a" : `${Math.round(p * 100)}%`; }

// The list of objects under a map; onFollow(index) when one is clicked (again: null, to stop following). The items
// are updated in place (rebuilt only for another room's objects), so a click is never lost to a redraw.
function renderObjectList(list, knowledge, followed, onFollow) {
  const objects = knowledge ? knowledge.objects : [];
  const key = objects.map((o) => `${o.color} ${o.shape}`).join("|");
  if (list.dataset.key !== key) {
    list.dataset.key = key;
    list.replaceChildren(...objects.map((o) => {
      const li = document.createElement("li");
      li.title = "click: follow this object in the timeline";
      const name = document.createElement("span"); name.className = "name"; name.textContent = `${o.color} ${o.shape}`;
      const seen = document.createElement("span"); seen.className = "seen-mark";
      const colour = document.createElement("b"); colour.className = "k-color";
      const shape = document.createElement("b"); shape.className = "k-shape";
      li.append(name, seen, colour, shape);
      li.addEventListener("click", () => onFollow(list.dataset.followed === String(o.index) ? null : o.index));
      return li;
    }));
  }
  list.dataset.followed = followed === null ? "" : String(followed);
  objects.forEach((o, i) => {
    const li = list.children[i];
    li.className = "object" + (followed === o.index ? " followed" : "") + (o.seen ? " seen" : "");
    li.children[1].textContent = o.seen ? "seen" : "not seen yet";
    li.children[2].textContent = `colour ${pct(o.p_color)}`;
    li.children[3].textContent = `shape ${pct(o.p_shape)}`;
  });
}

// A view's knowledge over the episode: step -> objects, reset when the episode changes.
function recordKnowledge(view, u) {
  if (!u.knowledge) return;
  if (view.knowledgeEpisode !== u.episode) { view.knowledgeHistory = []; view.knowledgeEpisode = u.episode; }
  const h = view.knowledgeHistory;
  if (!h.length || h[h.length - 1].step < u.knowledge.step) h.push(u.knowledge);
  else if (h[h.length - 1].step === u.knowledge.step) h[h.length - 1] = u.knowledge;
  else { view.knowledgeHistory = [u.knowledge]; }
}

// The followed object's two probabilities over the episode, on the timeline canvas.
function drawObjectTimeline(canvas, history, index, episodeSteps) {
  const series = ["p_color", "p_shape"].map((key) => ({
    color: key === "p_color" ? RING_COLORS.color : RING_COLORS.shape,
    points: history.map((k) => [k.step, k.objects[index] ? k.objects[index][key] : null]).filter((p) => p[1] !== null),
    seen: history.filter((k) => k.objects[index] && k.objects[index].seen).map((k) => k.step),
  }));
  drawSeries(canvas, series, episodeSteps);
}
