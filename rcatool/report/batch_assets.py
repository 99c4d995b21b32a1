"""The batch overview page's inline style sheet and script (no external resource: it opens offline).

The script renders the unit table from the page's JSON block one page of
:data:`PAGE_ROWS` rows at a time: sort by a column, filter by status, valve,
cause, partition value or data-quality note, and search the text. It
touches nothing but the table, the filter controls and the counter, and
sets ``window.rcatoolTable`` (``{rendered_ms, visible, matching}``) after
each render, for tests and benchmarks.
"""

from __future__ import annotations

from rcatool.report.palette import CAUSE_COLOURS, cause_colour

__all__ = ["CSS", "SCRIPT", "PAGE_ROWS", "CSP"]

#: Table rows rendered at a time.
PAGE_ROWS = 100

#: The page's Content-Security-Policy: nothing may be fetched; only the inline style and script run.
CSP = ("default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
       "img-src data:; base-uri 'none'; form-action 'none'")

CSS = """
:root{--fg:#1f2428;--muted:#5f6b75;--line:#dde2e6;--bg2:#f5f7f8}
*{box-sizing:border-box}
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:var(--fg);
background:#fff;font-size:15px;line-height:1.4}
header{background:#1f2d3a;color:#fff;padding:14px 28px}
header h1{margin:0;font-size:1.35em;font-weight:600}
header .meta{color:#c5d0da;font-size:.85em;margin-top:3px}
header a{color:#9fd0ff}
main{padding:6px 28px 40px;max-width:1500px}
h2{font-size:1.12em;margin:26px 0 8px;border-bottom:2px solid var(--line);padding-bottom:4px}
h2 .count{color:var(--muted);font-weight:400;font-size:.9em}
.counts{display:flex;flex-wrap:wrap;gap:10px;margin:14px 0 2px}
.counts span{background:var(--bg2);border-radius:6px;padding:6px 12px;font-size:.92em}
.counts b{font-size:1.2em;margin-right:4px}
.counts .c-faulty{border-left:5px solid #c0392b}.counts .c-error{border-left:5px solid #3d3d3d}
.counts .c-undetermined{border-left:5px solid #d4c200}
.counts .c-healthy{border-left:5px solid #8fb59a}
.counts .c-work{border-left:5px solid #c0392b;background:#fdecea}
small,.small{color:var(--muted);font-size:.84em}
table{border-collapse:collapse;width:100%;font-size:.9em}
th,td{border-bottom:1px solid var(--line);padding:5px 7px;text-align:left;vertical-align:top}
th{background:var(--bg2);font-weight:600;white-space:nowrap}
#worklist td.valve{border-left:5px solid #c0392b}
#worklist tr td{background:#fffafa}#worklist td.nw{white-space:nowrap}
.ok{background:#eef6f0;border-left:5px solid #8fb59a;padding:8px 12px}
i.sw,.legend i{display:inline-block;width:12px;height:12px;border-radius:2px;margin-right:5px;
vertical-align:-1px;border:1px solid rgba(0,0,0,.15)}
.legend{display:flex;flex-wrap:wrap;gap:6px 16px;font-size:.85em;margin:6px 0}
.legend small{color:var(--muted)}
.sw-nodata{background:repeating-linear-gradient(45deg,#fff 0 3px,#c8cdd2 3px 5px)}
.sw-carried{background:repeating-linear-gradient(45deg,#fff 0 3px,#888 3px 6px)}
#timeline{border:1px solid var(--line);border-radius:6px;padding:6px 6px 2px;background:#fff}
#timeline svg{display:block}
#timeline .vlabel{font-size:13px;font-weight:600;fill:#1f2428}
#timeline .vsub{font-size:10px;fill:#6b7680;text-anchor:end}
#timeline .tick{font-size:10.5px;fill:#4a535c}
#timeline .axis{stroke:#8a939c;stroke-width:1}
#timeline .grid{stroke:#e6e9ec;stroke-width:1}
#timeline .barlabel{font-size:11px;fill:#fff;font-weight:600;pointer-events:none;
paint-order:stroke;stroke:rgba(0,0,0,.35);stroke-width:2px}
#timeline .repair{fill:#1f2428}
.legend i.sw-repair{width:4px;background:#1f2428}
#timeline .trend{fill:none;stroke:#fff;stroke-width:1.6;stroke-opacity:.9}
#timeline a.cell:hover rect,#timeline a:hover .episode rect{stroke:#000;stroke-width:1.2}
.axis-note{color:var(--muted);font-size:.85em;margin:4px 0}
.controls{display:flex;flex-wrap:wrap;gap:8px 14px;align-items:center;margin:8px 0;
font-size:.9em}
.controls select,.controls input{font:inherit;padding:3px 6px;border:1px solid #c3cad0;
border-radius:4px}
.controls input[type=search]{min-width:16em}
.seg button{font:inherit;border:1px solid #c3cad0;background:#fff;padding:3px 10px;
margin-right:-1px;cursor:pointer}
.seg button:first-child{border-radius:4px 0 0 4px}.seg button:last-child{border-radius:0 4px 4px 0}
.seg button.on{background:#1f2d3a;color:#fff;border-color:#1f2d3a}
button.note-filter,#note-chip button,.pager button{font:inherit;font-size:.85em;cursor:pointer;
border:1px solid #c3cad0;background:#fff;border-radius:4px;padding:1px 8px}
#note-chip{background:#fff6d6;border-radius:4px;padding:2px 8px}
#units th[data-sort]{cursor:pointer}
#units th[data-sort]:after{content:" \\2195";color:#aab}
#units th.asc:after{content:" \\2191";color:#333}#units th.desc:after{content:" \\2193";color:#333}
#units td.input{font-family:ui-monospace,SFMono-Regular,Menlo,monospace;font-size:.88em;
word-break:break-all}
#units tr td:first-child{border-left:4px solid transparent}
#units tr.faulty td:first-child{border-left-color:#c0392b}
#units tr.error td:first-child{border-left-color:#3d3d3d}
#units tr.undetermined td:first-child{border-left-color:#d4c200}
#units tr.healthy td:first-child{border-left-color:#8fb59a}
.st{font-weight:600}.st-faulty{color:#b03a2e}.st-error{color:#3d3d3d}
.st-undetermined{color:#8a7d00}.st-healthy{color:#2e7d4a}
.pager{display:flex;gap:10px;align-items:center;margin:8px 0;font-size:.9em}
ul.notes,ul.errors{padding-left:1.2em}
ul.notes li{margin-bottom:8px}.note-text{margin:2px 0}
ul.errors .kind{background:#eee;border-radius:3px;padding:0 5px;font-size:.85em}
details summary{cursor:pointer;color:var(--muted);font-size:.85em}
code{font-size:.9em}
"""

