// @ts-check
// The camera and the landmarks against a real server: the REST endpoints, the Camera tab
// showing the simulated camera's frames as they come, and the landmark layer on the map. The
// built-in warehouse world (crates with AprilTags, cones) when the binary has it, else the
// default world, where the camera sees no landmarks and that part checks that none are shown.
// One server, at --speed 2.

import { after, before, describe, it } from 'node:test';
import assert from 'node:assert/strict';
import {
  eventually, freezeView, launchBrowser, mapTransform, openDashboard, rest, screenshot, startServer, unexpectedErrors,
} from './harness.mjs';

/** @type {import('./harness.mjs').Server} */
let server;
/** @type {import('playwright-core').Browser} */
let browser;
/** @type {import('./harness.mjs').Dashboard} */
let dash;
/** Whether the server runs the warehouse world. */
let warehouse = false;

/** @returns {Promise<{frames: number, received: number, width: number, height: number}>} */
const canvasState = () => dash.page.evaluate(() => {
  const c = /** @type {HTMLCanvasElement} */ (document.getElementById('camera-canvas'));
  const r = c.getBoundingClientRect();
  return { frames: Number(c.dataset.frames), received: Number(c.dataset.received), width: r.width, height: r.height };
});

describe('the camera and the landmarks', () => {
  before(async () => {
    try {
      server = await startServer({ speed: 2, world: 'warehouse' });
      warehouse = true;
    } catch (e) {
      console.log(`# no warehouse world in this binary, the default world instead (${String(e).split('\n')[0]})`);
      server = await startServer({ speed: 2 });
    }
    browser = await launchBrowser();
    dash = await openDashboard(browser, server.url);
  });
  after(async () => {
    await browser?.close();
    await server?.stop();
  });

  it('the REST endpoints: the newest frame\'s detections, the JPEG, the landmarks', async () => {
    const camera = await eventually(async () => {
      const r = await rest(server.url, 'GET', '/api/camera');
      return r.status === 200 ? r.json : null;
    }, { timeoutMs: 20000, what: 'GET /api/camera to have a frame' });
    assert.ok(Number.isInteger(camera.seq) && camera.width > 0 && camera.height > 0, JSON.stringify(camera));
    assert.ok(Array.isArray(camera.tags) && Array.isArray(camera.cones), JSON.stringify(camera));
    const jpeg = await fetch(`${server.url}/api/camera/frame.jpg`);
    assert.equal(jpeg.status, 200);
    assert.equal(jpeg.headers.get('content-type'), 'image/jpeg');
    const bytes = new Uint8Array(await jpeg.arrayBuffer());
    assert.deepEqual([bytes[0], bytes[1]], [0xff, 0xd8], 'a JPEG starts with SOI');
    const landmarks = (await rest(server.url, 'GET', '/api/landmarks')).json;
    assert.ok(Array.isArray(landmarks.landmarks) && Array.isArray(landmarks.report) && landmarks.frames >= 0, JSON.stringify(landmarks));
  });

  it('the Camera tab shows the frames as they come, with the processing time and the rate', async () => {
    const { page } = dash;
    await page.click('[data-tab="camera"]');
    const first = await eventually(async () => {
      const s = await canvasState();
      return s.frames > 0 && s.width > 0 && s.height > 0 ? s : null;
    }, { timeoutMs: 20000, what: 'a camera frame on the canvas' });
    await eventually(async () => (await canvasState()).frames >= first.frames + 3, { timeoutMs: 10000, what: 'the frame counter to rise' });
    assert.equal(await page.isVisible('#camera-none'), false, 'the no-camera note shows');
    // A real picture: not one flat colour.
    const spread = await page.evaluate(() => {
      const c = /** @type {HTMLCanvasElement} */ (document.getElementById('camera-canvas'));
      const d = /** @type {CanvasRenderingContext2D} */ (c.getContext('2d')).getImageData(0, 0, c.width, c.height).data;
      let min = 255, max = 0;
      for (let i = 0; i < d.length; i += 4 * 97) { const v = d[i] + d[i + 1] + d[i + 2]; min = Math.min(min, v); max = Math.max(max, v); }
      return max - min;
    });
    assert.ok(spread > 30, `the frame is flat (spread ${spread})`);
    const facts = await page.textContent('#camera-info') ?? '';
    assert.match(facts, /\d+ × \d+/);
    assert.match(facts, /[\d.]+ ms/);
    assert.match(facts, /[\d.]+ fps shown/);
    await screenshot(page, 'camera-live');
  });

  it('the landmarks: in the warehouse they arrive, are listed and drawn on the map; elsewhere there are none', async () => {
    const { page } = dash;
    await page.click('[data-tab="camera"]');
    if (!warehouse) {
      console.log('# not the warehouse: checking that no landmarks are shown');
      await page.waitForTimeout(1000);
      const r = (await rest(server.url, 'GET', '/api/landmarks')).json;
      assert.deepEqual(r.landmarks, [], 'landmarks in a world without crates');
      assert.equal(await page.locator('#landmark-list li').count(), 0);
      assert.equal(await page.textContent('#landmark-report'), '');
      return;
    }
    // Turn on the spot until the camera has placed a landmark.
    const turn = setInterval(() => { rest(server.url, 'POST', '/api/teleop', { vx: 0, wz: 0.8 }); }, 100);
    /** @type {any} */
    let landmark;
    try {
      landmark = await eventually(async () => (await rest(server.url, 'GET', '/api/landmarks')).json.landmarks[0],
        { timeoutMs: 30000, intervalMs: 250, what: 'a landmark' });
    } finally {
      clearInterval(turn);
      await rest(server.url, 'POST', '/api/teleop', { vx: 0, wz: 0 });
    }
    console.log(`# warehouse: landmark ${JSON.stringify(landmark)}`);
    await page.waitForSelector('#landmark-list li', { timeout: 5000 });
    const mean = Array.isArray(landmark.mean) ? landmark.mean : [landmark.mean.x, landmark.mean.y];
    await freezeView(page);
    const t = await mapTransform(page);
    const at = t.toPage(mean[0], mean[1]);
    /** @returns {Promise<number[]>} */
    const pixels = () => page.evaluate(([x, y]) => {
      const c = /** @type {HTMLCanvasElement} */ (document.getElementById('map'));
      const r = c.getBoundingClientRect();
      const k = c.width / r.width;
      return [.../** @type {CanvasRenderingContext2D} */ (c.getContext('2d')).getImageData(Math.round((x - r.left) * k) - 3, Math.round((y - r.top) * k) - 3, 7, 7).data];
    }, [at.px, at.py]);
    await page.waitForTimeout(300);
    const on = await pixels();
    await screenshot(page, 'camera-landmarks-map');
    await page.click('.layers summary');
    await page.uncheck('input[data-layer="landmarks"]');
    await page.waitForTimeout(300);
    const off = await pixels();
    await page.check('input[data-layer="landmarks"]');
    await page.click('.layers summary');
    const changed = on.filter((v, i) => Math.abs(v - off[i]) > 30).length;
    assert.ok(changed > 10, `the landmark layer changed only ${changed} channel values at (${mean}) on the map`);
  });

  it('no console errors (the probe of a camera with no frame yet may 404)', () => {
    assert.deepEqual(unexpectedErrors(dash.consoleErrors, [404]), []);
  });
});
