/* scrbench report: a run page's error curves and trajectory, drawn as SVG from the page's data
   (report/browser_plots.py says why they are not matplotlib files). No dependencies, nothing loaded. */
"use strict";
(function () {
  const NS = "http://www.w3.org/2000/svg";
  const FONT = 11;

  function el(name, attrs, parent, text) {
    const node = document.createElementNS(NS, name);
    Object.keys(attrs).forEach(function (k) { node.setAttribute(k, attrs[k]); });
    if (text !== undefined) { node.textContent = text; }
    if (parent) { parent.appendChild(node); }
    return node;
  }

  /* A number as a tick label prints it: at most 3 significant digits, no trailing zeros. */
  function label(v) { return String(Number(v.toPrecision(3))); }

  /* 1-2-5 ticks per decade between lo and hi (1 and 10 alone over many decades). */
  function logTicks(lo, hi) {
    const ticks = [];
    const decades = Math.log10(hi / lo);
    const mantissas = decades > 4 ? [1] : (decades > 2 ? [1, 10 / 3] : [1, 2, 5]);
    for (let e = Math.floor(Math.log10(lo)); e <= Math.ceil(Math.log10(hi)); e += 1) {
      mantissas.forEach(function (m) {
        const v = Number((m * Math.pow(10, e)).toPrecision(1));
        if (v >= lo && v <= hi) { ticks.push(v); }
      });
    }
    return ticks;
  }

  /* About n evenly spaced round ticks between lo and hi. */
  function linearTicks(lo, hi, n) {
    const raw = (hi - lo) / n;
    const power = Math.pow(10, Math.floor(Math.log10(raw)));
    const step = [1, 2, 5, 10].map(function (m) { return m * power; }).find(function (s) { return s >= raw; });
    const ticks = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9 * step; v += step) { ticks.push(Number(v.toPrecision(6))); }
    return ticks;
  }

  /* A frame with ticks and labels; returns the data -> pixel maps. */
  function frame(svg, box, xr, yr, xlog, xTicks, yTicks, xLabel, yLabel) {
    const lx = xlog ? Math.log10 : function (v) { return v; };
    const sx = function (v) { return box.x + (lx(v) - lx(xr[0])) / (lx(xr[1]) - lx(xr[0])) * box.w; };
    const sy = function (v) { return box.y + box.h - (v - yr[0]) / (yr[1] - yr[0]) * box.h; };
    const grid = el("g", { class: "grid", stroke: "#d9d9d9", "stroke-width": 0.6 }, svg);
    const text = el("g", { "font-size": FONT, fill: "#333" }, svg);
    xTicks.forEach(function (t) {
      el("line", { x1: sx(t), x2: sx(t), y1: box.y, y2: box.y + box.h }, grid);
      el("text", { x: sx(t), y: box.y + box.h + FONT + 3, "text-anchor": "middle" }, text, label(t));
    });
    yTicks.forEach(function (t) {
      el("line", { x1: box.x, x2: box.x + box.w, y1: sy(t), y2: sy(t) }, grid);
      el("text", { x: box.x - 4, y: sy(t) + FONT / 3, "text-anchor": "end" }, text, label(t));
    });
    el("rect", { x: box.x, y: box.y, width: box.w, height: box.h, fill: "none", stroke: "#555" }, svg);
    el("text", { x: box.x + box.w / 2, y: box.y + box.h + 2 * FONT + 8, "text-anchor": "middle" }, text, xLabel);
    el("text", { transform: "translate(" + (box.x - 36) + "," + (box.y + box.h / 2) + ") rotate(-90)",
                 "text-anchor": "middle" }, text, yLabel);
    return { sx: sx, sy: sy };
  }

  function drawCdf(figure, data) {
    const svg = el("svg", { viewBox: "0 0 680 300", width: 680, height: 300, class: "jsplot-svg" });
    data.panels.forEach(function (panel, k) {
      const box = { x: 60 + k * 340, y: 12, w: 270, h: 230 };
      const positive = panel.x.filter(function (v) { return v > 0; });
      const lo = Math.min(positive.length ? Math.min.apply(null, positive) : data.threshold, data.threshold) / 1.5;
      const hi = Math.max(positive.length ? Math.max.apply(null, positive) : data.threshold, data.threshold) * 1.5;
      const m = frame(svg, box, [lo, hi], [0, 100], true, logTicks(lo, hi), [0, 25, 50, 75, 100],
                      panel.what + " (" + panel.unit + ", log scale)", "queries below x (%)");
      el("line", { x1: m.sx(data.threshold), x2: m.sx(data.threshold), y1: box.y, y2: box.y + box.h,
                   stroke: "#666", "stroke-dasharray": "2 3", class: "threshold" }, svg);
      el("line", { x1: box.x, x2: box.x + box.w, y1: m.sy(50), y2: m.sy(50), stroke: "#999",
                   "stroke-dasharray": "2 3" }, svg);
      const points = [];
      panel.x.forEach(function (x, i) {
        const px = m.sx(Math.max(x, lo));
        points.push(px + "," + m.sy(panel.y[i]), px + "," + m.sy(panel.y[i + 1]));
        if (i + 1 < panel.x.length) { points.push(m.sx(Math.max(panel.x[i + 1], lo)) + "," + m.sy(panel.y[i + 1])); }
      });
      el("polyline", { points: points.join(" "), fill: "none", stroke: "#1f77b4", "stroke-width": 1.7,
                       class: "curve" }, svg);
      if (panel.median !== null && panel.median > 0) {
        el("circle", { cx: m.sx(Math.max(panel.median, lo)), cy: m.sy(50), r: 3.5, fill: "#1f77b4", stroke: "white",
                       class: "median" }, svg);
      }
    });
    figure.prepend(svg);
  }

  function colourIndex(t, scale, levels) {
    const f = (Math.log(t) - Math.log(scale[0])) / (Math.log(scale[1]) - Math.log(scale[0]));
    return Math.min(levels - 1, Math.max(0, Math.floor(f * levels)));
  }

  function drawTrajectory(figure, data) {
    const where = window.scrbenchPositions && window.scrbenchPositions[data.positions];
    if (!where) {
      const note = document.createElement("p");
      note.className = "note";
      note.textContent = "The query positions of this trajectory (data/positions-" + data.positions + ".js) did not load.";
      figure.prepend(note);
      return;
    }
    const svg = el("svg", { viewBox: "0 0 680 520", width: 680, height: 520, class: "jsplot-svg" });
    const idx = where.x.map(function (_, i) { return i; }).filter(function (i) { return where.x[i] !== null; });
    const xs = idx.map(function (i) { return where.x[i]; }), ys = idx.map(function (i) { return where.y[i]; });
    let x0 = Math.min.apply(null, xs) - 0.05, x1 = Math.max.apply(null, xs) + 0.05;
    let y0 = Math.min.apply(null, ys) - 0.05, y1 = Math.max.apply(null, ys) + 0.05;
    const box = { x: 60, y: 12, w: 500, h: 450 };
    // one metre is as long across as up: the shorter side's range widens to the box's shape
    const perPixel = Math.max((x1 - x0) / box.w, (y1 - y0) / box.h);
    const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
    x0 = cx - perPixel * box.w / 2; x1 = cx + perPixel * box.w / 2;
    y0 = cy - perPixel * box.h / 2; y1 = cy + perPixel * box.h / 2;
    const m = frame(svg, box, [x0, x1], [y0, y1], false, linearTicks(x0, x1, 6), linearTicks(y0, y1, 6),
                    "first main axis of the query positions (m)", "second main axis (m)");
    el("polyline", { points: idx.map(function (i) { return m.sx(where.x[i]) + "," + m.sy(where.y[i]); }).join(" "),
                     fill: "none", stroke: "#c7c7c7", "stroke-width": 1 }, svg);
    const dots = el("g", { class: "queries", stroke: "#4d4d4d", "stroke-width": 0.3 }, svg);
    const crosses = el("g", { class: "failures" }, svg);  // on top: a failure is never hidden under a point
    let failed = 0;
    idx.forEach(function (i) {
      const t = data.t_cm[i], px = m.sx(where.x[i]), py = m.sy(where.y[i]);
      let mark;
      if (t === null) {
        failed += 1;
        mark = el("path", { d: "M" + (px - 3.5) + "," + (py - 3.5) + "l7,7m0,-7l-7,7", stroke: "black",
                            "stroke-width": 1.3, class: "failed" }, crosses);
      } else {
        const colour = data.scale ? data.palette[colourIndex(Math.max(t, data.scale[0]), data.scale, data.palette.length)]
          : data.palette[0];
        mark = el("circle", { cx: px, cy: py, r: 3.2, fill: colour, class: "query" }, dots);
      }
      el("title", {}, mark, where.frames[i] + ": " + (t === null ? "failed" : label(t) + " cm"));
    });
    if (idx.length) {
      const px = m.sx(where.x[idx[0]]), py = m.sy(where.y[idx[0]]);
      el("path", { d: "M" + px + "," + (py - 6) + "l5,9h-10z", fill: "#4d4d4d", class: "first" }, svg);
    }
    const legend = el("g", { "font-size": FONT, fill: "#333" }, svg);
    el("text", { x: box.x + box.w - 6, y: box.y + 16, "text-anchor": "end" }, legend,
       "▲ first query" + (failed ? "   × failed (" + failed + ")" : ""));
    if (data.scale) {
      const bar = { x: box.x + box.w + 22, y: box.y, w: 14, h: box.h };
      const levels = data.palette.length;
      data.palette.forEach(function (colour, k) {
        el("rect", { x: bar.x, y: bar.y + bar.h * (1 - (k + 1) / levels), width: bar.w, height: bar.h / levels + 0.5,
                     fill: colour }, svg);
      });
      el("rect", { x: bar.x, y: bar.y, width: bar.w, height: bar.h, fill: "none", stroke: "#555" }, svg);
      const lo = data.scale[0], hi = data.scale[1];
      logTicks(lo, hi).forEach(function (t) {
        const py = bar.y + bar.h * (1 - Math.log(t / lo) / Math.log(hi / lo));
        el("text", { x: bar.x + bar.w + 4, y: py + FONT / 3 }, legend, label(t));
      });
      el("text", { transform: "translate(" + (bar.x + bar.w + 48) + "," + (bar.y + bar.h / 2) + ") rotate(-90)",
                   "text-anchor": "middle" }, legend, "translation error (cm, log scale)");
    }
    figure.prepend(svg);
  }

  const DRAW = { cdf: drawCdf, trajectory: drawTrajectory };
  document.querySelectorAll("figure[data-plot]").forEach(function (figure) {
    const source = figure.querySelector("script.plot-data");
    const draw = DRAW[figure.dataset.plot];
    if (source && draw) { draw(figure, JSON.parse(source.textContent)); }
  });
}());
