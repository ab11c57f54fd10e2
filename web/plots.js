// @ts-check
/**
 * Line plots on a canvas: scrolling strip charts of the telemetry (the last N seconds of robot
 * time, decimated to min/max per pixel column) and fixed plots of a recording (the step
 * response).
 * @module
 */

import { niceFloor } from './viewport.js';

/** @typedef {import('./telemetry.js').TelemetryBuffer} TelemetryBuffer */
/** @typedef {import('./telemetry.js').Column} Column */

/**
 * @typedef {object} Series
 * @property {string} label
 * @property {string} colour
 * @property {boolean} [dashed]
 */

/**
 * @typedef {object} ChartData
 * @property {number} x0 left edge, s
 * @property {number} x1 right edge, s
 * @property {Array<Series & {xs: ArrayLike<number>, ys: ArrayLike<number>, from: number, to: number}>} lines samples [from, to)
 * @property {string} unit
 * @property {(x: number) => string} xLabel
 * @property {number} minSpan the y axis shows at least this range
 * @property {Array<{x: number, label: string}>} [markers] vertical lines
 */

const PAD = { left: 44, right: 8, top: 16, bottom: 16 };
const FONT = '11px system-ui, sans-serif';

/**
 * @param {HTMLCanvasElement} canvas
 */
function fitCanvas(canvas) {
  const dpr = globalThis.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(canvas.clientWidth)), h = Math.max(1, Math.round(canvas.clientHeight));
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  const ctx = /** @type {CanvasRenderingContext2D} */ (canvas.getContext('2d'));
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return { ctx, w, h };
}

/**
 * The y range of the data, padded, at least `minSpan` wide and holding 0.
 * @param {ChartData['lines']} lines
 * @param {number} minSpan
 */
