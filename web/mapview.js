// @ts-check
/**
 * The map view: the grid and its layers on a canvas, with pan (drag), zoom (wheel, pinch),
 * fit, follow, the cursor readout, and the pointer gestures that give goals and poses:
 * click = goal, shift-drag = goal with heading, right-click (or right-drag) = initial pose.
 * @module
 */

import {
  atLeast, fitBounds, panByPixels, screenToWorld, visibleBounds, worldToScreen, zoomAbout,
} from './viewport.js';
import { knownBounds, mapBounds, worldToCell, cellInMap, cellState } from './grid.js';
import { dragHeading } from './geometry.js';
import { HeatImage, MapImage } from './mapimage.js';
import {
  COLOURS, drawArrow, drawFrontiers, drawGoal, drawGrid, drawLandmarks, drawParticles, drawPath, drawRobot,
  drawScaleBar, drawScan, drawTrail,
} from './overlays.js';

/** @typedef {import('./robotstate.js').RobotState} RobotState */
/** @typedef {import('./viewport.js').View} View */
/** @typedef {import('./protocol.js').Pose} Pose */

/** @typedef {'grid' | 'heat' | 'particles' | 'scan' | 'path' | 'goal' | 'robot' | 'truth' | 'trailSlam' | 'trailOdometry' | 'trailTruth' | 'frontiers' | 'landmarks'} Layer */
/** @typedef {'fit' | 'follow' | 'free'} ViewMode */

/** @type {Record<Layer, boolean>} */
export const DEFAULT_LAYERS = {
  grid: true, heat: false, particles: true, scan: true, path: true, goal: true, robot: true,
  truth: false, trailSlam: true, trailOdometry: false, trailTruth: false, frontiers: true,
  landmarks: true,
};

/** A press that moves less than this is a click, px. */
const CLICK_SLOP_PX = 5;
/** A heading drag shorter than this gives no heading, m on screen at the current zoom → px. */
const HEADING_MIN_PX = 12;
/** Room for the toolbar above and the scale bar below. */
const FIT_MARGIN_PX = { top: 56, right: 24, bottom: 48, left: 24 };
const FIT_MIN_SIDE_M = 2;

/**
 * @typedef {object} CursorInfo
 * @property {number} x world, m
 * @property {number} y world, m
 * @property {{cx: number, cy: number, logOdds: number, state: string} | null} cell
 */

/**
 * @typedef {object} MapViewHandlers
 * @property {(x: number, y: number, theta: number | null) => void} onGoal
 * @property {(x: number, y: number, theta: number | null) => void} onSetPose
 * @property {(info: CursorInfo | null) => void} onCursor
 * @property {(mode: ViewMode) => void} onViewMode
 * @property {() => Promise<ArrayBuffer>} fetchDistanceField the server's obstacle distance field, for the heat map
 */

