// @ts-check
// The camera panel's and the landmark layer's pure parts: how landmarks are drawn and read,
// the detections drawn over a frame (on a context that records its calls), and the decoder
// that keeps only the newest frame.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import {
  CONE_COLOURS, CRATE_FILL, CRATE_SIZE_M, LatestFrameDecoder, TENTATIVE_ALPHA, coneColour, describeLandmark, drawDetections,
  landmarkStyle, tagLabel,
} from '../../../web/perception.js';
import { drawLandmarks } from '../../../web/overlays.js';
import { cameraFacts } from '../../../web/camerapanel.js';

/** @typedef {import('../../../web/protocol.js').Landmark} Landmark */

/**
 * A 2-D context that records what is called on it and what is set, in order.
 * @returns {{ctx: CanvasRenderingContext2D, calls: Array<[string, ...any[]]>}}
 */
function recorder() {
  /** @type {Array<[string, ...any[]]>} */
  const calls = [];
  /** @type {Record<string | symbol, any>} */
  const props = {};
  const ctx = new Proxy(props, {
    get(_, key) {
      if (key === 'measureText') return (/** @type {string} */ t) => ({ width: 6 * t.length });
      if (key in props) return props[key];
      return (/** @type {any[]} */ ...args) => { calls.push([String(key), ...args]); };
    },
    set(_, key, value) {
      props[key] = value;
      calls.push([`=${String(key)}`, value]);
      return true;
    },
  });
  return { ctx: /** @type {CanvasRenderingContext2D} */ (/** @type {unknown} */ (ctx)), calls };
}

/** @param {Partial<Landmark>} l @returns {Landmark} */
const landmark = (l) => ({
  id: 1, kind: 'crate', tagIds: [1, 2], colour: null, x: 1, y: 2, stdM: 0.01, sightings: 5, confirmed: true, ...l,
});

describe('landmarks as drawn', () => {
  it('a crate is a square of its size labelled with its tags, filled with its cone\'s colour', () => {
    const s = landmarkStyle(landmark({ colour: 'red' }), 100);
    assert.equal(s.shape, 'square');
    assert.equal(s.halfPx, (CRATE_SIZE_M / 2) * 100);
    assert.equal(s.fill, CONE_COLOURS.red);
    assert.equal(s.label, '1 & 2');
    assert.equal(s.alpha, 1);
    assert.equal(s.sigmaPx, 2);
    assert.equal(landmarkStyle(landmark({}), 100).fill, CRATE_FILL, 'no cone seen on it');
  });

  it('a cone is a circle in its colour; tentative ones fade; nothing shrinks to nothing', () => {
    const s = landmarkStyle(landmark({ kind: 'cone', colour: 'Yellow', tagIds: [], confirmed: false }), 2);
    assert.deepEqual([s.shape, s.fill, s.alpha, s.label], ['circle', CONE_COLOURS.yellow, TENTATIVE_ALPHA, '']);
    assert.ok(s.halfPx >= 4);
    assert.equal(landmarkStyle(landmark({ stdM: NaN }), 100).sigmaPx, 0);
    assert.equal(coneColour('purple'), coneColour(null));
    assert.equal(tagLabel([]), '?');
  });

  it('read as a line of the list, tentative ones with their sightings', () => {
    assert.equal(describeLandmark(landmark({ colour: 'red', x: 14.4, y: 10, stdM: 0.004, sightings: 12 })),
      'crate 1 & 2, red cone at (14.40, 10.00) m ± 8 mm, 12 sightings');
    assert.equal(describeLandmark(landmark({ kind: 'cone', colour: 'blue', tagIds: [], sightings: 1, confirmed: false, stdM: NaN })),
      'blue cone at (1.00, 2.00) m, 1 sighting (tentative)');
  });

  it('the map layer: squares and circles where the landmarks are, 2σ circles, confirmed ones on top', () => {
    const { ctx, calls } = recorder();
    const T = { k: 100, ox: 50, oy: 400 };
    drawLandmarks(ctx, T, [
      landmark({ id: 1, confirmed: true, colour: 'green' }),
      landmark({ id: 2, kind: 'cone', colour: 'blue', tagIds: [], x: 3, y: 1, stdM: 0.05, confirmed: false }),
    ]);
    const rects = calls.filter((c) => c[0] === 'rect');
    assert.deepEqual(rects, [['rect', 50 + 100 - 7.5, 400 - 200 - 7.5, 15, 15]]);
    const arcs = calls.filter((c) => c[0] === 'arc').map((c) => c.slice(1, 4));
    // The tentative cone first (its 2σ circle of 10 px, then the cone), then the crate's 2σ (2 px: not drawn).
    assert.deepEqual(arcs, [[350, 300, 10], [350, 300, 5]]);
    const alphas = calls.filter((c) => c[0] === '=globalAlpha').map((c) => c[1]);
    assert.deepEqual(alphas, [TENTATIVE_ALPHA, 1, 1]);
    assert.ok(calls.some((c) => c[0] === 'fillText' && c[1] === '1 & 2'));
    assert.ok(calls.some((c) => c[0] === '=fillStyle' && c[1] === CONE_COLOURS.green));
  });
});

