// @ts-check
/**
 * The map view's layers, each a function that draws one thing on a 2-D context whose units
 * are CSS pixels. World points go through `T` (map frame, metres, y up → screen).
 * @module
 */

import { gridSpacingM, scaleBar } from './viewport.js';
import { landmarkStyle } from './perception.js';

/** @typedef {import('./protocol.js').Pose} Pose */
/** @typedef {import('./protocol.js').Particles} Particles */
/** @typedef {import('./protocol.js').Scan} Scan */
/** @typedef {import('./trail.js').Trail} Trail */
/** @typedef {import('./grid.js').Bounds} Bounds */
/** @typedef {import('./protocol.js').Landmark} Landmark */

/**
 * World → screen: sx = ox + k·x, sy = oy − k·y.
 * @typedef {{k: number, ox: number, oy: number}} T
 */

/** The MBot Classic's footprint, m. */
export const ROBOT_RADIUS_M = 0.1;

export const COLOURS = {
  grid: 'rgba(40, 60, 90, 0.18)',
  axis: 'rgba(40, 60, 90, 0.45)',
  robot: '#1f5fd6',
  truth: '#11a36a',
  particles: 'rgba(235, 120, 20, 0.75)',
  scanRay: 'rgba(220, 30, 60, 0.18)',
  scanPoint: '#e0203c',
  path: '#14a05a',
  goal: '#c0178c',
  trailSlam: 'rgba(31, 95, 214, 0.8)',
  trailOdometry: 'rgba(150, 80, 200, 0.8)',
  trailTruth: 'rgba(17, 163, 106, 0.7)',
  frontier: '#00a6c8',
};

/**
 * @param {CanvasRenderingContext2D} ctx
 * @param {T} T
 * @param {Bounds} visible
 */
export function drawGrid(ctx, T, visible) {
  const step = gridSpacingM(T.k, 40);
  ctx.lineWidth = 1;
  ctx.strokeStyle = COLOURS.grid;
  ctx.beginPath();
  for (let x = Math.ceil(visible.minX / step) * step; x <= visible.maxX; x += step) {
    const sx = Math.round(T.ox + T.k * x) + 0.5;
    ctx.moveTo(sx, T.oy - T.k * visible.minY);
    ctx.lineTo(sx, T.oy - T.k * visible.maxY);
  }
  for (let y = Math.ceil(visible.minY / step) * step; y <= visible.maxY; y += step) {
    const sy = Math.round(T.oy - T.k * y) + 0.5;
    ctx.moveTo(T.ox + T.k * visible.minX, sy);
    ctx.lineTo(T.ox + T.k * visible.maxX, sy);
  }
  ctx.stroke();
  ctx.strokeStyle = COLOURS.axis;
  ctx.beginPath();
  ctx.moveTo(T.ox, T.oy - T.k * visible.minY);
  ctx.lineTo(T.ox, T.oy - T.k * visible.maxY);
  ctx.moveTo(T.ox + T.k * visible.minX, T.oy);
  ctx.lineTo(T.ox + T.k * visible.maxX, T.oy);
  ctx.stroke();
}

/**
 * @param {CanvasRenderingContext2D} ctx
 * @param {T} T
 * @param {Particles} particles
 */
export function drawParticles(ctx, T, particles) {
  const d = particles.data;
  const size = 2.5;
  ctx.fillStyle = COLOURS.particles;
  ctx.beginPath();
  for (let i = 0; i < particles.count; i++) {
    ctx.rect(T.ox + T.k * d[4 * i] - size / 2, T.oy - T.k * d[4 * i + 1] - size / 2, size, size);
  }
  ctx.fill();
  // Headings, when zoomed in far enough to read them.
  if (T.k > 150) {
    const len = 0.04 * T.k;
    ctx.strokeStyle = COLOURS.particles;
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (let i = 0; i < particles.count; i++) {
      const sx = T.ox + T.k * d[4 * i], sy = T.oy - T.k * d[4 * i + 1], th = d[4 * i + 2];
      ctx.moveTo(sx, sy);
      ctx.lineTo(sx + len * Math.cos(th), sy - len * Math.sin(th));
    }
    ctx.stroke();
  }
}

/**
 * @param {CanvasRenderingContext2D} ctx
 * @param {T} T
 * @param {Scan} scan
 * @param {'rays' | 'points'} style
 */
export function drawScan(ctx, T, scan, style) {
  const { x, y, theta } = scan.poseInMap;
  const sx0 = T.ox + T.k * x, sy0 = T.oy - T.k * y;
  const n = scan.rangesM.length;
  if (style === 'rays') {
    ctx.strokeStyle = COLOURS.scanRay;
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (let i = 0; i < n; i++) {
      const r = scan.rangesM[i];
      if (!(r > 0)) continue;
      const a = theta + scan.anglesRad[i];
      ctx.moveTo(sx0, sy0);
      ctx.lineTo(sx0 + T.k * r * Math.cos(a), sy0 - T.k * r * Math.sin(a));
    }
    ctx.stroke();
  }
  const size = 2;
  ctx.fillStyle = COLOURS.scanPoint;
  ctx.beginPath();
  for (let i = 0; i < n; i++) {
    const r = scan.rangesM[i];
    if (!(r > 0)) continue;
    const a = theta + scan.anglesRad[i];
    ctx.rect(sx0 + T.k * r * Math.cos(a) - size / 2, sy0 - T.k * r * Math.sin(a) - size / 2, size, size);
  }
  ctx.fill();
}

