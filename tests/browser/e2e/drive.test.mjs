// @ts-check
// Driving and tuning: the keys drive and space stops, the step response (run from the page),
// the joystick, and a gain changed in the form reaching the server while the plots keep
// receiving telemetry. One server, at --speed 3.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import {
  dashboardFixture, eventually, rest, screenshot, status, unexpectedErrors, waitForText,
} from './harness.mjs';

const suite = dashboardFixture(3);

const isTeleop = (/** @type {import('playwright-core').Request} */ r) => r.url().endsWith('/api/teleop');
const sleep = (/** @type {number} */ ms) => new Promise((r) => setTimeout(r, ms));

/** Resolves once the robot's estimate has stayed within 5 mm and 0.01 rad for 400 ms. */
async function standsStill() {
  return eventually(async () => {
    const a = (await status(suite.server.url)).pose;
    await sleep(400);
    const b = (await status(suite.server.url)).pose;
    return Math.hypot(a.x - b.x, a.y - b.y) < 0.005 && Math.abs(a.theta - b.theta) < 0.01 ? b : null;
  }, { timeoutMs: 5000, what: 'the robot to stand still' });
}

/**
 * @param {import('playwright-core').Page} page
 * @param {string} selector a range input
 * @param {number} value
 */
async function setSlider(page, selector, value) {
  await page.$eval(selector, (el, v) => {
    const input = /** @type {HTMLInputElement} */ (el);
    input.value = String(v);
    input.dispatchEvent(new Event('input', { bubbles: true }));
  }, value);
}