export class MapView {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {RobotState} state
   * @param {MapViewHandlers} handlers
   */
  constructor(canvas, state, handlers) {
    this.canvas = canvas;
    this.ctx = /** @type {CanvasRenderingContext2D} */ (canvas.getContext('2d', { alpha: false }));
    this.state = state;
    this.handlers = handlers;
    /** @type {View} */
    this.view = { centerXM: 0, centerYM: 0, pxPerM: 80 };
    this.size = { width: 1, height: 1 };
    this.dpr = 1;
    /** @type {ViewMode} */
    this.mode = 'fit';
    this.layers = { ...DEFAULT_LAYERS };
    /** @type {'rays' | 'points'} */
    this.scanStyle = 'rays';
    /** @type {'goal' | 'pose'} what a left click gives */
    this.tool = 'goal';
    /** @type {{x: number, y: number, theta: number | null, refused: boolean, untilMs: number} | null} */
    this.marker = null;
    /** @type {{x: number, y: number, theta: number | null} | null} the last goal this page sent */
    this.sentGoal = null;
    this.mapImage = new MapImage();
    this.heatImage = new HeatImage(handlers.fetchDistanceField);
    this.needsRender = true;
    /** Whether the view has been fitted to a map once. */
    this.fitted = false;
    this.lastRevision = -1;
    /** Render times of the last frames, ms. */
    this.renderMs = new Float64Array(120);
    this.frames = 0;
    /** @type {{sx: number, sy: number, kind: 'goal' | 'pose', start: {x: number, y: number}} | null} */
    this.headingDrag = null;
    this.#bindInput();
    new ResizeObserver(() => this.#resize()).observe(canvas);
    this.#resize();
    /** The epoch last drawn: a new grid (a loaded map elsewhere) is fitted in any mode. */
    let epoch = -1;
    state.on('map', ({ full, rects }) => {
      if (!state.map) return;
      this.mapImage.update(state.map, full ? null : rects);
      const replaced = state.map.epoch !== epoch;
      epoch = state.map.epoch;
      if (this.mode === 'fit' || !this.fitted || replaced) this.fit();
      this.needsRender = true;
    });
  }

  /** @param {ViewMode} mode */
  setMode(mode) {
    if (this.mode === mode) return;
    this.mode = mode;
    if (mode === 'fit') this.fit();
    this.needsRender = true;
    this.handlers.onViewMode(mode);
  }

  /** Shows the known part of the map (all of it when nothing is known yet). */
  fit() {
    const map = this.state.map;
    if (!map) return;
    const known = knownBounds(map);
    this.view = fitBounds(atLeast(known ?? mapBounds(map), FIT_MIN_SIDE_M), this.size, FIT_MARGIN_PX);
    this.fitted = true;
    this.needsRender = true;
  }

  /** Fits the whole grid, unknown cells and all. */
  fitWhole() {
    if (!this.state.map) return;
    this.view = fitBounds(mapBounds(this.state.map), this.size, FIT_MARGIN_PX);
    this.needsRender = true;
  }

  /** @param {number} factor */
  zoomBy(factor) {
    this.#zoomAt(this.size.width / 2, this.size.height / 2, factor);
  }

  /**
   * @param {Layer} layer
   * @param {boolean} on
   */
  setLayer(layer, on) {
    this.layers[layer] = on;
    this.needsRender = true;
  }

  /**
   * A goal marker shown at once, before the server answers.
   * @param {{x: number, y: number, theta: number | null}} goal
   * @param {boolean} refused
   */
  showMarker(goal, refused) {
    this.marker = { ...goal, refused, untilMs: performance.now() + (refused ? 3000 : 1500) };
    if (!refused) this.sentGoal = goal;
    this.needsRender = true;
  }

  /**
   * Draws a frame if anything changed since the last one.
   * @param {number} nowMs
   * @returns {boolean} whether it drew
   */
  render(nowMs) {
    const revision = this.state.revision;
    if (this.mode === 'follow' && this.state.pose) {
      const { x, y } = this.state.pose;
      if (x !== this.view.centerXM || y !== this.view.centerYM) {
        this.view = { ...this.view, centerXM: x, centerYM: y };
        this.needsRender = true;
      }
    }
    if (this.marker && nowMs > this.marker.untilMs) { this.marker = null; this.needsRender = true; }
    if (!this.needsRender && revision === this.lastRevision) return false;
    const t0 = performance.now();
    this.#draw(nowMs);
    this.renderMs[this.frames % this.renderMs.length] = performance.now() - t0;
    this.frames++;
    this.needsRender = false;
    this.lastRevision = revision;
    return true;
  }

  /** Mean and worst render time over the last frames, ms. */
  renderStats() {
    const n = Math.min(this.frames, this.renderMs.length);
    if (!n) return { meanMs: 0, maxMs: 0 };
    let sum = 0, max = 0;
    for (let i = 0; i < n; i++) { sum += this.renderMs[i]; max = Math.max(max, this.renderMs[i]); }
    return { meanMs: sum / n, maxMs: max };
  }

  /** @param {number} nowMs */
  #draw(nowMs) {
    const { ctx, size, dpr, layers, state } = this;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = '#6f757f';
    ctx.fillRect(0, 0, size.width, size.height);
    const origin = worldToScreen(this.view, size, 0, 0);
    const T = { k: this.view.pxPerM, ox: origin.sx, oy: origin.sy };
    const map = state.map;
    if (map && this.mapImage.canvas) {
      const tl = worldToScreen(this.view, size, map.originXM, map.originYM + map.height * map.resolutionM);
      const w = map.width * map.resolutionM * T.k, h = map.height * map.resolutionM * T.k;
      ctx.imageSmoothingEnabled = false;
      ctx.drawImage(this.mapImage.canvas, tl.sx, tl.sy, w, h);
      if (layers.heat) {
        this.heatImage.refresh(map, nowMs);
        if (this.heatImage.canvas) ctx.drawImage(this.heatImage.canvas, tl.sx, tl.sy, w, h);
      }
    }
    if (layers.grid) drawGrid(ctx, T, visibleBounds(this.view, size));
    if (layers.trailOdometry) drawTrail(ctx, T, state.trails.odometry, COLOURS.trailOdometry);
    if (layers.trailTruth) drawTrail(ctx, T, state.trails.truth, COLOURS.trailTruth);
    if (layers.trailSlam) drawTrail(ctx, T, state.trails.slam, COLOURS.trailSlam);
    if (layers.particles && state.particles) drawParticles(ctx, T, state.particles);
    if (layers.scan && state.scan) drawScan(ctx, T, state.scan, this.scanStyle);
    if (layers.frontiers && state.frontiers) drawFrontiers(ctx, T, state.frontiers);
    if (layers.landmarks && state.landmarks) drawLandmarks(ctx, T, state.landmarks.landmarks);
    if (layers.path) drawPath(ctx, T, state.path);
    const nav = state.status?.navigation;
    if (layers.goal && nav?.goal && nav.state === 'following') {
      // The status gives theta 0 when no heading was asked for: only a goal this page sent
      // is known to have one.
      const sent = this.sentGoal;
      const theta = sent && Math.hypot(sent.x - nav.goal.x, sent.y - nav.goal.y) < 1e-3 ? sent.theta : null;
      drawGoal(ctx, T, { x: nav.goal.x, y: nav.goal.y, theta });
    }
    if (this.marker) {
      drawGoal(ctx, T, this.marker, this.marker.refused ? '#d21f1f' : COLOURS.goal);
    }
    if (layers.truth && state.truth) drawRobot(ctx, T, state.truth, COLOURS.truth, true);
    if (layers.robot && state.pose) drawRobot(ctx, T, state.pose, COLOURS.robot, false);
    if (this.headingDrag && this.headingDrag.start) {
      const s = worldToScreen(this.view, size, this.headingDrag.start.x, this.headingDrag.start.y);
      const dx = this.headingDrag.sx - s.sx, dy = this.headingDrag.sy - s.sy;
      const colour = this.headingDrag.kind === 'goal' ? COLOURS.goal : COLOURS.robot;
      ctx.strokeStyle = colour;
      ctx.beginPath();
      ctx.arc(s.sx, s.sy, 8, 0, 2 * Math.PI);
      ctx.stroke();
      if (Math.hypot(dx, dy) >= HEADING_MIN_PX) drawArrow(ctx, s.sx, s.sy, Math.atan2(-dy, dx), Math.hypot(dx, dy), colour);
    }
    drawScaleBar(ctx, T.k, size.height);
  }

