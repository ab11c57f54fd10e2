// @ts-check
// The Camera tab and the landmark layer in headless Chromium against a scripted server: the
// page's files come from web/ and playwright answers its REST calls and plays the WebSocket
// (docs/api.md's camera and landmarks streams, frame type 5), so every case is under the
// test's control and no botlab binary is needed: no camera, then frames with tags and cones
// drawn on them, a flood of frames dropped rather than queued, the landmarks list and the
// course printout with Copy, the landmarks drawn on the map.

import { after, before, describe, it } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import path from 'node:path';
import { REPO, VIEWPORT, eventually, launchBrowser, mapTransform, screenshot, unexpectedErrors } from './harness.mjs';
import { encodeCameraFrame, encodeKeyframe, syntheticMaze } from '../../../web/synthetic.js';

const ORIGIN = 'http://localhost:5999';
const TYPES = /** @type {Record<string, string>} */ ({
  '.html': 'text/html', '.js': 'text/javascript', '.css': 'text/css', '.svg': 'image/svg+xml',
});

const STATUS = {
  time_s: 1, control_hz: 50, estop: false, paused: null, teleop: false, contacts: 0, failure: null,
  link: { kind: 'sim', connected: true, lidar_connected: true, telemetry_hz: 220, scan_hz: 8, dropped_frames: 0, garbage_bytes: 0, frames: 0, firmware: 'botlab', lidar: null, last_error: null },
  slam: { mode: 'full', n_eff: 300, particles: 300, scans: 10, scans_dropped: 0, update_ms: 1, global: false },
  pose: { x: 0, y: 0, theta: 0 },
  truth: { x: 0, y: 0, theta: 0 },
  navigation: { state: 'idle' },
  exploration: { available: false },
};

/** A 640 × 480 frame, as the sim's camera sends them. */
const WIDTH = 640, HEIGHT = 480;
/** The red cone's box on the frame, px. */
const CONE_BOX = [400, 200, 460, 320];

/** @param {number} seq */
function cameraMessage(seq) {
  return {
    seq, time_us: seq * 100000, camera: 'sim', width: WIDTH, height: HEIGHT, process_ms: 12.3, sightings: 1,
    tags: [
      { id: 5, hamming: 0, decision_margin: 80.1, center_px: [200, 240], corners_px: [[160, 200], [240, 200], [240, 280], [160, 280]], pose: null, crate_centre: [0.3, 0.3] },
      { id: 6, hamming: 0, decision_margin: 20.5, center_px: [560, 100], corners_px: [[540, 80], [580, 80], [580, 120], [540, 120]], pose: null, crate_centre: null },
    ],
    cones: [{ colour: 'red', bbox_px: CONE_BOX, base_px: [430, 320], area_px: 3000, confidence: 0.9, on_tag: null, position: [0.9, -0.3] }],
  };
}

const LANDMARKS = {
  frames: 40,
  landmarks: [
    {
      id: 1, kind: { type: 'crate', ids: [1, 2], colour: 'green' }, mean: { x: 0.3, y: 0.3 }, std_m: 0.004, covariance_m2: [[1.6e-5, 0], [0, 9e-6]],
      sightings: 12, frames: 9, outliers: 0, first_seen_s: 1, last_seen_s: 4, confirmed: true,
    },
    {
      id: 2, kind: { type: 'cone', colour: 'blue' }, mean: { x: 0.9, y: -0.3 }, std_m: 0.03, covariance_m2: [[9e-4, 0], [0, 4e-4]],
      sightings: 2, frames: 2, outliers: 0, first_seen_s: 3, last_seen_s: 4, confirmed: false,
    },
  ],
  report: ['Pos: (0.3, 0.3), ID: 1 & 2, Color: Green'],
};

/**
 * The scripted server: what it answers and what it streams, changed by the tests.
 * @typedef {object} Script
 * @property {boolean} camera whether /api/camera has a frame and frames stream
 * @property {number} fps frames per second streamed
 * @property {unknown} landmarks
 * @property {Buffer} jpeg
 * @property {number} seq
 */

