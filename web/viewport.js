// @ts-check
/**
 * The map view's transform between the world (map frame, metres, y up) and the screen (CSS
 * pixels from the canvas's top-left corner, y down). Pure: the view is a value, every change
 * returns a new one.
 * @module
 */

/** @typedef {import('./grid.js').Bounds} Bounds */

/**
 * @typedef {object} View
 * @property {number} centerXM world x at the canvas's centre
 * @property {number} centerYM world y at the canvas's centre
 * @property {number} pxPerM zoom: CSS pixels per metre
 */

/** @typedef {{width: number, height: number}} Size CSS pixels */

export const MIN_PX_PER_M = 2;
export const MAX_PX_PER_M = 2000;

/**
 * @param {View} view
 * @param {Size} size
 * @param {number} xM
 * @param {number} yM
 * @returns {{sx: number, sy: number}}
 */
export function worldToScreen(view, size, xM, yM) {
  return {
    sx: size.width / 2 + (xM - view.centerXM) * view.pxPerM,
    sy: size.height / 2 - (yM - view.centerYM) * view.pxPerM,
  };
}

/**
 * @param {View} view
 * @param {Size} size
 * @param {number} sx
 * @param {number} sy
 * @returns {{x: number, y: number}}
 */
export function screenToWorld(view, size, sx, sy) {
  return {
    x: view.centerXM + (sx - size.width / 2) / view.pxPerM,
    y: view.centerYM - (sy - size.height / 2) / view.pxPerM,
  };
}

/**
 * @param {number} pxPerM
 */
export function clampZoom(pxPerM) {
  return Math.min(MAX_PX_PER_M, Math.max(MIN_PX_PER_M, pxPerM));
}

/**
 * Zooms by `factor`, keeping the world point under (sx, sy) where it is.
 * @param {View} view
 * @param {Size} size
 * @param {number} sx
 * @param {number} sy
 * @param {number} factor
 * @returns {View}
 */
export function zoomAbout(view, size, sx, sy, factor) {
  const anchor = screenToWorld(view, size, sx, sy);
  const pxPerM = clampZoom(view.pxPerM * factor);
  return {
    pxPerM,
    centerXM: anchor.x - (sx - size.width / 2) / pxPerM,
    centerYM: anchor.y + (sy - size.height / 2) / pxPerM,
  };
}

/**
 * Moves the content by (dx, dy) screen pixels, as a drag does.
 * @param {View} view
 * @param {number} dx
 * @param {number} dy
 * @returns {View}
 */
export function panByPixels(view, dx, dy) {
  return {
    ...view,
    centerXM: view.centerXM - dx / view.pxPerM,
    centerYM: view.centerYM + dy / view.pxPerM,
  };
}

/** Space to leave free around fitted content, CSS px. @typedef {{top: number, right: number, bottom: number, left: number}} Margins */

/**
 * The view that shows `bounds` whole, centred in what the margins leave of the canvas.
 * @param {Bounds} bounds
 * @param {Size} size
 * @param {number | Margins} margin
 * @returns {View}
 */
export function fitBounds(bounds, size, margin) {
  const m = typeof margin === 'number' ? { top: margin, right: margin, bottom: margin, left: margin } : margin;
  const w = Math.max(bounds.maxX - bounds.minX, 1e-3);
  const h = Math.max(bounds.maxY - bounds.minY, 1e-3);
  const pxPerM = clampZoom(Math.min(
    Math.max(size.width - m.left - m.right, 1) / w,
    Math.max(size.height - m.top - m.bottom, 1) / h,
  ));
  // The content's centre goes to the centre of the free area, off the canvas's centre.
  const offsetXPx = (m.left - m.right) / 2, offsetYPx = (m.top - m.bottom) / 2;
  return {
    pxPerM,
    centerXM: (bounds.minX + bounds.maxX) / 2 - offsetXPx / pxPerM,
    centerYM: (bounds.minY + bounds.maxY) / 2 + offsetYPx / pxPerM,
  };
}

/**
 * Grows `bounds` about its centre so each side is at least `minSideM`.
 * @param {Bounds} bounds
 * @param {number} minSideM
 * @returns {Bounds}
 */
export function atLeast(bounds, minSideM) {
  const cx = (bounds.minX + bounds.maxX) / 2, cy = (bounds.minY + bounds.maxY) / 2;
  const hw = Math.max(bounds.maxX - bounds.minX, minSideM) / 2;
  const hh = Math.max(bounds.maxY - bounds.minY, minSideM) / 2;
  return { minX: cx - hw, minY: cy - hh, maxX: cx + hw, maxY: cy + hh };
}

/**
 * The world bounds the canvas shows.
 * @param {View} view
 * @param {Size} size
 * @returns {Bounds}
 */
export function visibleBounds(view, size) {
  const a = screenToWorld(view, size, 0, size.height);
  const b = screenToWorld(view, size, size.width, 0);
  return { minX: a.x, minY: a.y, maxX: b.x, maxY: b.y };
}

/**
 * The largest 1, 2 or 5 × 10^k not above `value` (value > 0).
 * @param {number} value
 */
export function niceFloor(value) {
  const exp = Math.floor(Math.log10(value));
  const base = 10 ** exp;
  const m = value / base;
  // The tolerance keeps 0.5 from becoming 0.2 through 0.49999999.
  const nice = m >= 5 - 1e-9 ? 5 : m >= 2 - 1e-9 ? 2 : 1;
  return nice * base;
}

/**
 * A scale bar no longer than `maxPx`.
 * @param {number} pxPerM
 * @param {number} maxPx
 * @returns {{lengthM: number, px: number, label: string}}
 */
export function scaleBar(pxPerM, maxPx) {
  const lengthM = niceFloor(maxPx / pxPerM);
  const label = lengthM >= 1 ? `${lengthM} m` : lengthM >= 0.01 ? `${Math.round(lengthM * 100)} cm` : `${Math.round(lengthM * 1000)} mm`;
  return { lengthM, px: lengthM * pxPerM, label };
}

/**
 * The spacing of grid lines at least `minPx` apart, m.
 * @param {number} pxPerM
 * @param {number} minPx
 */
export function gridSpacingM(pxPerM, minPx) {
  const raw = minPx / pxPerM;
  const floor = niceFloor(raw);
  if (floor >= raw - 1e-12) return floor;
  const m = floor / 10 ** Math.floor(Math.log10(floor) + 1e-9);
  return m === 1 ? 2 * floor : m === 2 ? 2.5 * floor : 2 * floor;
}