export function yRange(lines, minSpan) {
  let lo = 0, hi = 0;
  for (const l of lines) {
    for (let i = l.from; i < l.to; i++) {
      const v = l.ys[i];
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
  }
  const span = Math.max(hi - lo, minSpan);
  const mid = (hi + lo) / 2;
  const half = (span / 2) * 1.1;
  return { lo: Math.min(lo, mid - half), hi: Math.max(hi, mid + half) };
}

/**
 * @param {HTMLCanvasElement} canvas
 * @param {ChartData} data
 */
export function drawChart(canvas, data) {
  const { ctx, w, h } = fitCanvas(canvas);
  ctx.fillStyle = '#fff';
  ctx.fillRect(0, 0, w, h);
  const plotW = w - PAD.left - PAD.right, plotH = h - PAD.top - PAD.bottom;
  const { lo, hi } = yRange(data.lines, data.minSpan);
  const X = (/** @type {number} */ x) => PAD.left + ((x - data.x0) / (data.x1 - data.x0)) * plotW;
  const Y = (/** @type {number} */ y) => PAD.top + (1 - (y - lo) / (hi - lo)) * plotH;

  // Axes and ticks.
  ctx.font = FONT;
  ctx.strokeStyle = '#e3e6eb';
  ctx.fillStyle = '#5a6270';
  ctx.lineWidth = 1;
  const yStep = niceFloor((hi - lo) / 3);
  ctx.textAlign = 'right';
  ctx.textBaseline = 'middle';
  ctx.beginPath();
  for (let y = Math.ceil(lo / yStep) * yStep; y <= hi; y += yStep) {
    const sy = Math.round(Y(y)) + 0.5;
    ctx.moveTo(PAD.left, sy);
    ctx.lineTo(w - PAD.right, sy);
    ctx.fillText(formatTick(y, yStep), PAD.left - 4, sy);
  }
  const xStep = niceFloor((data.x1 - data.x0) / 4);
  ctx.textAlign = 'center';
  ctx.textBaseline = 'top';
  for (let x = Math.ceil(data.x0 / xStep) * xStep; x <= data.x1 + 1e-9; x += xStep) {
    const sx = Math.round(X(x)) + 0.5;
    ctx.moveTo(sx, PAD.top);
    ctx.lineTo(sx, PAD.top + plotH);
    ctx.fillText(data.xLabel(x), sx, PAD.top + plotH + 2);
  }
  ctx.stroke();
  ctx.strokeStyle = '#9aa2ad';
  ctx.strokeRect(PAD.left + 0.5, PAD.top + 0.5, plotW, plotH);

  // Markers.
  for (const m of data.markers ?? []) {
    ctx.strokeStyle = '#8a5cc4';
    ctx.setLineDash([3, 3]);
    ctx.beginPath();
    ctx.moveTo(X(m.x), PAD.top);
    ctx.lineTo(X(m.x), PAD.top + plotH);
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.fillStyle = '#8a5cc4';
    ctx.textAlign = 'left';
    ctx.fillText(m.label, X(m.x) + 2, PAD.top + 2);
  }

  // Lines, clipped to the plot.
  ctx.save();
  ctx.beginPath();
  ctx.rect(PAD.left, PAD.top, plotW, plotH);
  ctx.clip();
  for (const l of data.lines) drawLine(ctx, l, X, Y, plotW);
  ctx.restore();

  // Unit and legend.
  ctx.textAlign = 'left';
  ctx.textBaseline = 'top';
  ctx.fillStyle = '#5a6270';
  ctx.fillText(data.unit, 4, 0);
  let lx = Math.max(PAD.left, 10 + ctx.measureText(data.unit).width);
  for (const l of data.lines) {
    ctx.fillStyle = l.colour;
    ctx.fillRect(lx, 4, 12, 3);
    ctx.fillStyle = '#333a45';
    ctx.fillText(l.label, lx + 15, 0);
    lx += 22 + ctx.measureText(l.label).width;
  }
}

/**
 * Draws samples [from, to); with more samples than pixel columns, the min and max of each column.
 * @param {CanvasRenderingContext2D} ctx
 * @param {ChartData['lines'][number]} l
 * @param {(x: number) => number} X
 * @param {(y: number) => number} Y
 * @param {number} plotW
 */
function drawLine(ctx, l, X, Y, plotW) {
  ctx.strokeStyle = l.colour;
  ctx.lineWidth = 1.5;
  ctx.setLineDash(l.dashed ? [5, 3] : []);
  ctx.beginPath();
  const n = l.to - l.from;
  if (n <= 2 * plotW) {
    for (let i = l.from; i < l.to; i++) {
      if (i === l.from) ctx.moveTo(X(l.xs[i]), Y(l.ys[i]));
      else ctx.lineTo(X(l.xs[i]), Y(l.ys[i]));
    }
  } else {
    let column = -1, min = 0, max = 0, first = true;
    const flush = () => {
      if (column < 0) return;
      if (first) { ctx.moveTo(column, Y(min)); first = false; } else ctx.lineTo(column, Y(min));
      ctx.lineTo(column, Y(max));
    };
    for (let i = l.from; i < l.to; i++) {
      const c = Math.round(X(l.xs[i]));
      const v = l.ys[i];
      if (c !== column) { flush(); column = c; min = v; max = v; }
      else { if (v < min) min = v; if (v > max) max = v; }
    }
    flush();
  }
  ctx.stroke();
  ctx.setLineDash([]);
}

/**
 * @param {number} v
 * @param {number} step
 */
function formatTick(v, step) {
  const digits = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
  return (Math.abs(v) < step / 1e6 ? 0 : v).toFixed(digits);
}

/**
 * A strip chart of telemetry columns over the last `windowS` seconds of robot time.
 */
export class StripChart {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {{unit: string, minSpan: number, series: Array<Series & {column: Column}>}} spec
   */
  constructor(canvas, spec) {
    this.canvas = canvas;
    this.spec = spec;
  }

  /**
   * @param {TelemetryBuffer} buffer
   * @param {number} windowS
   */
  render(buffer, windowS) {
    const latest = buffer.latestTime() ?? 0;
    const x0 = latest - windowS;
    const from = buffer.firstIndexAtOrAfter(x0);
    // Views of the ring in time order: the columns are copied only for the window shown.
    const n = buffer.length - from;
    const xs = new Float64Array(n);
    for (let k = 0; k < n; k++) xs[k] = buffer.get('t', from + k);
    drawChart(this.canvas, {
      x0,
      x1: latest,
      unit: this.spec.unit,
      minSpan: this.spec.minSpan,
      xLabel: (x) => `${(x - latest).toFixed(0)} s`,
      lines: this.spec.series.map((s) => {
        const ys = new Float64Array(n);
        for (let k = 0; k < n; k++) ys[k] = buffer.get(s.column, from + k);
        return { ...s, xs, ys, from: 0, to: n };
      }),
    });
  }
}
