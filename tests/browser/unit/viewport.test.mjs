// @ts-check
// The map view's transform: world (y up) ↔ screen (y down), zoom about a point, fit, scale bar.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import {
  atLeast, fitBounds, gridSpacingM, niceFloor, panByPixels, scaleBar, screenToWorld, visibleBounds, worldToScreen,
  zoomAbout, MAX_PX_PER_M,
} from '../../../web/viewport.js';

const size = { width: 800, height: 600 };
const view = { centerXM: 1, centerYM: 2, pxPerM: 100 };
const close = (/** @type {number} */ a, /** @type {number} */ b, eps = 1e-9) => assert.ok(Math.abs(a - b) < eps, `${a} vs ${b}`);

describe('viewport', () => {
  it('puts the view centre at the canvas centre, with y up', () => {
    assert.deepEqual(worldToScreen(view, size, 1, 2), { sx: 400, sy: 300 });
    const p = worldToScreen(view, size, 2, 3);
    assert.deepEqual(p, { sx: 500, sy: 200 });
    const w = screenToWorld(view, size, p.sx, p.sy);
    close(w.x, 2);
    close(w.y, 3);
  });

  it('zooms about the pointer: the point under it stays put', () => {
    const before = screenToWorld(view, size, 123, 456);
    const zoomed = zoomAbout(view, size, 123, 456, 2.5);
    close(zoomed.pxPerM, 250);
    const after = screenToWorld(zoomed, size, 123, 456);
    close(after.x, before.x);
    close(after.y, before.y);
    assert.equal(zoomAbout(view, size, 0, 0, 1e9).pxPerM, MAX_PX_PER_M);
  });

  it('pans with the drag', () => {
    const moved = panByPixels(view, 50, -20);
    const p = worldToScreen(moved, size, 1, 2);
    close(p.sx, 450);
    close(p.sy, 280);
  });

  it('fits bounds inside the margins, centred in what they leave', () => {
    const bounds = { minX: 0, minY: 0, maxX: 3.05, maxY: 2.44 };
    const margins = { top: 56, right: 24, bottom: 48, left: 24 };
    const fitted = fitBounds(bounds, size, margins);
    const tl = worldToScreen(fitted, size, bounds.minX, bounds.maxY);
    const br = worldToScreen(fitted, size, bounds.maxX, bounds.minY);
    assert.ok(tl.sx >= 24 - 1e-9 && tl.sy >= 56 - 1e-9 && br.sx <= 776 + 1e-9 && br.sy <= 552 + 1e-9);
    // One pair of sides touches its margins.
    assert.ok(Math.abs(tl.sx - 24) < 1e-6 || Math.abs(tl.sy - 56) < 1e-6);
    close((tl.sx + br.sx) / 2, 24 + (800 - 48) / 2, 1e-6);
    close((tl.sy + br.sy) / 2, 56 + (600 - 104) / 2, 1e-6);
    const vis = visibleBounds(fitted, size);
    assert.ok(vis.minX <= 0 && vis.maxX >= 3.05 && vis.minY <= 0 && vis.maxY >= 2.44);
  });

  it('grows small bounds to a minimum side', () => {
    assert.deepEqual(atLeast({ minX: 1, minY: 1, maxX: 1.5, maxY: 4 }, 2), { minX: 0.25, minY: 1, maxX: 2.25, maxY: 4 });
  });

  it('picks 1-2-5 lengths for the scale bar and the grid', () => {
    assert.equal(niceFloor(0.7), 0.5);
    assert.equal(niceFloor(0.5), 0.5);
    assert.equal(niceFloor(19), 10);
    assert.equal(niceFloor(2), 2);
    assert.deepEqual(scaleBar(100, 140), { lengthM: 1, px: 100, label: '1 m' });
    assert.equal(scaleBar(400, 140).label, '20 cm');
    for (const pxPerM of [3, 17, 80, 100, 333, 1500]) {
      const step = gridSpacingM(pxPerM, 40);
      assert.ok(step * pxPerM >= 40 - 1e-9, `${step} m at ${pxPerM} px/m`);
      assert.ok(step * pxPerM < 40 * 2.6, `${step} m at ${pxPerM} px/m is too sparse`);
    }
  });
});
