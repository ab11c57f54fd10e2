// @ts-check
// The grid's cells and queries: which cell holds a point, what is known, obstacle distances.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import {
  cellCenter, cellIndexAt, cellState, countCells, freeDistanceAheadM, knownBounds, worldToCell,
} from '../../../web/grid.js';

/**
 * A map drawn as text, top row first: '#' occupied, '.' free, ' ' unknown.
 * @param {string[]} rows
 * @param {number} [res]
 */
function drawn(rows, res = 0.1) {
  const height = rows.length, width = rows[0].length;
  const cells = new Int8Array(width * height);
  rows.forEach((row, i) => {
    const cy = height - 1 - i;
    [...row].forEach((ch, cx) => { cells[cy * width + cx] = ch === '#' ? 100 : ch === '.' ? -100 : 0; });
  });
  return { epoch: 0, version: 0, width, height, resolutionM: res, originXM: -1, originYM: 2, cells };
}

describe('cells', () => {
  it('cell (cx, cy) covers [origin + c·res, origin + (c+1)·res)', () => {
    const map = drawn(['....', '....']);
    assert.deepEqual(worldToCell(map, -1, 2), { cx: 0, cy: 0 });
    assert.deepEqual(worldToCell(map, -0.91, 2.19), { cx: 0, cy: 1 });
    assert.deepEqual(worldToCell(map, -1.0001, 2), { cx: -1, cy: 0 });
    const c = cellCenter(map, 3, 1);
    assert.ok(Math.abs(c.x + 0.65) < 1e-9 && Math.abs(c.y - 2.15) < 1e-9);
    assert.equal(cellIndexAt(map, -0.65, 2.15), 7);
    assert.equal(cellIndexAt(map, -0.55, 2.15), -1);
  });

  it('> 0 is occupied, < 0 free, 0 unknown', () => {
    assert.equal(cellState(1), 'occupied');
    assert.equal(cellState(-1), 'free');
    assert.equal(cellState(0), 'unknown');
  });

  it('counts and bounds only the known cells', () => {
    const map = drawn(['      ', '  .#  ', '  ..  ', '      ']);
    assert.deepEqual(countCells(map), { free: 3, occupied: 1, unknown: 20 });
    const b = /** @type {import('../../../web/grid.js').Bounds} */ (knownBounds(map));
    assert.ok(Math.abs(b.minX + 0.8) < 1e-9 && Math.abs(b.maxX + 0.6) < 1e-9);
    assert.ok(Math.abs(b.minY - 2.1) < 1e-9 && Math.abs(b.maxY - 2.3) < 1e-9);
    assert.equal(knownBounds(drawn(['   '])), null);
  });
});

describe('free distance ahead', () => {
  it('stops at the first cell that is not known free', () => {
    const map = drawn(['........#.', '.....  ...'], 0.1);
    const row1 = { x: -1 + 0.05, y: 2.15, theta: 0 };
    assert.ok(Math.abs(freeDistanceAheadM(map, row1, 5) - 0.75) < 0.03);
    const row0 = { x: -1 + 0.05, y: 2.05, theta: 0 };
    assert.ok(Math.abs(freeDistanceAheadM(map, row0, 5) - 0.45) < 0.03);
    assert.equal(freeDistanceAheadM(map, row1, 0.3), 0.3);
  });
});