/**
 * Frontiers: a marker at each centroid, labelled with the frontier's length.
 * @param {CanvasRenderingContext2D} ctx
 * @param {T} T
 * @param {Array<{x: number, y: number, size_m: number}>} frontiers
 */
export function drawFrontiers(ctx, T, frontiers) {
  ctx.lineWidth = 2;
  ctx.font = '11px system-ui, sans-serif';
  ctx.textBaseline = 'middle';
  for (const f of frontiers) {
    const sx = T.ox + T.k * f.x, sy = T.oy - T.k * f.y;
    ctx.fillStyle = 'rgba(0, 166, 200, 0.35)';
    ctx.strokeStyle = COLOURS.frontier;
    ctx.beginPath();
    ctx.moveTo(sx, sy - 8);
    ctx.lineTo(sx + 8, sy);
    ctx.lineTo(sx, sy + 8);
    ctx.lineTo(sx - 8, sy);
    ctx.closePath();
    ctx.fill();
    ctx.stroke();
    ctx.fillStyle = '#005f73';
    ctx.fillText(`${f.size_m.toFixed(1)} m`, sx + 11, sy);
  }
}

/**
 * Landmarks: crates as squares of their size, filled with the colour of the cone on them when
 * one was seen and labelled with their tags; drop-off cones as circles in their colour; each
 * with a dashed circle of twice its standard deviation. Tentative ones are faded. Confirmed
 * ones are drawn last, on top.
 * @param {CanvasRenderingContext2D} ctx
 * @param {T} T
 * @param {Landmark[]} landmarks
 */
