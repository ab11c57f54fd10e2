// @ts-check
/**
 * What the map's cells mean, in one place, and the queries on them: int8 log-odds, −127…127,
 * > 0 occupied, < 0 free, 0 unknown (docs/api.md, the keyframe). Cell (cx, cy) covers
 * [originX + cx·res, originX + (cx+1)·res) × [originY + cy·res, originY + (cy+1)·res).
 * @module
 */

/** @typedef {import('./protocol.js').GridMap} GridMap */
/** @typedef {import('./protocol.js').Pose} Pose */
/** World-frame bounds, m. @typedef {{minX: number, minY: number, maxX: number, maxY: number}} Bounds */

export const UNKNOWN_LOG_ODDS = 0;
/** A confidently occupied cell, as the course's mapper writes one. */
export const OCCUPIED_LOG_ODDS = 100;

/** @param {number} logOdds */
export const isOccupied = (logOdds) => logOdds > 0;
/** @param {number} logOdds */
export const isFree = (logOdds) => logOdds < 0;
/** @param {number} logOdds */
export const isUnknown = (logOdds) => logOdds === UNKNOWN_LOG_ODDS;

/**
 * @param {number} logOdds
 * @returns {'occupied' | 'free' | 'unknown'}
 */
export function cellState(logOdds) {
  return isOccupied(logOdds) ? 'occupied' : isFree(logOdds) ? 'free' : 'unknown';
}

/**
 * The cell that holds a world point (it may be outside the map).
 * @param {GridMap} map
 * @param {number} x m
 * @param {number} y m
 * @returns {{cx: number, cy: number}}
 */
export function worldToCell(map, x, y) {
  return {
    cx: Math.floor((x - map.originXM) / map.resolutionM),
    cy: Math.floor((y - map.originYM) / map.resolutionM),
  };
}

/**
 * @param {GridMap} map
 * @param {number} cx
 * @param {number} cy
 */
export function cellInMap(map, cx, cy) {
  return cx >= 0 && cy >= 0 && cx < map.width && cy < map.height;
}

/**
 * The index into `map.cells` of the cell holding (x, y), or −1 outside the map.
 * @param {GridMap} map
 * @param {number} x
 * @param {number} y
 */
export function cellIndexAt(map, x, y) {
  const { cx, cy } = worldToCell(map, x, y);
  return cellInMap(map, cx, cy) ? cy * map.width + cx : -1;
}

/**
 * The centre of a cell, m.
 * @param {GridMap} map
 * @param {number} cx
 * @param {number} cy
 * @returns {{x: number, y: number}}
 */
export function cellCenter(map, cx, cy) {
  return {
    x: map.originXM + (cx + 0.5) * map.resolutionM,
    y: map.originYM + (cy + 0.5) * map.resolutionM,
  };
}

/**
 * The whole grid's extent.
 * @param {GridMap} map
 * @returns {Bounds}
 */
export function mapBounds(map) {
  return {
    minX: map.originXM,
    minY: map.originYM,
    maxX: map.originXM + map.width * map.resolutionM,
    maxY: map.originYM + map.height * map.resolutionM,
  };
}

/**
 * The extent of the cells that are not unknown, or null when every cell is unknown.
 * @param {GridMap} map
 * @returns {Bounds | null}
 */
export function knownBounds(map) {
  let minCx = Infinity, minCy = Infinity, maxCx = -Infinity, maxCy = -Infinity;
  const { width, height, cells } = map;
  for (let cy = 0; cy < height; cy++) {
    const row = cy * width;
    let first = -1, last = -1;
    for (let cx = 0; cx < width; cx++) {
      if (cells[row + cx] !== UNKNOWN_LOG_ODDS) { if (first < 0) first = cx; last = cx; }
    }
    if (first < 0) continue;
    if (cy < minCy) minCy = cy;
    maxCy = cy;
    if (first < minCx) minCx = first;
    if (last > maxCx) maxCx = last;
  }
  if (minCx === Infinity) return null;
  const r = map.resolutionM;
  return {
    minX: map.originXM + minCx * r,
    minY: map.originYM + minCy * r,
    maxX: map.originXM + (maxCx + 1) * r,
    maxY: map.originYM + (maxCy + 1) * r,
  };
}

/**
 * @param {GridMap} map
 * @returns {{free: number, occupied: number, unknown: number}} cell counts
 */
export function countCells(map) {
  let free = 0, occupied = 0;
  for (const v of map.cells) {
    if (v > 0) occupied++;
    else if (v < 0) free++;
  }
  return { free, occupied, unknown: map.cells.length - free - occupied };
}

/**
 * How far the robot can go straight ahead over known-free cells, m (up to `maxM`). Unknown and
 * occupied cells and the map's edge all stop it.
 * @param {GridMap} map
 * @param {Pose} pose
 * @param {number} maxM
 */
export function freeDistanceAheadM(map, pose, maxM) {
  const step = map.resolutionM / 2;
  const dx = Math.cos(pose.theta), dy = Math.sin(pose.theta);
  for (let r = 0; r < maxM; r += step) {
    const at = cellIndexAt(map, pose.x + r * dx, pose.y + r * dy);
    if (at < 0 || !isFree(map.cells[at])) return r;
  }
  return maxM;
}