/** @type {import('playwright-core').Browser} */
let browser;
/** @type {import('playwright-core').Page} */
let page;
/** @type {string[]} */
const consoleErrors = [];
/** @type {Script} */
const script = { camera: false, fps: 10, landmarks: { frames: 0, landmarks: [], report: [] }, jpeg: Buffer.alloc(0), seq: 0 };
/** @type {ReturnType<typeof setTimeout> | null} */
let streamTimer = null;

/**
 * A JPEG made by Chromium itself: grey, a black square where the first tag is, a red block
 * where the cone is.
 * @param {import('playwright-core').Page} p
 */
async function makeJpeg(p) {
  const bytes = await p.evaluate(async ([w, h, box]) => {
    const c = new OffscreenCanvas(w, h);
    const g = /** @type {OffscreenCanvasRenderingContext2D} */ (c.getContext('2d'));
    g.fillStyle = '#b0b4ba';
    g.fillRect(0, 0, w, h);
    g.fillStyle = '#000';
    g.fillRect(160, 200, 80, 80);
    g.fillStyle = '#d02020';
    g.fillRect(box[0] + 10, box[1] + 10, box[2] - box[0] - 20, box[3] - box[1] - 20);
    const blob = await c.convertToBlob({ type: 'image/jpeg', quality: 0.8 });
    return [...new Uint8Array(await blob.arrayBuffer())];
  }, /** @type {[number, number, number[]]} */ ([WIDTH, HEIGHT, CONE_BOX]));
  return Buffer.from(bytes);
}