describe('driving and tuning', () => {

  it('W drives forward, space stops, S drives back and letting go stops', async () => {
    const { page } = suite.dash;
    await page.click('[data-tab="drive"]');
    await setSlider(page, '#speed', 0.15);
    const start = await standsStill();
    const [first] = await Promise.all([page.waitForRequest(isTeleop), page.keyboard.down('w')]);
    assert.deepEqual(first.postDataJSON(), { vx: 0.15, wz: 0 });
    await eventually(async () => (await status(suite.server.url)).pose.x > start.x + 0.1, { what: 'the robot to move forward under W' });
    assert.equal((await status(suite.server.url)).teleop, true);
    await waitForText(page, '#drive-cmd', /0\.15 m\/s/);
    await screenshot(page, '10-driving');
    // Space stops, even with W still held down. (A keep-alive of W may still be in flight when
    // Space goes down: wait for the stop itself.)
    const isStop = (/** @type {import('playwright-core').Request} */ r) => isTeleop(r) && r.postDataJSON()?.vx === 0;
    const [stop] = await Promise.all([page.waitForRequest(isStop), page.keyboard.press('Space')]);
    assert.deepEqual(stop.postDataJSON(), { vx: 0, wz: 0 });
    await waitForText(page, '#drive-cmd', /none/);
    const stopped = await standsStill();
    await page.keyboard.up('w');
    // How far W went depends on how long the screenshot took: S backs up to the start.
    await page.keyboard.down('s');
    await eventually(async () => (await status(suite.server.url)).pose.x < Math.min(stopped.x - 0.1, start.x + 0.05), { what: 'the robot to back up under S' });
    await page.keyboard.up('s');
    const back = await standsStill();
    assert.ok(Math.abs(back.x - start.x) < 0.2, `ended at ${back.x}, started at ${start.x}`);
  });

  it('space stops a step response in progress', async () => {
    const { page } = suite.dash;
    await page.click('[data-tab="tune"]');
    const start = await standsStill();
    await page.click('#step-run');
    await eventually(async () => {
      const p = (await status(suite.server.url)).pose;
      return Math.hypot(p.x - start.x, p.y - start.y) > 0.02;
    }, { what: 'the step to drive' });
    // Focus off the button, so Space is the page's stop and does not press it.
    await page.evaluate(() => /** @type {HTMLElement | null} */ (document.activeElement)?.blur());
    await page.keyboard.press('Space');
    await waitForText(page, '#step-status', /stopped/);
    const stopped = await standsStill();
    await sleep(800);
    const later = (await status(suite.server.url)).pose;
    assert.ok(Math.hypot(later.x - stopped.x, later.y - stopped.y) < 0.01, 'the step drove on after Space');
    // Back to where it started, for the room the next step needs.
    await page.click('[data-tab="drive"]');
    await page.keyboard.down('s');
    await eventually(async () => {
      const p = (await status(suite.server.url)).pose;
      return (p.x - start.x) * Math.cos(start.theta) + (p.y - start.y) * Math.sin(start.theta) < 0;
    }, { what: 'S to back the robot up to its start' });
    await page.keyboard.up('s');
    await standsStill();
  });

  it('the step response: a 0.3 m/s step run from the page, with its rise time and overshoot', async () => {
    const { page } = suite.dash;
    await page.click('[data-tab="tune"]');
    const isAnalysis = (/** @type {import('playwright-core').Request} */ r) => r.url().endsWith('/api/step-response');
    const [analysis] = await Promise.all([
      page.waitForRequest(isAnalysis, { timeout: 20000 }),
      page.click('#step-run'),
    ]);
    await page.waitForSelector('#step-result[data-rise-time-s]', { timeout: 20000 });
    const result = await page.evaluate(() => {
      const d = /** @type {HTMLElement} */ (document.getElementById('step-result')).dataset;
      return { riseTimeS: d.riseTimeS, overshootPct: d.overshootPct };
    });
    const recording = analysis.postDataJSON();
    console.log(`# step response (0.3 m/s, ${recording.t.length} samples, ${analysis.postData()?.length} bytes, measured by the server): rise time ${(Number(result.riseTimeS) * 1000).toFixed(0)} ms, overshoot ${Number(result.overshootPct).toFixed(1)} %`);
    const rise = Number(result.riseTimeS);
    assert.ok(rise > 0 && rise < 1, `rise time ${rise} s`);
    // The page shows the server's measures of what it recorded: the same samples posted again
    // give the same overshoot.
    const again = await rest(suite.server.url, 'POST', '/api/step-response', recording);
    assert.equal(again.status, 200, JSON.stringify(again.json));
    const overshoot = Number(result.overshootPct);
    assert.ok(Math.abs(overshoot - again.json.overshoot_pct) < 1e-9, `page ${overshoot} % vs server ${again.json.overshoot_pct} %`);
    assert.ok(Math.abs(rise - again.json.rise_time_s) < 1e-9, `page ${rise} s vs server ${again.json.rise_time_s} s`);
    // The simulated robot's wheel loops follow a 0.3 m/s step closely.
    assert.ok(overshoot >= 0 && overshoot < 25, `overshoot ${overshoot} %`);
    assert.ok(Math.abs(again.json.final_mps - 0.3) < 0.05, `final speed ${again.json.final_mps} m/s`);
    assert.equal(await page.isHidden('#plot-step'), false);
    await page.locator('#plot-step').scrollIntoViewIfNeeded();
    await screenshot(page, '11-step-response');
    await standsStill();
  });

  it('the joystick turns the robot, and letting go stops it', async () => {
    const { page } = suite.dash;
    await page.click('[data-tab="drive"]');
    const start = await standsStill();
    const box = await page.locator('#joystick').boundingBox();
    assert.ok(box);
    const cx = box.x + box.width / 2, cy = box.y + box.height / 2;
    await page.mouse.move(cx, cy);
    await page.mouse.down();
    await page.mouse.move(cx - box.width * 0.4, cy, { steps: 4 });
    await eventually(async () => Math.abs(Math.sin((await status(suite.server.url)).pose.theta - start.theta)) > 0.2,
      { what: 'the robot to turn' });
    await page.mouse.up();
    await standsStill();
  });

  it('a gain changed in the form reaches the server, and the plots keep receiving telemetry', async () => {
    const { page } = suite.dash;
    await page.click('[data-tab="tune"]');
    const kp = '#pid-firmware-wheel-kp';
    await page.waitForSelector(kp);
    const received = async () => Number(await page.getAttribute('#telemetry-info', 'data-received'));
    const before = await received();
    await page.fill(kp, '0.42');
    await page.press(kp, 'Tab');
    const pid = await eventually(async () => {
      const p = (await rest(suite.server.url, 'GET', '/api/pid')).json;
      return Math.abs(p.firmware.wheel.kp - 0.42) < 1e-6 ? p : null;
    }, { what: 'GET /api/pid to show wheel kp 0.42' });
    assert.ok(Math.abs(pid.firmware.wheel.kp - 0.42) < 1e-6);
    await waitForText(page, '#pid-status', /Applied.*firmware\.wheel\.kp = 0\.42/);
    await eventually(async () => (await received()) > before + 300, { what: 'more telemetry' });
    // Drive a little so the plots show a response, then look at them.
    const drive = setInterval(() => { rest(suite.server.url, 'POST', '/api/teleop', { vx: 0, wz: 1.5 }); }, 100);
    await sleep(700);
    clearInterval(drive);
    await rest(suite.server.url, 'POST', '/api/teleop', { vx: 0, wz: 0 });
    await page.locator('#plot-wheels').scrollIntoViewIfNeeded();
    await screenshot(page, '12-tuning-plots');
    await page.locator(kp).scrollIntoViewIfNeeded();
    await screenshot(page, '13-tuning-gains');
    // A value out of bounds is marked and not sent.
    await page.fill(kp, '11');
    await page.press(kp, 'Tab');
    assert.equal(await page.getAttribute(kp, 'aria-invalid'), 'true');
    await waitForText(page, '#pid-status', /Not applied.*firmware\.wheel\.kp must be 0 … 10/);
    assert.ok(Math.abs((await rest(suite.server.url, 'GET', '/api/pid')).json.firmware.wheel.kp - 0.42) < 1e-6);
    await page.click('#pid-revert');
    await eventually(async () => (await page.inputValue(kp)) === '0.42', { what: 'the form to reload' });
    assert.deepEqual(unexpectedErrors(suite.dash.consoleErrors, []), []);
  });
});
