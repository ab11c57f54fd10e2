// @ts-check
// The dashboard as it loads: no console errors, the layout at 1280 × 800, the map appearing and
// growing, the exploration buttons, the SLAM panel and the map files, and the renderer's
// benchmark. One server, at --speed 3.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync, readdirSync, writeFileSync } from 'node:fs';
import path from 'node:path';
import {
  ARTIFACTS, REPO, VIEWPORT, dashboardFixture, eventually, mapTransform, rest, screenshot, status,
  unexpectedErrors, waitForText, worldAt,
} from './harness.mjs';

const suite = dashboardFixture(3);

/** @returns {Promise<number>} known cells, as the page's map panel counts them */
const knownOnPage = () => suite.dash.page.evaluate(() => Number(document.getElementById('map-info')?.dataset.known ?? 0));

describe('the dashboard', () => {

  it('loads with no console errors and fits 1280 × 800 without scrolling the map off', async () => {
    const { page } = suite.dash;
    await page.waitForTimeout(1500);
    assert.deepEqual(suite.dash.consoleErrors, []);
    const layout = await page.evaluate(() => ({
      scrollW: document.documentElement.scrollWidth,
      scrollH: document.documentElement.scrollHeight,
      map: document.getElementById('map')?.getBoundingClientRect().toJSON(),
      side: document.getElementById('side')?.getBoundingClientRect().toJSON(),
      status: document.getElementById('statusbar')?.getBoundingClientRect().toJSON(),
    }));
    assert.ok(layout.scrollW <= VIEWPORT.width && layout.scrollH <= VIEWPORT.height, `the page scrolls: ${JSON.stringify(layout)}`);
    assert.ok(layout.map.left >= 0 && layout.map.top >= 0 && layout.map.right <= VIEWPORT.width && layout.map.bottom <= VIEWPORT.height);
    assert.ok(layout.map.width >= 800 && layout.map.height >= 650, `the map is only ${layout.map.width} × ${layout.map.height}`);
    assert.ok(layout.status.bottom <= VIEWPORT.height && layout.side.right <= VIEWPORT.width);
    await screenshot(page, '01-loaded');
  });

  it('serves the web/ files it was built with', async () => {
    const dir = path.join(REPO, 'web');
    for (const name of readdirSync(dir)) {
      const r = await fetch(`${suite.server.url}/${name}`);
      assert.equal(r.status, 200, name);
      const served = Buffer.from(await r.arrayBuffer());
      assert.ok(served.equals(readFileSync(path.join(dir, name))),
        `${name} differs from web/: rebuild with cargo build --release -p botlab-server`);
    }
  });

  it('shows the map, and the map grows as the robot sees more', async () => {
    const { page } = suite.dash;
    const k0 = await knownOnPage();
    assert.ok(k0 > 100, `only ${k0} known cells`);
    // Free cells are drawn near-white: count them on the canvas itself.
    const whitePixels = await page.evaluate(() => {
      const c = /** @type {HTMLCanvasElement} */ (document.getElementById('map'));
      const d = /** @type {CanvasRenderingContext2D} */ (c.getContext('2d')).getImageData(0, 0, c.width, c.height).data;
      let n = 0;
      for (let i = 0; i < d.length; i += 4) if (d[i] > 235 && d[i + 1] > 235 && d[i + 2] > 235) n++;
      return n;
    });
    assert.ok(whitePixels > 10000, `only ${whitePixels} free-cell pixels on the canvas`);
    // Drive along the first corridor (0.9 m of it is free ahead of the start pose) so the lidar
    // sees round the corner; stop as soon as the map has grown.
    const drive = setInterval(() => { rest(suite.server.url, 'POST', '/api/teleop', { vx: 0.15, wz: 0 }); }, 100);
    const startedMs = Date.now();
    try {
      await eventually(async () => (await knownOnPage()) > k0 * 1.05 + 20 || Date.now() - startedMs > 1500,
        { timeoutMs: 3000, what: 'driving' });
      clearInterval(drive);
      await rest(suite.server.url, 'POST', '/api/teleop', { vx: 0, wz: 0 });
      await eventually(async () => (await knownOnPage()) > k0 * 1.05 + 20, { timeoutMs: 5000, what: `the known area to grow from ${k0} cells` });
    } finally {
      clearInterval(drive);
      await rest(suite.server.url, 'POST', '/api/teleop', { vx: 0, wz: 0 });
    }
    // The page holds the server's map: the same number of known cells, give or take the last
    // deltas. SLAM may still be integrating the last scans, so compare until the two agree.
    const deadline = Date.now() + 5000;
    for (;;) {
      const text = await (await fetch(`${suite.server.url}/api/map.map`)).text();
      const serverKnown = text.split('\n').slice(1).join(' ').trim().split(/\s+/).filter((v) => v !== '0').length;
      const pageKnown = await knownOnPage();
      const agree = Math.abs(serverKnown - pageKnown) < 0.1 * serverKnown;
      if (agree || Date.now() > deadline) {
        assert.ok(agree, `page ${pageKnown} vs server ${serverKnown} known cells`);
        break;
      }
      await new Promise((r) => setTimeout(r, 200));
    }
    await screenshot(page, '02-map-grown');
  });

  it('the wheel zooms about the pointer, a drag pans, Follow centres the robot', async () => {
    const { page } = suite.dash;
    await page.click('[data-view="free"]');
    const before = await mapTransform(page);
    const at = { px: before.box.x + before.box.width * 0.4, py: before.box.y + before.box.height * 0.6 };
    const w0 = await worldAt(page, at.px, at.py);
    await page.mouse.wheel(0, -300);
    await eventually(async () => (await mapTransform(page)).pxPerM > before.pxPerM * 1.3, { what: 'the wheel to zoom in' });
    const w1 = await worldAt(page, at.px, at.py);
    assert.ok(Math.hypot(w1.x - w0.x, w1.y - w0.y) < 0.01, `the point under the pointer moved: ${JSON.stringify([w0, w1])}`);
    await page.mouse.move(at.px, at.py);
    await page.mouse.down();
    await page.mouse.move(at.px + 120, at.py + 60, { steps: 6 });
    await page.mouse.up();
    const w2 = await worldAt(page, at.px + 120, at.py + 60);
    assert.ok(Math.hypot(w2.x - w0.x, w2.y - w0.y) < 0.01, `the drag did not carry the map: ${JSON.stringify([w0, w2])}`);
    assert.equal(await page.getAttribute('[data-view="free"]', 'aria-pressed'), 'true');
    // The obstacle-distance layer, computed in the page: reddish near the walls.
    await page.click('#fit');
    await page.click('.layers summary');
    await page.check('input[data-layer="heat"]');
    await page.waitForTimeout(300);
    const reddish = await page.evaluate(() => {
      const c = /** @type {HTMLCanvasElement} */ (document.getElementById('map'));
      const d = /** @type {CanvasRenderingContext2D} */ (c.getContext('2d')).getImageData(0, 0, c.width, c.height).data;
      let n = 0;
      for (let i = 0; i < d.length; i += 4) if (d[i] > 180 && d[i] - d[i + 2] > 90) n++;
      return n;
    });
    assert.ok(reddish > 2000, `only ${reddish} heat-map pixels`);
    await screenshot(page, '02b-layers-heat-map');
    await page.uncheck('input[data-layer="heat"]');
    await page.click('.layers summary');
    // Follow keeps the robot in the middle of the view.
    await page.click('[data-view="follow"]');
    await page.waitForTimeout(200);
    const pose = (await status(suite.server.url)).pose;
    const middle = await worldAt(page, before.box.x + before.box.width / 2, before.box.y + before.box.height / 2);
    assert.ok(Math.hypot(middle.x - pose.x, middle.y - pose.y) < 0.05, `the view's middle ${JSON.stringify(middle)} is not the robot ${JSON.stringify(pose)}`);
    await page.click('[data-view="fit"]');
  });

  it('two fingers pinch-zoom about their midpoint and pan, and send no goal', async () => {
    const { page } = suite.dash;
    await page.click('[data-view="free"]');
    const before = await mapTransform(page);
    const mid = { x: before.box.x + before.box.width * 0.5, y: before.box.y + before.box.height * 0.5 };
    const w0 = await worldAt(page, mid.x, mid.y);
    const navBefore = (await status(suite.server.url)).navigation;
    // Real multi-touch, as a phone's fingers: Chromium turns it into touch pointer events.
    const cdp = await page.context().newCDPSession(page);
    /** @param {'touchStart' | 'touchMove' | 'touchEnd'} type @param {number} half @param {number} [shift] */
    const fingers = (type, half, shift = 0) => cdp.send('Input.dispatchTouchEvent', {
      type,
      touchPoints: type === 'touchEnd' ? [] : [
        { x: mid.x + shift - half, y: mid.y, id: 1 }, { x: mid.x + shift + half, y: mid.y, id: 2 }],
    });
    await fingers('touchStart', 40);
    for (let half = 50; half <= 80; half += 10) await fingers('touchMove', half);
    await fingers('touchEnd', 80);
    const after = await eventually(async () => {
      const t = await mapTransform(page);
      return t.pxPerM > before.pxPerM * 1.8 ? t : null;
    }, { what: 'the pinch to zoom in about 2×' });
    assert.ok(after.pxPerM < before.pxPerM * 2.2, `zoomed ${after.pxPerM / before.pxPerM}×`);
    const w1 = await worldAt(page, mid.x, mid.y);
    assert.ok(Math.hypot(w1.x - w0.x, w1.y - w0.y) < 0.02, `the point between the fingers moved: ${JSON.stringify([w0, w1])}`);
    // Both fingers slide 90 px right: the map goes with them.
    await fingers('touchStart', 50);
    for (let shift = 15; shift <= 90; shift += 15) await fingers('touchMove', 50, shift);
    await fingers('touchEnd', 50, 90);
    await cdp.detach();
    const w2 = await worldAt(page, mid.x + 90, mid.y);
    assert.ok(Math.hypot(w2.x - w1.x, w2.y - w1.y) < 0.02, `the map did not follow the fingers: ${JSON.stringify([w1, w2])}`);
    const navAfter = (await status(suite.server.url)).navigation;
    assert.deepEqual([navAfter.state, navAfter.goal], [navBefore.state, navBefore.goal], 'a pinch is not a click');
    await page.click('#fit');
  });

  it('exploration: start and stop change the state, or the buttons say it is not available', async () => {
    const { page } = suite.dash;
    await page.click('[data-tab="explore"]');
    const s0 = await status(suite.server.url);
    if (!s0.exploration.available) {
      // A server without exploration: the buttons are disabled with the reason, and the API
      // indeed answers 501 not_available.
      const answer = await rest(suite.server.url, 'POST', '/api/exploration/start');
      assert.equal(answer.status, 501);
      assert.equal(answer.json.error.code, 'not_available');
      for (const id of ['#explore-start', '#explore-stop']) {
        assert.equal(await page.isDisabled(id), true, `${id} is enabled`);
        assert.match(await page.getAttribute(id, 'title') ?? '', /not available/);
      }
      assert.match(await page.textContent('#explore-reason') ?? '', /not available/);
      assert.match(await page.textContent('#explore-info') ?? '', /not available/);
      assert.equal(await page.isDisabled('input[data-layer="frontiers"]'), true, 'the frontier layer is enabled');
      await screenshot(page, '03-explore-not-available');
      return;
    }
    assert.equal(await page.isDisabled('#explore-stop'), true, 'stop is enabled before a start');
    await page.waitForSelector('#explore-start:not([disabled])');
    await page.click('#explore-start');
    const running = await eventually(async () => {
      const x = (await status(suite.server.url)).exploration;
      return x.active && x.state ? x : null;
    }, { what: 'exploration to run' });
    await page.waitForSelector('#explore-info[data-active="true"]');
    await waitForText(page, '#explore-info', new RegExp(/** @type {string} */ (running.state).split('_')[0]));
    assert.equal(await page.isDisabled('#explore-start'), true);
    assert.equal(await page.isDisabled('input[data-layer="frontiers"]'), false, 'the frontier layer is still disabled');
    await page.waitForTimeout(1500);
    await screenshot(page, '03-exploring');
    await page.click('#explore-stop');
    await eventually(async () => !(await status(suite.server.url)).exploration.active, { what: 'exploration to stop' });
    await page.waitForSelector('#explore-info[data-active="false"]');
    await page.waitForSelector('#explore-start:not([disabled])');
    await rest(suite.server.url, 'DELETE', '/api/goal');
  });

  it('SLAM panel: the mode select reaches the server', async () => {
    const { page } = suite.dash;
    await page.click('[data-tab="slam"]');
    await page.selectOption('#slam-mode', 'localization-only');
    await eventually(async () => (await status(suite.server.url)).slam.mode === 'localization-only', { what: 'localization-only' });
    await page.selectOption('#slam-mode', 'full');
    await eventually(async () => (await status(suite.server.url)).slam.mode === 'full', { what: 'full' });
    await eventually(async () => (await page.textContent('#slam-pill'))?.includes('full'), { what: 'the pill to say full' });
  });

  it('downloads the map as a valid .map (and a PNG)', async () => {
    const { page } = suite.dash;
    await page.click('[data-tab="slam"]');
    const [download] = await Promise.all([page.waitForEvent('download'), page.click('#dl-map')]);
    assert.equal(download.suggestedFilename(), 'map.map');
    const file = path.join(ARTIFACTS, 'map.map');
    await download.saveAs(file);
    const lines = readFileSync(file, 'utf8').split('\n').filter((l) => l.trim() !== '');
    const header = lines[0].trim().split(/\s+/).map(Number);
    assert.equal(header.length, 5, `header: ${lines[0]}`);
    assert.ok(header.every(Number.isFinite), `header: ${lines[0]}`);
    const [, , width, height, res] = header;
    assert.ok(Number.isInteger(width) && Number.isInteger(height) && width > 0 && height > 0 && res > 0);
    assert.equal(lines.length - 1, height, 'one line per row');
    let known = 0;
    for (const row of lines.slice(1)) {
      const cells = row.trim().split(/\s+/).map(Number);
      assert.equal(cells.length, width);
      for (const v of cells) {
        assert.ok(Number.isInteger(v) && v >= -127 && v <= 127, `cell ${v}`);
        if (v !== 0) known++;
      }
    }
    assert.ok(known > 100, `only ${known} known cells in the download`);
    const [png] = await Promise.all([page.waitForEvent('download'), page.click('#dl-png')]);
    const pngFile = path.join(ARTIFACTS, 'map.png');
    await png.saveAs(pngFile);
    assert.deepEqual([...readFileSync(pngFile).subarray(0, 8)], [0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]);
    await screenshot(page, '04-slam-panel');
  });

  it('loads a .map back (localization only), and Reset map starts mapping again', async () => {
    const { page } = suite.dash;
    await page.click('[data-tab="slam"]');
    await page.setInputFiles('#map-file', path.join(ARTIFACTS, 'map.map'));
    await waitForText(page, '#map-load-status', /Loaded map\.map: \d+ × \d+ cells; SLAM is now localization-only/);
    await eventually(async () => (await status(suite.server.url)).slam.mode === 'localization-only', { what: 'localization-only' });
    await page.setInputFiles('#map-file', { name: 'bad.map', mimeType: 'text/plain', buffer: Buffer.from('hello') });
    await waitForText(page, '#map-load-status', /bad\.map refused \(invalid_map/);
    await page.click('#slam-reset');
    await eventually(async () => (await status(suite.server.url)).slam.mode === 'full', { what: 'the reset to map again' });
    await waitForText(page, '#slam-pill', /full/);
  });

  it('renders an 800 × 800 map, 2,000 particles and a 360-beam scan at the full stream rates at ≥ 30 fps', async () => {
    const { page } = suite.dash;
    await page.click('[data-tab="navigate"]');
    const result = await page.evaluate(() => /** @type {any} */ (globalThis).botlab.benchmark({ seconds: 5, keep: true }));
    await screenshot(page, '05-benchmark-800x800');
    await page.evaluate(() => /** @type {any} */ (globalThis).botlab.resume());
    writeFileSync(path.join(ARTIFACTS, 'benchmark.json'), JSON.stringify(result, null, 2));
    console.log(`# renderer benchmark: ${result.map} map, ${result.particles} particles, ${result.beams} beams, ` +
      `pose ${result.rates.pose}/s, scan ${result.rates.scan}/s, particles ${result.rates.particles}/s, map ${result.rates.map}/s, ` +
      `canvas ${result.canvas.width}×${result.canvas.height}: ${result.fps.toFixed(1)} fps, frame ${result.frameMs.mean.toFixed(1)} ms ` +
      `(p95 ${result.frameMs.p95.toFixed(1)}, max ${result.frameMs.max.toFixed(1)}), draw ${result.drawMs.mean.toFixed(2)} ms ` +
      `(p95 ${result.drawMs.p95.toFixed(2)}), decode ${result.ingestMsPerS.toFixed(1)} ms/s`);
    assert.ok(result.sent.scan >= 150 && result.sent.pose >= 1000, `the streams did not run at full rate: ${JSON.stringify(result.sent)}`);
    assert.ok(result.fps >= 30, `${result.fps.toFixed(1)} fps is below the 30 fps target`);
    // Back to the live map.
    await eventually(async () => (await page.evaluate(() => document.getElementById('map-info')?.dataset.width)) === '200',
      { what: 'the live map to come back' });
    // The only errors: the refused bad.map (400) and the 501 probe above went through fetch in node, not the page.
    assert.deepEqual(unexpectedErrors(suite.dash.consoleErrors, [400]), []);
  });
});
