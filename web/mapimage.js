// @ts-check
/**
 * The map as a bitmap the size of the grid, north up, kept in step with keyframes and deltas
 * (only the changed tiles are repainted); and the obstacle-distance heat map, painted from the
 * server's distance field of the same grid (`GET /api/map/distance`: robot-core's exact
 * transform, the planner's, so the page has none of its own).
 * @module
 */

import { decodeDistanceField } from './protocol.js';

/** @typedef {import('./protocol.js').GridMap} GridMap */
/** @typedef {import('./protocol.js').CellRect} CellRect */

const UNKNOWN_RGB = [138, 144, 154];
const FREE_RGB = [246, 247, 249];
const OCCUPIED_RGB = [22, 26, 34];
/** Log-odds at which a cell is drawn in its full colour. */
const FULL_COLOUR_LOG_ODDS = 60;

/**
 * 256 packed RGBA colours (little-endian, as a Uint32Array over ImageData), indexed by
 * log-odds + 128.
 * @returns {Uint32Array}
 */
export function logOddsPalette() {
  const lut = new Uint32Array(256);
  for (let v = -128; v <= 127; v++) {
    const t = Math.min(1, Math.abs(v) / FULL_COLOUR_LOG_ODDS);
    const target = v > 0 ? OCCUPIED_RGB : v < 0 ? FREE_RGB : UNKNOWN_RGB;
    const k = v === 0 ? 1 : 0.35 + 0.65 * t;
    const [r, g, b] = UNKNOWN_RGB.map((u, i) => Math.round(u + (target[i] - u) * k));
    lut[v + 128] = (255 << 24) | (b << 16) | (g << 8) | r;
  }
  return lut;
}

/**
 * @param {number} width
 * @param {number} height
 * @returns {HTMLCanvasElement | OffscreenCanvas}
 */
function makeCanvas(width, height) {
  if (typeof OffscreenCanvas !== 'undefined') return new OffscreenCanvas(width, height);
  const c = document.createElement('canvas');
  c.width = width;
  c.height = height;
  return c;
}

export class MapImage {
  constructor() {
    this.palette = logOddsPalette();
    /** @type {HTMLCanvasElement | OffscreenCanvas | null} */
    this.canvas = null;
    /** @type {ImageData | null} */
    this.pixels = null;
    /** @type {Uint32Array | null} */
    this.words = null;
    this.width = 0;
    this.height = 0;
  }

  /**
   * Repaints the whole map (a keyframe) or the changed tiles (a delta).
   * @param {GridMap} map
   * @param {CellRect[] | null} rects null: everything
   */
  update(map, rects) {
    if (!this.canvas || map.width !== this.width || map.height !== this.height) {
      this.width = map.width;
      this.height = map.height;
      this.canvas = makeCanvas(map.width, map.height);
      this.pixels = new ImageData(map.width, map.height);
      this.words = new Uint32Array(this.pixels.data.buffer);
      rects = null;
    }
    const all = [{ x: 0, y: 0, w: map.width, h: map.height }];
    const ctx = /** @type {CanvasRenderingContext2D} */ (this.canvas.getContext('2d'));
    for (const r of rects ?? all) {
      this.#paint(map, r);
      // Image rows run top down; grid rows bottom up.
      ctx.putImageData(/** @type {ImageData} */ (this.pixels), 0, 0, r.x, map.height - r.y - r.h, r.w, r.h);
    }
  }

  /**
   * @param {GridMap} map
   * @param {CellRect} r
   */
  #paint(map, r) {
    const words = /** @type {Uint32Array} */ (this.words);
    const { cells, width, height } = map;
    const lut = this.palette;
    for (let cy = r.y; cy < r.y + r.h; cy++) {
      const src = cy * width;
      const dst = (height - 1 - cy) * width;
      for (let cx = r.x; cx < r.x + r.w; cx++) words[dst + cx] = lut[cells[src + cx] + 128];
    }
  }
}

/** Distance from obstacles at which the heat map fades out, m. */
export const HEAT_RANGE_M = 0.6;

/**
 * The heat-map colour of a distance from the nearest obstacle, packed RGBA: red at the wall
 * through orange and yellow, transparent beyond `HEAT_RANGE_M`.
 * @param {number} distanceM
 */
export function heatColour(distanceM) {
  if (!(distanceM < HEAT_RANGE_M)) return 0;
  const t = distanceM / HEAT_RANGE_M;
  const r = 230, g = Math.round(40 + 190 * t), b = Math.round(40 * (1 - t));
  const a = Math.round(170 * (1 - t) + 20);
  return (a << 24) | (b << 16) | (g << 8) | r;
}

export class HeatImage {
  /** @param {() => Promise<ArrayBuffer>} fetchField the server's distance field */
  constructor(fetchField) {
    this.fetchField = fetchField;
    /** @type {HTMLCanvasElement | OffscreenCanvas | null} */
    this.canvas = null;
    this.computedVersion = -1;
    this.computedEpoch = -1;
    this.lastComputeMs = -Infinity;
    /** Request to painted, ms. */
    this.computeMs = 0;
    this.pending = false;
  }

  /**
   * Asks for the distance field when the map changed, at most once per `minIntervalMs` and
   * one request at a time; for a new grid (another epoch or size) at once, and the old grid's
   * heat is hidden until the new one's arrives.
   * @param {GridMap} map
   * @param {number} nowMs
   * @param {number} [minIntervalMs]
   */
  refresh(map, nowMs, minIntervalMs = 1000) {
    const newGrid = map.epoch !== this.computedEpoch
      || this.canvas?.width !== map.width || this.canvas?.height !== map.height;
    if (newGrid) this.canvas = null;
    // The field may come from a newer map than the page has yet.
    const stale = newGrid || map.version > this.computedVersion;
    // A new grid's field is asked for at once, and again ten times a second until it comes.
    const interval = newGrid ? 100 : minIntervalMs;
    if (!stale || this.pending || nowMs - this.lastComputeMs < interval) return;
    this.pending = true;
    this.lastComputeMs = nowMs;
    const t0 = performance.now();
    this.fetchField()
      .then((buf) => {
        const field = decodeDistanceField(buf);
        // A field of another grid than the page's is dropped; the next refresh asks again.
        if (field.epoch !== map.epoch || field.width !== map.width || field.height !== map.height) return;
        this.#paint(field);
        this.computeMs = performance.now() - t0;
      })
      .catch(() => { /* the next refresh asks again */ })
      .finally(() => { this.pending = false; });
  }

  /** @param {import('./protocol.js').DistanceField} field */
  #paint(field) {
    const { width, height, distancesM } = field;
    const canvas = this.canvas?.width === width && this.canvas.height === height
      ? this.canvas : makeCanvas(width, height);
    const img = new ImageData(width, height);
    const words = new Uint32Array(img.data.buffer);
    for (let cy = 0; cy < height; cy++) {
      const src = cy * width, dst = (height - 1 - cy) * width;
      for (let cx = 0; cx < width; cx++) words[dst + cx] = heatColour(distancesM[src + cx]);
    }
    /** @type {CanvasRenderingContext2D} */ (canvas.getContext('2d')).putImageData(img, 0, 0);
    this.canvas = canvas;
    this.computedVersion = field.version;
    this.computedEpoch = field.epoch;
  }
}