  #resize() {
    const rect = this.canvas.getBoundingClientRect();
    const width = Math.max(1, Math.round(rect.width)), height = Math.max(1, Math.round(rect.height));
    const dpr = globalThis.devicePixelRatio || 1;
    if (width === this.size.width && height === this.size.height && dpr === this.dpr) return;
    this.size = { width, height };
    this.dpr = dpr;
    this.canvas.width = Math.round(width * dpr);
    this.canvas.height = Math.round(height * dpr);
    if (this.mode === 'fit') this.fit();
    this.needsRender = true;
  }

  /**
   * @param {number} sx
   * @param {number} sy
   * @param {number} factor
   */
  #zoomAt(sx, sy, factor) {
    if (this.mode === 'follow') {
      this.view = { ...this.view, pxPerM: zoomAbout(this.view, this.size, sx, sy, factor).pxPerM };
    } else {
      this.view = zoomAbout(this.view, this.size, sx, sy, factor);
      this.setMode('free');
    }
    this.needsRender = true;
  }

  /**
   * @param {number} sx
   * @param {number} sy
   * @returns {CursorInfo}
   */
  cursorAt(sx, sy) {
    const { x, y } = screenToWorld(this.view, this.size, sx, sy);
    const map = this.state.map;
    let cell = null;
    if (map) {
      const { cx, cy } = worldToCell(map, x, y);
      if (cellInMap(map, cx, cy)) {
        const logOdds = map.cells[cy * map.width + cx];
        cell = { cx, cy, logOdds, state: cellState(logOdds) };
      }
    }
    return { x, y, cell };
  }

  #bindInput() {
    const canvas = this.canvas;
    /** @type {Map<number, {sx: number, sy: number}>} */
    const pointers = new Map();
    /** @type {{id: number, sx: number, sy: number, button: number, shift: boolean, moved: boolean, lastSx: number, lastSy: number} | null} */
    let press = null;
    /** @type {{dist: number, midX: number, midY: number} | null} */
    let pinch = null;
    const local = (/** @type {PointerEvent | WheelEvent | MouseEvent} */ e) => {
      const r = canvas.getBoundingClientRect();
      return { sx: e.clientX - r.left, sy: e.clientY - r.top };
    };
    const pinchOf = () => {
      const [a, b] = [...pointers.values()];
      return { dist: Math.hypot(a.sx - b.sx, a.sy - b.sy), midX: (a.sx + b.sx) / 2, midY: (a.sy + b.sy) / 2 };
    };

    canvas.addEventListener('contextmenu', (e) => e.preventDefault());
    canvas.addEventListener('pointerdown', (e) => {
      const p = local(e);
      pointers.set(e.pointerId, p);
      canvas.setPointerCapture(e.pointerId);
      if (pointers.size === 2) {
        press = null;
        this.headingDrag = null;
        pinch = pinchOf();
        return;
      }
      press = { id: e.pointerId, ...p, button: e.button, shift: e.shiftKey, moved: false, lastSx: p.sx, lastSy: p.sy };
      const kind = e.button === 2 || (e.button === 0 && this.tool === 'pose') ? 'pose'
        : e.button === 0 && e.shiftKey ? 'goal' : null;
      if (kind) {
        this.headingDrag = { sx: p.sx, sy: p.sy, kind, start: screenToWorld(this.view, this.size, p.sx, p.sy) };
      }
    });
    canvas.addEventListener('pointermove', (e) => {
      const p = local(e);
      if (pointers.has(e.pointerId)) pointers.set(e.pointerId, p);
      this.handlers.onCursor(this.cursorAt(p.sx, p.sy));
      if (pinch && pointers.size === 2) {
        const now = pinchOf();
        this.view = panByPixels(this.view, now.midX - pinch.midX, now.midY - pinch.midY);
        this.#zoomAt(now.midX, now.midY, now.dist / Math.max(pinch.dist, 1));
        pinch = now;
        return;
      }
      if (!press || press.id !== e.pointerId) return;
      if (Math.hypot(p.sx - press.sx, p.sy - press.sy) > CLICK_SLOP_PX) press.moved = true;
      if (this.headingDrag) {
        this.headingDrag.sx = p.sx;
        this.headingDrag.sy = p.sy;
        this.needsRender = true;
      } else if (press.moved) {
        this.view = panByPixels(this.view, p.sx - press.lastSx, p.sy - press.lastSy);
        if (this.mode !== 'free') this.setMode('free');
        this.needsRender = true;
      }
      press.lastSx = p.sx;
      press.lastSy = p.sy;
    });
    const release = (/** @type {PointerEvent} */ e, /** @type {boolean} */ cancelled) => {
      pointers.delete(e.pointerId);
      if (pointers.size < 2) pinch = null;
      if (!press || press.id !== e.pointerId) return;
      const p = local(e);
      const drag = this.headingDrag;
      this.headingDrag = null;
      this.needsRender = true;
      const was = press;
      press = null;
      if (cancelled) return;
      if (drag) {
        const end = screenToWorld(this.view, this.size, p.sx, p.sy);
        const theta = dragHeading(drag.start.x, drag.start.y, end.x, end.y, HEADING_MIN_PX / this.view.pxPerM);
        if (drag.kind === 'goal') this.handlers.onGoal(drag.start.x, drag.start.y, theta);
        else this.handlers.onSetPose(drag.start.x, drag.start.y, theta);
      } else if (!was.moved && was.button === 0) {
        const w = screenToWorld(this.view, this.size, p.sx, p.sy);
        this.handlers.onGoal(w.x, w.y, null);
      }
    };
    canvas.addEventListener('pointerup', (e) => release(e, false));
    canvas.addEventListener('pointercancel', (e) => release(e, true));
    canvas.addEventListener('pointerleave', () => { if (!press) this.handlers.onCursor(null); });
    canvas.addEventListener('wheel', (e) => {
      e.preventDefault();
      const p = local(e);
      const lines = e.deltaMode === 1 ? 16 : e.deltaMode === 2 ? 400 : 1;
      this.#zoomAt(p.sx, p.sy, Math.exp(-e.deltaY * lines * 0.0015));
      this.handlers.onCursor(this.cursorAt(p.sx, p.sy));
    }, { passive: false });
  }
}