export function drawLandmarks(ctx, T, landmarks) {
  const ordered = [...landmarks].sort((a, b) => Number(a.confirmed) - Number(b.confirmed));
  ctx.font = '600 11px system-ui, sans-serif';
  ctx.textBaseline = 'middle';
  for (const l of ordered) {
    const s = landmarkStyle(l, T.k);
    const sx = T.ox + T.k * l.x, sy = T.oy - T.k * l.y;
    ctx.globalAlpha = s.alpha;
    if (s.sigmaPx > 2) {
      ctx.strokeStyle = s.stroke;
      ctx.lineWidth = 1;
      ctx.setLineDash([3, 3]);
      ctx.beginPath();
      ctx.arc(sx, sy, s.sigmaPx, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.setLineDash([]);
    }
    ctx.lineWidth = 2;
    ctx.strokeStyle = s.stroke;
    ctx.beginPath();
    if (s.shape === 'square') ctx.rect(sx - s.halfPx, sy - s.halfPx, 2 * s.halfPx, 2 * s.halfPx);
    else ctx.arc(sx, sy, s.halfPx, 0, 2 * Math.PI);
    if (s.fill) {
      ctx.fillStyle = s.fill;
      ctx.fill();
    }
    ctx.stroke();
    if (s.label) {
      const x = sx + s.halfPx + 4;
      ctx.lineWidth = 3;
      ctx.strokeStyle = 'rgba(255, 255, 255, 0.85)';
      ctx.strokeText(s.label, x, sy);
      ctx.fillStyle = '#3b2a12';
      ctx.fillText(s.label, x, sy);
    }
  }
  ctx.globalAlpha = 1;
}

/**
 * @param {CanvasRenderingContext2D} ctx
 * @param {T} T
 * @param {Trail} trail
 * @param {string} colour
 */
export function drawTrail(ctx, T, trail, colour) {
  if (trail.length < 2) return;
  ctx.strokeStyle = colour;
  ctx.lineWidth = 1.5;
  ctx.lineJoin = 'round';
  ctx.beginPath();
  for (let k = 0; k < trail.length; k++) {
    const p = trail.at(k);
    const sx = T.ox + T.k * p.x, sy = T.oy - T.k * p.y;
    if (k === 0) ctx.moveTo(sx, sy);
    else ctx.lineTo(sx, sy);
  }
  ctx.stroke();
}

/**
 * @param {CanvasRenderingContext2D} ctx
 * @param {T} T
 * @param {Pose[]} path
 */
export function drawPath(ctx, T, path) {
  if (path.length < 2) return;
  ctx.strokeStyle = COLOURS.path;
  ctx.lineWidth = 3;
  ctx.lineJoin = 'round';
  ctx.setLineDash([8, 5]);
  ctx.beginPath();
  path.forEach((p, i) => {
    const sx = T.ox + T.k * p.x, sy = T.oy - T.k * p.y;
    if (i === 0) ctx.moveTo(sx, sy);
    else ctx.lineTo(sx, sy);
  });
  ctx.stroke();
  ctx.setLineDash([]);
  ctx.fillStyle = COLOURS.path;
  for (const p of path.slice(1, -1)) {
    ctx.beginPath();
    ctx.arc(T.ox + T.k * p.x, T.oy - T.k * p.y, 3.5, 0, 2 * Math.PI);
    ctx.fill();
  }
}

/**
 * The robot: footprint, heading; `ghost` draws it as an outline (the simulator's true pose).
 * @param {CanvasRenderingContext2D} ctx
 * @param {T} T
 * @param {Pose} pose
 * @param {string} colour
 * @param {boolean} ghost
 */
export function drawRobot(ctx, T, pose, colour, ghost) {
  const sx = T.ox + T.k * pose.x, sy = T.oy - T.k * pose.y;
  const r = Math.max(ROBOT_RADIUS_M * T.k, 5);
  const c = Math.cos(pose.theta), s = -Math.sin(pose.theta);
  ctx.lineWidth = 2;
  ctx.strokeStyle = colour;
  ctx.beginPath();
  ctx.arc(sx, sy, r, 0, 2 * Math.PI);
  if (ghost) {
    ctx.setLineDash([4, 3]);
    ctx.stroke();
    ctx.setLineDash([]);
  } else {
    ctx.fillStyle = 'rgba(31, 95, 214, 0.25)';
    ctx.fill();
    ctx.stroke();
  }
  // The heading: a wedge from the centre to the rim.
  ctx.fillStyle = colour;
  ctx.beginPath();
  ctx.moveTo(sx + 1.35 * r * c, sy + 1.35 * r * s);
  ctx.lineTo(sx - 0.35 * r * s, sy + 0.35 * r * c);
  ctx.lineTo(sx + 0.35 * r * s, sy - 0.35 * r * c);
  ctx.closePath();
  if (ghost) ctx.stroke();
  else ctx.fill();
}

/**
 * The goal: a ring, and an arrow when a heading was asked for.
 * @param {CanvasRenderingContext2D} ctx
 * @param {T} T
 * @param {{x: number, y: number, theta: number | null}} goal
 * @param {string} [colour]
 */
export function drawGoal(ctx, T, goal, colour = COLOURS.goal) {
  const sx = T.ox + T.k * goal.x, sy = T.oy - T.k * goal.y;
  ctx.strokeStyle = colour;
  ctx.lineWidth = 2.5;
  ctx.beginPath();
  ctx.arc(sx, sy, 8, 0, 2 * Math.PI);
  ctx.moveTo(sx - 13, sy);
  ctx.lineTo(sx + 13, sy);
  ctx.moveTo(sx, sy - 13);
  ctx.lineTo(sx, sy + 13);
  ctx.stroke();
  if (goal.theta !== null) drawArrow(ctx, sx, sy, goal.theta, 28, colour);
}

/**
 * @param {CanvasRenderingContext2D} ctx
 * @param {number} sx
 * @param {number} sy
 * @param {number} headingRad world heading (counter-clockwise)
 * @param {number} lengthPx
 * @param {string} colour
 */
export function drawArrow(ctx, sx, sy, headingRad, lengthPx, colour) {
  const c = Math.cos(headingRad), s = -Math.sin(headingRad);
  const ex = sx + lengthPx * c, ey = sy + lengthPx * s;
  ctx.strokeStyle = colour;
  ctx.fillStyle = colour;
  ctx.lineWidth = 2.5;
  ctx.beginPath();
  ctx.moveTo(sx, sy);
  ctx.lineTo(ex, ey);
  ctx.stroke();
  ctx.beginPath();
  ctx.moveTo(ex + 4 * c, ey + 4 * s);
  ctx.lineTo(ex - 8 * c - 6 * s, ey - 8 * s + 6 * c);
  ctx.lineTo(ex - 8 * c + 6 * s, ey - 8 * s - 6 * c);
  ctx.closePath();
  ctx.fill();
}

/**
 * The scale bar, bottom left.
 * @param {CanvasRenderingContext2D} ctx
 * @param {number} pxPerM
 * @param {number} heightPx the canvas's height, CSS px
 */
export function drawScaleBar(ctx, pxPerM, heightPx) {
  const bar = scaleBar(pxPerM, 140);
  const x = 14, y = heightPx - 16;
  ctx.fillStyle = 'rgba(255, 255, 255, 0.8)';
  ctx.fillRect(x - 6, y - 20, bar.px + 12 + 40, 28);
  ctx.strokeStyle = '#1b2230';
  ctx.lineWidth = 2;
  ctx.beginPath();
  ctx.moveTo(x, y - 6);
  ctx.lineTo(x, y);
  ctx.lineTo(x + bar.px, y);
  ctx.lineTo(x + bar.px, y - 6);
  ctx.stroke();
  ctx.fillStyle = '#1b2230';
  ctx.font = '12px system-ui, sans-serif';
  ctx.textBaseline = 'bottom';
  ctx.fillText(bar.label, x + bar.px + 6, y + 2);
}