describe('detections over a frame', () => {
  /** @type {import('../../../web/types.js').CameraInfo} */
  const info = {
    seq: 4, time_us: 1, camera: 'sim', width: 640, height: 480, process_ms: 12.3, sightings: 1,
    tags: [
      { id: 5, hamming: 0, decision_margin: 80, center_px: [110, 110], corners_px: [[100, 100], [120, 100], [120, 120], [100, 120]], pose: null, crate_centre: [1, 2] },
      { id: 6, hamming: 1, decision_margin: 20, center_px: [310, 110], corners_px: [[300, 100], [320, 100], [320, 120], [300, 120]], pose: null, crate_centre: null },
    ],
    cones: [{ colour: 'red', bbox_px: [10, 20, 30, 60], base_px: [20, 60], area_px: 300, confidence: 0.9, on_tag: 5, position: null }],
  };

  it('tags as quads with their ids (a dot for the one that placed its crate), cones as boxes in their colour', () => {
    const { ctx, calls } = recorder();
    drawDetections(ctx, info, 0.5);
    const moves = calls.filter((c) => c[0] === 'moveTo').map((c) => c.slice(1));
    assert.deepEqual(moves.slice(0, 1), [[50, 50]], 'the first tag, scaled by 0.5');
    const labels = calls.filter((c) => c[0] === 'fillText').map((c) => c[1]);
    assert.deepEqual(labels, ['tag 5 · crate', 'tag 6', 'red 0.90 on 5']);
    const dots = calls.filter((c) => c[0] === 'arc');
    assert.equal(dots.length, 1, 'only the tag that placed its crate gets a dot');
    assert.deepEqual(dots[0].slice(1, 3), [55, 55]);
    assert.deepEqual(calls.filter((c) => c[0] === 'strokeRect'), [['strokeRect', 5, 10, 10, 20]]);
    const dashes = calls.filter((c) => c[0] === 'setLineDash').map((c) => c[1].length);
    assert.deepEqual(dashes, [0, 0, 2, 0], 'the unplaced tag is dashed');
  });
});

describe('detection labels', () => {
  it('stay on the frame: a tag\'s below its quad, a cone\'s above its box, pushed in from the edges', () => {
    const { ctx, calls } = recorder();
    drawDetections(ctx, {
      seq: 1, time_us: 0, camera: 'sim', width: 640, height: 480, process_ms: 1, sightings: 0,
      tags: [{ id: 9, hamming: 0, decision_margin: 50, center_px: [20, 465], corners_px: [[10, 450], [30, 450], [30, 478], [10, 478]], pose: null, crate_centre: null }],
      cones: [{ colour: 'yellow', bbox_px: [620, 0, 640, 30], base_px: [630, 30], area_px: 400, confidence: 0.5, on_tag: null, position: null }],
    }, 0.5);
    const boxes = calls.filter((c) => c[0] === 'fillRect').map((c) => c.slice(1));
    // 'tag 9' is 36 px wide here; below the quad would be past the bottom (240): it sits on it.
    assert.deepEqual(boxes[0], [5, 225, 36, 15]);
    // 'yellow 0.50' (72 px) at the top right corner.
    assert.deepEqual(boxes[1], [248, 0, 72, 15]);
  });
});

describe('the frame decoder', () => {
  it('drops frames that arrive while one decodes, and closes the image a newer one replaces', async () => {
    /** @type {Array<(v: any) => void>} */
    const pending = [];
    /** @type {number[]} */
    const closed = [];
    /** @type {number[]} */
    const shown = [];
    const d = new LatestFrameDecoder(
      /** @param {number} n */ (n) => new Promise((resolve) => pending.push(() => resolve({ width: n, height: 1, close: () => closed.push(n) }))),
      (image, n) => shown.push(n),
    );
    assert.equal(d.offer(1), true);
    assert.equal(d.offer(2), false);
    assert.equal(d.offer(3), false);
    pending.shift()?.(undefined);
    await new Promise((r) => setTimeout(r, 0));
    assert.deepEqual(shown, [1]);
    assert.equal(d.offer(4), true);
    pending.shift()?.(undefined);
    await new Promise((r) => setTimeout(r, 0));
    assert.deepEqual(shown, [1, 4]);
    assert.deepEqual(closed, [1]);
    assert.deepEqual([d.decoded, d.dropped], [2, 2]);
    d.clear();
    assert.deepEqual(closed, [1, 4]);
    assert.equal(d.current, null);
  });

  it('a frame that does not decode is counted and frees the decoder', async () => {
    const d = new LatestFrameDecoder(() => Promise.reject(new Error('bad JPEG')), () => {});
    d.offer(1);
    await new Promise((r) => setTimeout(r, 0));
    assert.equal(d.failed, 1);
    assert.equal(d.offer(2), true);
  });
});

describe('the camera facts', () => {
  it('say the camera, the frame, the processing time, the rates and what was found', () => {
    const shot = {
      seq: 4, jpeg: new Uint8Array(0), receivedMs: 1000,
      info: {
        seq: 4, time_us: 1, camera: 'sim', width: 640, height: 480, process_ms: 12.34, sightings: 1, cones: [],
        tags: [{ id: 5, hamming: 0, decision_margin: 80, center_px: /** @type {[number, number]} */ ([1, 1]), corners_px: [], pose: null, crate_centre: /** @type {[number, number]} */ ([1, 2]) }],
      },
    };
    assert.deepEqual(cameraFacts(shot, { shownFps: 9.96, receivedFps: 15, dropped: 3, nowMs: 1500 }), [
      ['camera', 'sim, 640 × 480'],
      ['frame', 'seq 4, 0.5 s ago'],
      ['processing', '12.3 ms'],
      ['rate', '10.0 fps shown, 15.0 received, 3 dropped'],
      ['found', '1 tag (1 placing a crate), 0 cones, 1 sighting'],
    ]);
    assert.deepEqual(cameraFacts(null, { shownFps: 0, receivedFps: 0, dropped: 0, nowMs: 0 }), []);
  });
});