describe('the camera tab against a scripted server', () => {
  before(async () => {
    browser = await launchBrowser();
    const context = await browser.newContext({ viewport: VIEWPORT });
    await context.grantPermissions(['clipboard-read', 'clipboard-write'], { origin: ORIGIN });
    page = await context.newPage();
    page.on('console', (m) => { if (m.type() === 'error') consoleErrors.push(m.text()); });
    page.on('pageerror', (e) => consoleErrors.push(`uncaught: ${e.message}`));
    script.jpeg = await makeJpeg(page);
    await context.route(`${ORIGIN}/**`, async (route) => {
      const url = new URL(route.request().url());
      const json = (/** @type {number} */ status, /** @type {unknown} */ body) => route.fulfill({ status, contentType: 'application/json', body: JSON.stringify(body) });
      switch (url.pathname) {
        case '/api/status': return json(200, STATUS);
        case '/api/landmarks': return json(200, script.landmarks);
        case '/api/camera':
          return script.camera ? json(200, cameraMessage(script.seq))
            : json(404, { error: { code: 'no_frame', message: 'the camera is off (--camera off)' } });
        default: {
          const name = url.pathname === '/' ? 'index.html' : url.pathname.slice(1);
          const file = path.join(REPO, 'web', path.basename(name));
          try {
            return route.fulfill({ status: 200, contentType: TYPES[path.extname(file)] ?? 'application/octet-stream', body: readFileSync(file) });
          } catch {
            return route.fulfill({ status: 404, contentType: 'text/plain', body: 'not found' });
          }
        }
      }
    });
    await page.routeWebSocket(`${ORIGIN.replace('http', 'ws')}/ws`, (ws) => {
      ws.send(JSON.stringify({ type: 'status', status: STATUS }));
      ws.send(Buffer.from(encodeKeyframe(syntheticMaze(60, 60))));
      ws.onMessage(() => {});
      const tick = () => {
        ws.send(JSON.stringify({ type: 'status', status: STATUS }));
        if (script.camera) {
          script.seq++;
          ws.send(JSON.stringify({ type: 'camera', camera: cameraMessage(script.seq) }));
          ws.send(Buffer.from(encodeCameraFrame(script.seq, script.jpeg)));
          ws.send(JSON.stringify({ type: 'landmarks', landmarks: script.landmarks }));
        }
        streamTimer = setTimeout(tick, 1000 / script.fps);
      };
      tick();
    });
    await page.goto(ORIGIN);
    await page.waitForSelector('#conn-pill[data-state="open"]', { timeout: 10000 });
    await page.waitForFunction(() => Number(document.getElementById('map-info')?.dataset.known ?? 0) > 0, null, { timeout: 10000 });
  });
  after(async () => {
    if (streamTimer) clearTimeout(streamTimer);
    await browser?.close();
  });

  /** @returns {Promise<{frames: number, received: number, width: number, height: number}>} */
  const canvasState = () => page.evaluate(() => {
    const c = /** @type {HTMLCanvasElement} */ (document.getElementById('camera-canvas'));
    const r = c.getBoundingClientRect();
    return { frames: Number(c.dataset.frames), received: Number(c.dataset.received), width: r.width, height: r.height };
  });

  it('without a camera says why, from GET /api/camera', async () => {
    await page.click('[data-tab="camera"]');
    await eventually(async () => /No camera: the camera is off/.test(await page.textContent('#camera-none') ?? ''), { what: 'the no-camera note' });
    assert.equal(await page.isVisible('#camera-none'), true);
    assert.equal((await canvasState()).frames, 0);
    assert.equal(await page.textContent('#landmark-report'), '');
    assert.equal(await page.isDisabled('#report-copy'), true, 'Copy with nothing to copy');
    await screenshot(page, 'camera-01-no-camera');
  });

  it('shows the frames, scaled to the panel, with the tags and cones drawn on them', async () => {
    script.camera = true;
    const first = await eventually(async () => { const s = await canvasState(); return s.frames > 0 ? s : null; }, { what: 'a frame' });
    const later = await eventually(async () => { const s = await canvasState(); return s.frames >= first.frames + 5 ? s : null; }, { what: 'the frame counter to rise' });
    const panel = await page.evaluate(() => /** @type {HTMLElement} */ (document.getElementById('tab-camera')).clientWidth);
    assert.ok(later.width > 300 && later.width <= panel, `the frame is ${later.width} px wide in a ${panel} px panel`);
    assert.ok(Math.abs(later.height - (later.width * HEIGHT) / WIDTH) < 1.5, `not 4:3: ${later.width} × ${later.height}`);
    await eventually(async () => !(await page.isVisible('#camera-none')), { what: 'the note to go' });
    // The pixels: the cone's box edge is drawn in the cone's red, the tag's quad in cyan, and
    // the frame itself is there (grey inside the image, away from the detections).
    const px = await page.evaluate(([box]) => {
      const c = /** @type {HTMLCanvasElement} */ (document.getElementById('camera-canvas'));
      const g = /** @type {CanvasRenderingContext2D} */ (c.getContext('2d'));
      const k = c.width / 640;
      const at = (/** @type {number} */ x, /** @type {number} */ y) => [...g.getImageData(Math.round(x * k), Math.round(y * k), 1, 1).data];
      return { coneEdge: at(box[0], (box[1] + box[3]) / 2), tagEdge: at(160, 240), grey: at(320, 400) };
    }, [CONE_BOX]);
    assert.ok(px.coneEdge[0] > 180 && px.coneEdge[1] < 90, `cone box edge ${px.coneEdge}`);
    assert.ok(px.tagEdge[2] > 180 && px.tagEdge[1] > 150 && px.tagEdge[0] < 100, `tag quad ${px.tagEdge}`);
    assert.ok(Math.abs(px.grey[0] - 0xb0) < 20 && Math.abs(px.grey[2] - 0xba) < 20, `frame pixel ${px.grey}`);
    const facts = await page.textContent('#camera-info') ?? '';
    assert.match(facts, /sim, 640 × 480/);
    assert.match(facts, /12\.3 ms/);
    assert.match(facts, /2 tags \(1 placing a crate\), 1 cone, 1 sighting/);
    assert.match(facts, /fps shown/);
    await screenshot(page, 'camera-02-frames');
  });

  it('a flood of frames is dropped, not queued: the page shows the newest and memory stays flat', async () => {
    script.fps = 200;
    const s0 = await canvasState();
    await page.waitForTimeout(3000);
    const s1 = await canvasState();
    script.fps = 10;
    const received = s1.received - s0.received, shown = s1.frames - s0.frames;
    console.log(`# flood: ${received} received, ${shown} shown`);
    assert.ok(received > 100, `only ${received} frames arrived`);
    // As many as the browser decodes one after the other (few on a loaded 2-core machine).
    assert.ok(shown >= 3 && shown < received / 2, `${shown} of ${received} frames shown`);
    // The frame on screen is the newest one sent, give or take the last few in flight.
    await page.waitForTimeout(500);
    const seqShown = Number(/seq (\d+)/.exec(await page.textContent('#camera-info') ?? '')?.[1]);
    assert.ok(script.seq - seqShown <= 10, `shows seq ${seqShown} of ${script.seq}`);
    const heap = await page.evaluate(() => /** @type {any} */ (performance).memory?.usedJSHeapSize ?? 0);
    assert.ok(heap < 200e6, `JS heap ${heap}`);
  });

  it('lists the landmarks, confirmed ones bold, tentative ones grey, and copies the printout', async () => {
    script.landmarks = LANDMARKS;
    await page.waitForSelector('#landmark-list li[data-confirmed="false"]');
    const items = await page.$$eval('#landmark-list li', (lis) => lis.map((li) => ({
      text: li.textContent, confirmed: li.dataset.confirmed, weight: getComputedStyle(li).fontWeight, colour: getComputedStyle(li).color,
    })));
    assert.equal(items.length, 2);
    assert.equal(items[0].text, 'crate 1 & 2, green cone at (0.30, 0.30) m ± 8 mm, 12 sightings');
    assert.equal(items[0].weight, '700');
    assert.match(items[1].text ?? '', /blue cone at \(0\.90, -0\.30\) m ± 60 mm, 2 sightings \(tentative\)/);
    assert.notEqual(items[1].weight, '700');
    assert.notEqual(items[1].colour, items[0].colour);
    assert.equal(await page.textContent('#landmark-report'), 'Pos: (0.3, 0.3), ID: 1 & 2, Color: Green');
    assert.match(await page.textContent('#landmark-summary') ?? '', /1 confirmed, 1 tentative, from 40 frames/);
    await page.click('#report-copy');
    await eventually(async () => /Copied 1 lines?/.test(await page.textContent('#report-status') ?? ''), { what: 'the copy' });
    assert.equal(await page.evaluate(() => navigator.clipboard.readText()), 'Pos: (0.3, 0.3), ID: 1 & 2, Color: Green');
    await screenshot(page, 'camera-03-landmarks');
  });

  it('draws the landmarks on the map as a layer that can be switched off', async () => {
    await page.click('[data-view="free"]');
    await page.click('#fit');
    const t = await mapTransform(page);
    const crate = t.toPage(0.3, 0.3);
    /** @returns {Promise<number[]>} */
    const pixel = () => page.evaluate(([x, y]) => {
      const c = /** @type {HTMLCanvasElement} */ (document.getElementById('map'));
      const r = c.getBoundingClientRect();
      const k = c.width / r.width;
      return [.../** @type {CanvasRenderingContext2D} */ (c.getContext('2d')).getImageData(Math.round((x - r.left) * k), Math.round((y - r.top) * k), 1, 1).data];
    }, [crate.px, crate.py]);
    const on = await eventually(async () => { const p = await pixel(); return p[1] > 120 && p[0] < 90 ? p : null; }, { what: 'the green crate on the map' });
    await screenshot(page, 'camera-04-map-landmarks');
    await page.click('.layers summary');
    await page.uncheck('input[data-layer="landmarks"]');
    const off = await eventually(async () => { const p = await pixel(); return p[1] > 120 && p[0] < 90 ? null : p; }, { what: 'the crate to go with its layer' });
    assert.notDeepEqual(on, off);
    await page.check('input[data-layer="landmarks"]');
    await page.click('.layers summary');
    assert.deepEqual(unexpectedErrors(consoleErrors, [404]), [], "only the no-camera probe's 404");
  });
});
