/* sysdiag report plots: SVG line plots drawn from the figure specs embedded in the page.
   Drag a box to zoom (figures of one group share the frequency axis), double-click to reset,
   the dB/linear switch redraws every magnitude plot. No network, no library. */
(function () {
  "use strict";
  var NS = "http://www.w3.org/2000/svg";
  var W = 760, ML = 70, MR = 14, MT = 24, MB = 40;
  var linear = false;
  var charts = [];

  function el(tag, attrs, parent, text) {
    var e = document.createElementNS(NS, tag);
    for (var k in attrs) { if (attrs[k] !== null && attrs[k] !== undefined) e.setAttribute(k, attrs[k]); }
    if (text !== undefined) e.textContent = text;
    if (parent) parent.appendChild(e);
    return e;
  }

  function fmt(v) {
    if (v === 0) return "0";
    var a = Math.abs(v);
    if (a >= 1e5 || a < 1e-3) return v.toExponential(1).replace("e+", "e");
    return String(parseFloat(v.toPrecision(4)));
  }

  function linTicks(lo, hi) {
    var span = hi - lo;
    if (!(span > 0) || !isFinite(span)) return [lo];
    var raw = span / 6, mag = Math.pow(10, Math.floor(Math.log10(raw)));
    var steps = [1, 2, 2.5, 5, 10], step = mag;
    for (var i = 0; i < steps.length; i++) { if (steps[i] * mag >= raw) { step = steps[i] * mag; break; } }
    var out = [], t = Math.ceil(lo / step) * step;
    for (; t <= hi + step * 1e-9; t += step) out.push(Math.abs(t) < step * 1e-9 ? 0 : t);
    return out;
  }

  function logTicks(lo, hi) {
    var out = [], d0 = Math.floor(Math.log10(lo)), d1 = Math.ceil(Math.log10(hi));
    var mult = d1 - d0 <= 2 ? [1, 2, 5] : [1];
    for (var d = d0; d <= d1; d++) {
      for (var m = 0; m < mult.length; m++) {
        var t = mult[m] * Math.pow(10, d);
        if (t >= lo * 0.999 && t <= hi * 1.001) out.push(t);
      }
    }
    return out;
  }

  function Chart(box, spec) {
    this.box = box; this.spec = spec; this.view = null;
    this.svg = el("svg", {"class": "plot", role: "img", "aria-label": spec.title}, box);
    this.svg.setAttribute("viewBox", "0 0 " + W + " " + spec.height);
    var self = this;
    this.svg.addEventListener("mousedown", function (ev) { self.down(ev); });
    this.svg.addEventListener("dblclick", function () { self.zoom(null, null, true); });
    charts.push(this);
  }

  Chart.prototype.yv = function (v) {
    if (v === null) return null;
    return this.spec.magnitude && linear ? Math.pow(10, v / 20) : v;
  };

  Chart.prototype.extent = function (xr) {
    var s = this.spec, x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    for (var i = 0; i < s.series.length; i++) {
      var ser = s.series[i];
      for (var k = 0; k < ser.x.length; k++) {
        var x = ser.x[k];
        if (x === null || (s.xlog && x <= 0)) continue;
        if (xr && (x < xr[0] || x > xr[1])) continue;
        var ys = [this.yv(ser.y[k])];
        if (ser.y2) ys.push(this.yv(ser.y2[k]));
        if (ser.kind === "stem") ys.push(0);
        for (var j = 0; j < ys.length; j++) {
          if (ys[j] === null || !isFinite(ys[j])) continue;
          if (ys[j] < y0) y0 = ys[j];
          if (ys[j] > y1) y1 = ys[j];
        }
        if (x < x0) x0 = x;
        if (x > x1) x1 = x;
      }
    }
    for (var h = 0; h < s.hlines.length; h++) {
      var at = this.yv(s.hlines[h].at);
      if (at < y0) y0 = at;
      if (at > y1) y1 = at;
    }
    if (!isFinite(x0)) { x0 = s.xlog ? 1 : 0; x1 = s.xlog ? 10 : 1; }
    if (!isFinite(y0)) { y0 = 0; y1 = 1; }
    if (x1 <= x0) x1 = s.xlog ? x0 * 10 : x0 + 1;
    if (y1 <= y0) { y0 -= 1; y1 += 1; }
    var pad = (y1 - y0) * 0.05;
    if (s.ylim && !xr) return [x0, x1, s.ylim[0], s.ylim[1]];
    return [x0, x1, y0 - pad, y1 + pad];
  };

  Chart.prototype.zoom = function (xr, yr, fromGroup) {
    var group = this.spec.group;
    if (fromGroup && group) {
      for (var i = 0; i < charts.length; i++) {
        if (charts[i].spec.group === group) charts[i].setView(xr, charts[i] === this ? yr : null);
      }
    } else {
      this.setView(xr, yr);
    }
  };

  Chart.prototype.setView = function (xr, yr) {
    if (!xr) { this.view = null; this.draw(); return; }
    var e = this.extent(xr);
    this.view = [xr[0], xr[1], yr ? yr[0] : e[2], yr ? yr[1] : e[3]];
    this.draw();
  };

  Chart.prototype.sx = function (x) {
    var v = this.cur, w = W - ML - MR;
    if (this.spec.xlog) return ML + w * (Math.log10(x) - Math.log10(v[0])) / (Math.log10(v[1]) - Math.log10(v[0]));
    return ML + w * (x - v[0]) / (v[1] - v[0]);
  };
  Chart.prototype.sy = function (y) {
    var v = this.cur, h = this.spec.height - MT - MB;
    return MT + h * (1 - (y - v[2]) / (v[3] - v[2]));
  };
  Chart.prototype.ix = function (px) {
    var v = this.cur, f = (px - ML) / (W - ML - MR);
    if (this.spec.xlog) return Math.pow(10, Math.log10(v[0]) + f * (Math.log10(v[1]) - Math.log10(v[0])));
    return v[0] + f * (v[1] - v[0]);
  };
  Chart.prototype.iy = function (py) {
    var v = this.cur, f = 1 - (py - MT) / (this.spec.height - MT - MB);
    return v[2] + f * (v[3] - v[2]);
  };

  Chart.prototype.draw = function () {
    var s = this.spec, svg = this.svg, H = s.height;
    while (svg.firstChild) svg.removeChild(svg.firstChild);
    this.cur = this.view || this.extent(null);
    var v = this.cur, self = this;
    var clip = "clip-" + s.id;
    var defs = el("defs", {}, svg);
    el("rect", {x: ML, y: MT, width: W - ML - MR, height: H - MT - MB}, el("clipPath", {id: clip}, defs));
    el("rect", {x: ML, y: MT, width: W - ML - MR, height: H - MT - MB, "class": "frame"}, svg);
    var xt = s.xlog ? logTicks(v[0], v[1]) : linTicks(v[0], v[1]);
    var yt = linTicks(v[2], v[3]);
    xt.forEach(function (t) {
      var x = self.sx(t);
      el("line", {x1: x, x2: x, y1: MT, y2: H - MB, "class": "grid"}, svg);
      el("text", {x: x, y: H - MB + 14, "class": "tick", "text-anchor": "middle"}, svg, fmt(t));
    });
    yt.forEach(function (t) {
      var y = self.sy(t);
      el("line", {x1: ML, x2: W - MR, y1: y, y2: y, "class": "grid"}, svg);
      el("text", {x: ML - 5, y: y + 4, "class": "tick", "text-anchor": "end"}, svg, fmt(t));
    });
    el("text", {x: ML, y: 15, "class": "ptitle"}, svg, s.title);
    el("text", {x: ML + (W - ML - MR) / 2, y: H - 6, "class": "label", "text-anchor": "middle"}, svg, s.xlabel);
    var yl = s.magnitude && linear ? s.ylabel_linear : s.ylabel;
    el("text", {x: 13, y: MT + (H - MT - MB) / 2, "class": "label", "text-anchor": "middle",
      transform: "rotate(-90 13 " + (MT + (H - MT - MB) / 2) + ")"}, svg, yl);
    var g = el("g", {"clip-path": "url(#" + clip + ")"}, svg);
    s.series.forEach(function (ser) { self.series(g, ser); });
    s.hlines.forEach(function (h) {
      var y = self.sy(self.yv(h.at));
      el("line", {x1: ML, x2: W - MR, y1: y, y2: y, stroke: h.color, "class": "limit"}, g);
      el("text", {x: ML + 4, y: y - 3, "class": "tick", "text-anchor": "start", fill: h.color}, g, h.label);
    });
    s.vlines.forEach(function (h) {
      var x = self.sx(h.at);
      el("line", {x1: x, x2: x, y1: MT, y2: H - MB, stroke: h.color, "class": "limit"}, g);
    });
    var lx = W - MR - 8, named = s.series.filter(function (q) { return q.name; });
    named.forEach(function (ser, n) {
      var y = MT + 14 + 14 * n;
      el("text", {x: lx, y: y, "class": "legend", "text-anchor": "end"}, svg, ser.name);
      el("rect", {x: lx + 2, y: y - 8, width: 6, height: 6, fill: ser.color, opacity: ser.kind === "band" ? 0.35 : 1}, svg);
    });
    this.sel = el("rect", {"class": "sel", x: 0, y: 0, width: 0, height: 0, visibility: "hidden"}, svg);
  };

  Chart.prototype.series = function (g, ser) {
    var self = this, xlog = this.spec.xlog, d = "", pen = false, k;
    function ok(x, y) { return x !== null && y !== null && isFinite(y) && (!xlog || x > 0); }
    if (ser.kind === "band") {
      var top = [], bot = [];
      for (k = 0; k < ser.x.length; k++) {
        var lo = this.yv(ser.y[k]), hi = this.yv(ser.y2[k]);
        if (!ok(ser.x[k], lo) || !ok(ser.x[k], hi)) continue;
        top.push(this.sx(ser.x[k]).toFixed(1) + "," + this.sy(hi).toFixed(1));
        bot.push(this.sx(ser.x[k]).toFixed(1) + "," + this.sy(lo).toFixed(1));
      }
      if (top.length) el("path", {d: "M" + top.join("L") + "L" + bot.reverse().join("L") + "Z", fill: ser.color, "class": "band"}, g);
      return;
    }
    if (ser.kind === "stem") {
      var y0 = this.sy(0);
      for (k = 0; k < ser.x.length; k++) {
        var yv = this.yv(ser.y[k]);
        if (!ok(ser.x[k], yv)) continue;
        var px = this.sx(ser.x[k]).toFixed(1);
        d += "M" + px + "," + y0.toFixed(1) + "V" + this.sy(yv).toFixed(1);
        el("circle", {cx: px, cy: this.sy(yv).toFixed(1), r: 2.2, fill: ser.color}, g);
      }
      el("path", {d: d, stroke: ser.color, "class": "stem"}, g);
      return;
    }
    for (k = 0; k < ser.x.length; k++) {
      var y = this.yv(ser.y[k]);
      if (!ok(ser.x[k], y)) { pen = false; continue; }
      d += (pen ? "L" : "M") + this.sx(ser.x[k]).toFixed(1) + "," + this.sy(y).toFixed(1);
      pen = true;
    }
    el("path", {d: d, stroke: ser.color, "class": ser.dash ? "line dash" : "line"}, g);
  };

  Chart.prototype.point = function (ev) {
    var r = this.svg.getBoundingClientRect(), k = W / r.width;
    return [(ev.clientX - r.left) * k, (ev.clientY - r.top) * (this.spec.height / r.height)];
  };

  Chart.prototype.down = function (ev) {
    ev.preventDefault();
    var self = this, p0 = this.point(ev), sel = this.sel;
    function move(e) {
      var p = self.point(e);
      sel.setAttribute("x", Math.min(p0[0], p[0])); sel.setAttribute("y", Math.min(p0[1], p[1]));
      sel.setAttribute("width", Math.abs(p[0] - p0[0])); sel.setAttribute("height", Math.abs(p[1] - p0[1]));
      sel.setAttribute("visibility", "visible");
    }
    function up(e) {
      window.removeEventListener("mousemove", move);
      window.removeEventListener("mouseup", up);
      var p = self.point(e);
      sel.setAttribute("visibility", "hidden");
      if (Math.abs(p[0] - p0[0]) < 5) return;
      var xr = [self.ix(Math.min(p0[0], p[0])), self.ix(Math.max(p0[0], p[0]))];
      var yr = Math.abs(p[1] - p0[1]) < 5 ? null : [self.iy(Math.max(p0[1], p[1])), self.iy(Math.min(p0[1], p[1]))];
      self.zoom(xr, yr, true);
    }
    window.addEventListener("mousemove", move);
    window.addEventListener("mouseup", up);
  };

  function setLinear(on) {
    linear = on;
    charts.forEach(function (c) { if (c.spec.magnitude) { c.view = null; c.draw(); } });
    var buttons = document.querySelectorAll("button.magswitch");
    for (var i = 0; i < buttons.length; i++) buttons[i].textContent = on ? "show dB" : "show linear";
  }

  function init() {
    var boxes = document.querySelectorAll("div.figure[data-spec]");
    for (var i = 0; i < boxes.length; i++) {
      var node = document.getElementById(boxes[i].getAttribute("data-spec"));
      new Chart(boxes[i], JSON.parse(node.textContent)).draw();
    }
    var buttons = document.querySelectorAll("button.magswitch");
    for (var j = 0; j < buttons.length; j++) buttons[j].addEventListener("click", function () { setLinear(!linear); });
    document.documentElement.setAttribute("data-plots", String(charts.length));
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init);
  else init();
})();
