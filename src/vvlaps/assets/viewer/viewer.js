// vvlaps view: the page's behaviour (src/vvlaps/viewer/page.py inlines this file). No library, no network.
// The SVG is drawn by Python; this script fills the side panel on a click and replays growth on the timeline.
(function () {
  "use strict";
  var record = JSON.parse(document.getElementById("tree-data").textContent);
  var nodes = record.nodes;
  var panel = document.getElementById("panel");
  var slider = document.getElementById("timeline");
  var label = document.getElementById("timeline-label");
  var zoom = document.getElementById("zoom");
  var svg = document.getElementById("tree-svg");
  var times = nodes.map(function (n) { return n.created === null ? 0 : n.created; });
  var t0 = Math.min.apply(null, times), t1 = Math.max.apply(null, times);
  var selected = null;

  function fmt(x, digits) {
    if (x === null || x === undefined) return "–";
    if (typeof x === "boolean") return x ? "yes" : "no";
    if (typeof x !== "number") return String(x);
    return Number.isInteger(x) ? String(x) : x.toFixed(digits === undefined ? 4 : digits);
  }

  function row(name, value) {
    return "<tr><th>" + name + "</th><td>" + fmt(value) + "</td></tr>";
  }

  function chunkTable(chunk) {
    if (!chunk) return "<p>the root: no incoming chunk</p>";
    var head = "<tr><th>step</th><th>x</th><th>y</th><th>z</th><th>rx</th><th>ry</th><th>rz</th><th>grip</th></tr>";
    var body = chunk.map(function (a, i) {
      return "<tr><th>" + i + "</th>" + a.map(function (v) { return "<td>" + v.toFixed(3) + "</td>"; }).join("") + "</tr>";
    }).join("");
    return '<table class="chunk" id="panel-chunk">' + head + body + "</table>";
  }

  // The end-effector path of the node's incoming chunk (record.ee_paths, metres): top (x-y) and side (x-z)
  // views, each scaled to the path's own extent (at least 1 cm), start hollow, one dot per control step.
  function eePath(points) {
    if (!points || points.length < 2) return "";
    var size = 150, pad = 12;
    function view(a, b, name) {
      var us = points.map(function (p) { return p[a]; }), vs = points.map(function (p) { return p[b]; });
      var u0 = Math.min.apply(null, us), v0 = Math.min.apply(null, vs);
      var span = Math.max(0.01, Math.max.apply(null, us) - u0, Math.max.apply(null, vs) - v0);
      var cu = u0 + (Math.max.apply(null, us) - u0) / 2, cv = v0 + (Math.max.apply(null, vs) - v0) / 2;
      function px(u) { return pad + (u - cu + span / 2) / span * (size - 2 * pad); }
      function py(v) { return size - pad - (v - cv + span / 2) / span * (size - 2 * pad); }
      var line = points.map(function (p) { return px(p[a]).toFixed(1) + "," + py(p[b]).toFixed(1); }).join(" ");
      var dots = points.map(function (p, i) {
        return '<circle cx="' + px(p[a]).toFixed(1) + '" cy="' + py(p[b]).toFixed(1) + '" r="' + (i ? 2.5 : 3.5) +
          '" class="' + (i ? "ee-step" : "ee-start") + '"/>';
      }).join("");
      return '<svg class="ee-view" width="' + size + '" height="' + size + '"><text x="4" y="11">' + name +
        " (" + (span * 100).toFixed(1) + " cm)</text><polyline points=\"" + line + "\"/>" + dots + "</svg>";
    }
    var first = points[0], last = points[points.length - 1];
    var d = [0, 1, 2].map(function (i) { return ((last[i] - first[i]) * 1000).toFixed(1); });
    return '<h2>end-effector path</h2><div id="panel-ee">' + view(0, 1, "top x–y") + view(0, 2, "side x–z") +
      "</div><p>Δ = (" + d.join(", ") + ") mm over " + (points.length - 1) + " steps</p>";
  }

  function flightNote(id) {
    var notes = (record.stats.in_flight || []).filter(function (f) { return f.path[f.path.length - 1] === id; });
    return notes.map(function (f) {
      var what = f.kind === "expand" ? "simulating its candidate " + f.candidate :
        f.kind === "expand_all" ? "simulating all its candidates" : "evaluating it (a rollout)";
      return '<p class="inflight-note">an iteration was ' + what + " when it was dropped (" + f.why + ")</p>";
    }).join("");
  }

  function show(id) {
    var n = nodes[id];
    if (selected !== null) document.getElementById("node-" + selected).classList.remove("selected");
    selected = id;
    document.getElementById("node-" + id).classList.add("selected");
    panel.setAttribute("data-node", String(id));
    var onPath = record.executed.indexOf(id) >= 0;
    var thumb = (record.thumbnails || {})[String(id)];
    panel.innerHTML =
      "<h2>node " + id + (onPath ? " (executed)" : "") + "</h2>" +
      (thumb ? '<img id="panel-thumb" alt="agentview at this node" src="' + thumb + '">' : "") + "<table>" +
      row("N (visits)", n.visits) + row("Q", n.q) + row("Q_θ", n.value_est) + row("ψ (prior)", n.prior) +
      row("U", n.u) + row("Q term", n.q_term) + row("λ_V·Q_θ term", n.value_term) + row("score", n.score) +
      row("depth", n.depth) + row("steps", n.steps) + row("parent", n.parent) + row("candidate", n.edge) +
      row("created (s)", n.created) + row("success", n.success) + row("terminal", n.terminal) +
      row("pruned", !!n.pruned) + row("candidates", n.candidates) + "</table>" + flightNote(id) +
      "<h2>chunk</h2>" + chunkTable(n.chunk) + eePath((record.ee_paths || {})[String(id)]);
  }

  function replay() {
    var t = t0 + (t1 - t0) * Number(slider.value) / Number(slider.max);
    var shown = 0;
    nodes.forEach(function (n, i) {
      var hide = times[i] > t + 1e-12;
      if (!hide) shown++;
      document.getElementById("node-" + i).classList.toggle("hidden", hide);
      var e = document.getElementById("edge-" + i);
      if (e) e.classList.toggle("hidden", hide);
      var s = document.getElementById("star-" + i);
      if (s) s.classList.toggle("hidden", hide);
    });
    label.textContent = "t = " + t.toFixed(3) + " s, " + shown + "/" + nodes.length + " nodes";
    label.setAttribute("data-visible", String(shown));
  }

  svg.addEventListener("click", function (ev) {
    var target = ev.target;
    if (target && target.id && target.id.indexOf("node-") === 0) show(Number(target.id.slice(5)));
  });
  slider.addEventListener("input", replay);
  zoom.addEventListener("input", function () {
    var f = Number(zoom.value);
    svg.setAttribute("width", String(Number(svg.getAttribute("data-width")) * f));
    svg.setAttribute("height", String(Number(svg.getAttribute("data-height")) * f));
  });
  document.getElementById("play").addEventListener("click", function () {
    var v = 0;
    slider.value = "0";
    replay();
    var timer = setInterval(function () {
      v += Number(slider.max) / 100;
      slider.value = String(Math.min(v, Number(slider.max)));
      replay();
      if (v >= Number(slider.max)) clearInterval(timer);
    }, 40);
  });
  zoom.value = svg.getAttribute("data-zoom") || "1";  // small trees start zoomed in (page.initial_zoom)
  show(0);
  replay();
  // A link to a node: page.html#node=12 opens with node 12 selected, as a click on it would.
  var linked = /^#node=(\d+)$/.exec(window.location.hash);
  var circle = linked && document.getElementById("node-" + linked[1]);
  if (circle) circle.dispatchEvent(new MouseEvent("click", { bubbles: true }));
})();