_CAUSE_JS = "{" + ",".join(f'"{c}":"{col}"' for c, col in CAUSE_COLOURS.items()) + "}"

SCRIPT = """
(function () {
"use strict";
var D = JSON.parse(document.getElementById("batch-data").textContent);
var U = D.units, V = D.valves, K = D.parts;
var PAGE = %(page)d;
var CAUSE = %(causes)s, UNKNOWN = "%(unknown)s";
var RANK = {faulty: 0, error: 1, undetermined: 2, healthy: 3};
var S = {status: "", valve: "", cause: "", part: {}, note: -1, q: "", sort: "status", dir: 1,
         page: 0};
function esc(s) {
  return String(s == null ? "" : s).replace(/[&<>"']/g, function (c) {
    return {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c];
  });
}
function ptext(u) {
  var out = [];
  for (var i = 0; i < K.length; i++) if (u[1][i]) out.push(K[i] + "=" + u[1][i]);
  return out.join("/");
}
var HAY = U.map(function (u) {
  var t = [u[0], ptext(u), u[8], u[9], u[5]];
  u[10].forEach(function (v) { if (v) t.push(v[0], v[1]); });
  return t.join(" ").toLowerCase();
});
function valves() {
  if (!S.valve) return V.map(function (_, i) { return i; });
  return [V.indexOf(S.valve)];
}
function keep(u, i) {
  var vs = valves(), j;
  if (S.note >= 0 && u[7].indexOf(S.note) < 0) return false;
  for (var k in S.part) if (S.part[k] && u[1][K.indexOf(k)] !== S.part[k]) return false;
  if (S.status) {
    if (S.status === "error" || !S.valve) { if (u[5] !== S.status) return false; }
    else { var v = u[10][vs[0]]; if (!v || v[0] !== S.status) return false; }
  }
  if (S.cause) {
    var hit = false;
    for (j = 0; j < vs.length; j++) { var w = u[10][vs[j]]; if (w && w[1] === S.cause) hit = true; }
    if (!hit) return false;
  }
  if (S.q && HAY[i].indexOf(S.q) < 0) return false;
  return true;
}
function when(u) { return u[4] == null ? 1e300 : u[4]; }
function vrank(u, j) { var v = u[10][j]; return v ? RANK[v[0]] * 10 + (v[1] ? 0 : 1) : 99; }
function cmp(a, b) {
  var ua = U[a], ub = U[b], r = 0;
  if (S.sort === "input") r = ua[0] < ub[0] ? -1 : ua[0] > ub[0] ? 1 : (ua[2] || 0) - (ub[2] || 0);
  else if (S.sort === "when") r = when(ua) - when(ub);
  else if (S.sort === "status") r = RANK[ua[5]] - RANK[ub[5]];
  else if (S.sort === "notes") r = ub[7].length - ua[7].length;
  else r = vrank(ua, +S.sort) - vrank(ub, +S.sort);
  if (r === 0 && S.sort !== "when") r = when(ua) - when(ub);
  if (r === 0) r = a - b;
  return r * S.dir;
}
function verdict(v) {
  if (!v) return "";
  var h = '<span class="st st-' + esc(v[0]) + '">' + esc(v[0]) + "</span>";
  if (v[1]) {
    h += ' <i class="sw" style="background:' + (CAUSE[v[1]] || UNKNOWN) + '"></i>' + esc(v[1]);
  }
  if (v[2]) h += " " + esc(v[2]);
  if (v[3] != null) h += ' <small>conf ' + v[3].toFixed(2) + "</small>";
  if (v[4]) h += ' <small>' + v[4] + " episode" + (v[4] > 1 ? "s" : "") + "</small>";
  return h;
}
function row(i) {
  var u = U[i], c = [];
  var win = u[2] == null ? "" : ' <small>window #' + u[2] + "</small>";
  c.push('<td class="input">' + esc(u[0]) + win + "</td>");
  c.push("<td>" + esc(ptext(u)) + "</td>");
  c.push("<td><small>" + esc(u[3]) + "</small></td>");
  if (u[5] === "error" && !u[10].some(function (v) { return v; })) {
    c.push('<td colspan="' + V.length + '"><span class="st st-error">error</span> <small>' +
           esc(u[9]) + "</small>: " + esc(u[8]) + "</td>");
  } else {
    for (var j = 0; j < V.length; j++) c.push("<td>" + verdict(u[10][j]) + "</td>");
  }
  var n = u[7].length;
  c.push("<td>" + (n ? '<small>' + n + " note" + (n > 1 ? "s" : "") + " (#" +
         u[7].map(function (k) { return k + 1; }).join(", #") + ")</small>" : "") + "</td>");
  c.push("<td>" + (u[6] ? '<a href="' + esc(encodeURI(u[6])) + '">report</a>' : "") + "</td>");
  return '<tr class="' + esc(u[5]) + '">' + c.join("") + "</tr>";
}
var tbody = document.querySelector("#units tbody");
var counter = document.getElementById("table-count");
var pageInfo = document.getElementById("page-info");
function render() {
  var t0 = performance.now();
  var idx = [];
  for (var i = 0; i < U.length; i++) if (keep(U[i], i)) idx.push(i);
  idx.sort(cmp);
  var pages = Math.max(1, Math.ceil(idx.length / PAGE));
  if (S.page >= pages) S.page = pages - 1;
  var a = S.page * PAGE, b = Math.min(idx.length, a + PAGE);
  var html = [];
  for (var k = a; k < b; k++) html.push(row(idx[k]));
  tbody.innerHTML = html.join("");
  counter.textContent = idx.length ? "Showing " + (a + 1) + "–" + b + " of " + idx.length +
    " matching unit" + (idx.length > 1 ? "s" : "") + " (" + U.length + " in the batch)"
    : "No unit matches (" + U.length + " in the batch)";
  pageInfo.textContent = "page " + (S.page + 1) + " of " + pages;
  document.getElementById("prev").disabled = S.page === 0;
  document.getElementById("next").disabled = S.page >= pages - 1;
  document.querySelectorAll("#units th[data-sort]").forEach(function (th) {
    th.classList.toggle("asc", th.dataset.sort === S.sort && S.dir === 1);
    th.classList.toggle("desc", th.dataset.sort === S.sort && S.dir === -1);
  });
  var chip = document.getElementById("note-chip");
  chip.hidden = S.note < 0;
  if (S.note >= 0) document.getElementById("note-chip-text").textContent = "note #" + (S.note + 1);
  window.rcatoolTable = {rendered_ms: performance.now() - t0, visible: b - a,
                         matching: idx.length, since_navigation_ms: performance.now()};
}
function fill(sel, values, label) {
  var h = '<option value="">' + esc(label) + "</option>";
  values.forEach(function (v) { h += '<option value="' + esc(v) + '">' + esc(v) + "</option>"; });
  sel.innerHTML = h;
}
fill(document.getElementById("f-valve"), V, "any valve");
fill(document.getElementById("f-cause"), D.causes, "any cause");
var pbox = document.getElementById("f-parts");
K.forEach(function (k) {
  if (!D.partValues[k]) return;
  var s = document.createElement("select");
  s.dataset.key = k;
  s.setAttribute("aria-label", "partition " + k);
  fill(s, D.partValues[k], "any " + k);
  s.addEventListener("change", function () { S.part[k] = s.value; S.page = 0; render(); });
  pbox.appendChild(s);
});
document.querySelectorAll("#f-status button").forEach(function (b) {
  b.addEventListener("click", function () {
    S.status = b.dataset.status; S.page = 0;
    document.querySelectorAll("#f-status button").forEach(function (x) {
      x.classList.toggle("on", x === b);
    });
    render();
  });
});
document.getElementById("f-valve").addEventListener("change", function (e) {
  S.valve = e.target.value; S.page = 0; render();
});
document.getElementById("f-cause").addEventListener("change", function (e) {
  S.cause = e.target.value; S.page = 0; render();
});
var timer = null;
document.getElementById("f-q").addEventListener("input", function (e) {
  clearTimeout(timer);
  timer = setTimeout(function () {
    S.q = e.target.value.trim().toLowerCase(); S.page = 0; render();
  }, 120);
});
document.querySelectorAll("#units th[data-sort]").forEach(function (th) {
  th.addEventListener("click", function () {
    if (S.sort === th.dataset.sort) S.dir = -S.dir; else { S.sort = th.dataset.sort; S.dir = 1; }
    render();
  });
});
document.querySelectorAll("button.note-filter").forEach(function (b) {
  b.addEventListener("click", function () {
    S.note = +b.dataset.note; S.page = 0; render();
    document.getElementById("units-section").scrollIntoView();
  });
});
document.getElementById("note-clear").addEventListener("click", function () {
  S.note = -1; S.page = 0; render();
});
document.getElementById("prev").addEventListener("click", function () { S.page--; render(); });
document.getElementById("next").addEventListener("click", function () { S.page++; render(); });
document.getElementById("table-js").hidden = false;
render();
})();
""" % {"page": PAGE_ROWS, "causes": _CAUSE_JS, "unknown": cause_colour(None)}
