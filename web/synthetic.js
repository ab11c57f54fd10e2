// @ts-check
/**
 * Frames built in the page, byte for byte in the layout of docs/api.md: the renderer's
 * benchmark feeds them through the same decode and render path as the server's frames, and the
 * unit tests use them to check the decoders.
 * @module
 */

import { FRAME_CAMERA, FRAME_DELTA, FRAME_KEYFRAME, FRAME_PARTICLES, FRAME_SCAN } from './protocol.js';
import { OCCUPIED_LOG_ODDS, cellIndexAt } from './grid.js';

/** @typedef {import('./protocol.js').GridMap} GridMap */
/** @typedef {import('./protocol.js').Pose} Pose */
/** @typedef {import('./protocol.js').DeltaTile} DeltaTile */

/**
 * @param {GridMap} map
 * @returns {ArrayBuffer}
 */
export function encodeKeyframe(map) {
  const buf = new ArrayBuffer(32 + map.width * map.height);
  const v = new DataView(buf);
  v.setUint8(0, FRAME_KEYFRAME);
  v.setUint32(4, map.epoch, true);
  v.setUint32(8, map.version, true);
  v.setUint32(12, map.width, true);
  v.setUint32(16, map.height, true);
  v.setFloat32(20, map.resolutionM, true);
  v.setFloat32(24, map.originXM, true);
  v.setFloat32(28, map.originYM, true);
  new Int8Array(buf, 32).set(map.cells);
  return buf;
}

/**
 * @param {number} epoch
 * @param {number} version
 * @param {DeltaTile[]} tiles
 * @returns {ArrayBuffer}
 */
export function encodeDelta(epoch, version, tiles) {
  const bytes = 16 + tiles.reduce((sum, t) => sum + 8 + t.w * t.h, 0);
  const buf = new ArrayBuffer(bytes);
  const v = new DataView(buf);
  v.setUint8(0, FRAME_DELTA);
  v.setUint32(4, epoch, true);
  v.setUint32(8, version, true);
  v.setUint32(12, tiles.length, true);
  let at = 16;
  for (const t of tiles) {
    v.setUint16(at, t.x, true);
    v.setUint16(at + 2, t.y, true);
    v.setUint16(at + 4, t.w, true);
    v.setUint16(at + 6, t.h, true);
    new Int8Array(buf, at + 8, t.w * t.h).set(t.cells);
    at += 8 + t.w * t.h;
  }
  return buf;
}

/**
 * @param {ArrayLike<number>} data x, y, theta, weight for each particle
 * @returns {ArrayBuffer}
 */
export function encodeParticles(data) {
  const count = Math.floor(data.length / 4);
  const buf = new ArrayBuffer(8 + 16 * count);
  const v = new DataView(buf);
  v.setUint8(0, FRAME_PARTICLES);
  v.setUint32(4, count, true);
  for (let i = 0; i < count * 4; i++) v.setFloat32(8 + 4 * i, data[i], true);
  return buf;
}

/**
 * @param {Pose} poseInMap
 * @param {ArrayLike<number>} anglesRad
 * @param {ArrayLike<number>} rangesM
 * @returns {ArrayBuffer}
 */
export function encodeScan(poseInMap, anglesRad, rangesM) {
  const count = anglesRad.length;
  const buf = new ArrayBuffer(20 + 8 * count);
  const v = new DataView(buf);
  v.setUint8(0, FRAME_SCAN);
  v.setUint32(4, count, true);
  v.setFloat32(8, poseInMap.x, true);
  v.setFloat32(12, poseInMap.y, true);
  v.setFloat32(16, poseInMap.theta, true);
  for (let i = 0; i < count; i++) {
    v.setFloat32(20 + 8 * i, anglesRad[i], true);
    v.setFloat32(24 + 8 * i, rangesM[i], true);
  }
  return buf;
}

/**
 * A camera frame (type 5): the header, the low 32 bits of `seq`, the JPEG.
 * @param {number} seq
 * @param {Uint8Array} jpeg
 * @returns {ArrayBuffer}
 */
export function encodeCameraFrame(seq, jpeg) {
  const buf = new ArrayBuffer(8 + jpeg.length);
  const v = new DataView(buf);
  v.setUint8(0, FRAME_CAMERA);
  v.setUint32(4, seq % 2 ** 32, true);
  new Uint8Array(buf, 8).set(jpeg);
  return buf;
}

/**
 * A maze-like grid: free rooms on a 0.6 m lattice with walls between them, a ring of unknown
 * cells around the explored part, centred on the origin.
 * @param {number} width cells
 * @param {number} height cells
 * @param {number} [resolutionM]
 * @returns {GridMap}
 */
export function syntheticMaze(width, height, resolutionM = 0.05) {
  const cells = new Int8Array(width * height);
  const lattice = Math.max(4, Math.round(0.6 / resolutionM));
  const margin = Math.floor(Math.min(width, height) / 10);
  for (let cy = margin; cy < height - margin; cy++) {
    for (let cx = margin; cx < width - margin; cx++) {
      const onWallX = (cx - margin) % lattice === 0;
      const onWallY = (cy - margin) % lattice === 0;
      // Doors: a gap in the middle of every other wall segment.
      const doorX = onWallX && Math.abs(((cy - margin) % lattice) - lattice / 2) < 3 && ((cx + cy) / lattice) % 2 < 1;
      const doorY = onWallY && Math.abs(((cx - margin) % lattice) - lattice / 2) < 3;
      const wall = (onWallX && !doorX) || (onWallY && !doorY);
      cells[cy * width + cx] = wall ? OCCUPIED_LOG_ODDS : -100;
    }
  }
  return {
    epoch: 1,
    version: 1,
    width,
    height,
    resolutionM,
    originXM: -(width * resolutionM) / 2,
    originYM: -(height * resolutionM) / 2,
    cells,
  };
}

/**
 * Ranges of a scan cast into `map` by stepping half a cell at a time (0 when nothing is hit
 * within `maxRangeM`).
 * @param {GridMap} map
 * @param {Pose} poseInMap
 * @param {number} beams
 * @param {number} maxRangeM
 * @returns {{anglesRad: Float32Array, rangesM: Float32Array}}
 */
export function castScan(map, poseInMap, beams, maxRangeM) {
  const anglesRad = new Float32Array(beams);
  const rangesM = new Float32Array(beams);
  const step = map.resolutionM / 2;
  for (let i = 0; i < beams; i++) {
    const angle = (2 * Math.PI * i) / beams;
    anglesRad[i] = angle;
    const dx = Math.cos(poseInMap.theta + angle);
    const dy = Math.sin(poseInMap.theta + angle);
    for (let r = step; r < maxRangeM; r += step) {
      const at = cellIndexAt(map, poseInMap.x + r * dx, poseInMap.y + r * dy);
      if (at < 0) break;
      if (map.cells[at] > 0) { rangesM[i] = r; break; }
    }
  }
  return { anglesRad, rangesM };
}
