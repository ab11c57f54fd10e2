// @ts-check
// Goals from the map: a click on a free cell sends one and the robot drives there; a click on a
// wall shows the planner's error; shift-drag gives a heading; right-drag sets the pose; the
// e-stop button and Escape. Also measures the time from a click to the goal request leaving
// the page. One server, at --speed 5.

import { before, describe, it } from 'node:test';
import assert from 'node:assert/strict';
import {
  dashboardFixture, eventually, freezeView, mapTransform, screenshot, status, unexpectedErrors,
  waitForText,
} from './harness.mjs';

const suite = dashboardFixture(5);

/** @param {{x: number, y: number}} a @param {{x: number, y: number}} b */
const dist = (a, b) => Math.hypot(a.x - b.x, a.y - b.y);
/** @param {number} a */
const wrap = (a) => Math.atan2(Math.sin(a), Math.cos(a));
const isGoalPost = (/** @type {import('playwright-core').Request} */ r) => r.url().endsWith('/api/goal') && r.method() === 'POST';

// The built-in maze (static/worlds/maze.world): the robot starts at (0.305, 0.305) in a 0.61 m
// corridor that runs up to y = 2.44; a wall runs along x = 0.61 from y = 0.61 to 1.83.
const UP_THE_CORRIDOR = { x: 0.3, y: 1.5 };
const ON_THE_WALL = { x: 0.61, y: 1.4 };

describe('goals from the map', () => {
  before(() => freezeView(suite.dash.page));

  it('a click on a free cell sends a goal, the path appears and the robot drives there', async () => {
    const { page } = suite.dash;
    const T = await mapTransform(page);
    const before = await status(suite.server.url);
    const d0 = dist(before.pose, UP_THE_CORRIDOR);
    const { px, py } = T.toPage(UP_THE_CORRIDOR.x, UP_THE_CORRIDOR.y);
    const [request] = await Promise.all([page.waitForRequest(isGoalPost), page.mouse.click(px, py)]);
    const body = request.postDataJSON();
    assert.ok(dist(body, UP_THE_CORRIDOR) < 0.03, `the goal sent was ${JSON.stringify(body)}`);
    assert.equal(body.theta, undefined, 'a plain click gives no heading');
    const response = await request.response();
    assert.equal(response?.status(), 200);
    const planned = (await response?.json()).path;
    assert.ok(planned.length >= 2, `path ${JSON.stringify(planned)}`);
    // The page draws the path at once, from the answer; the robot may already be on its way.
    await eventually(async () => ['following', 'reached'].includes((await status(suite.server.url)).navigation.state), { what: 'following' });
    await screenshot(page, '06-goal-following');
    await eventually(async () => dist((await status(suite.server.url)).pose, UP_THE_CORRIDOR) < d0 - 0.3,
      { timeoutMs: 15000, what: 'the robot to move towards the goal' });
    const reached = await eventually(async () => {
      const s = await status(suite.server.url);
      return s.navigation.state === 'reached' ? s : null;
    }, { timeoutMs: 30000, what: 'reached' });
    assert.ok(dist(reached.pose, UP_THE_CORRIDOR) < 0.1);
    await waitForText(page, '#nav-pill', /reached/);
    await screenshot(page, '07-goal-reached');
  });

  it('measures the time from a click to the goal request leaving the page', async () => {
    const { page } = suite.dash;
    const T = await mapTransform(page);
    await page.evaluate(() => {
      performance.clearResourceTimings();
      const clicks = /** @type {Array<{at: number, dispatched: number}>} */ ([]);
      Object.assign(globalThis, { clickTimes: clicks });
      // A capture listener on the canvas runs just before the page's own pointerup handler.
      document.getElementById('map')?.addEventListener('pointerup', (e) => clicks.push({ at: e.timeStamp, dispatched: performance.now() }), { capture: true });
    });
    const { px, py } = T.toPage(UP_THE_CORRIDOR.x, UP_THE_CORRIDOR.y);
    const clicks = 7;
    for (let i = 0; i < clicks; i++) {
      await Promise.all([page.waitForResponse((r) => isGoalPost(r.request())), page.mouse.click(px, py)]);
      await page.waitForTimeout(150);
    }
    const timing = await page.evaluate(() => {
      const clicksAt = /** @type {Array<{at: number, dispatched: number}>} */ (/** @type {any} */ (globalThis).clickTimes);
      const goals = performance.getEntriesByType('resource')
        .filter((e) => e.name.endsWith('/api/goal'))
        .map((e) => /** @type {PerformanceResourceTiming} */ (e));
      return clicksAt.map((c, i) => ({
        dispatchMs: c.dispatched - c.at,
        handlerMs: goals[i].startTime - c.dispatched,
        toFetchMs: goals[i].startTime - c.at,
        toRequestMs: goals[i].requestStart - c.at,
        responseMs: goals[i].responseEnd - c.at,
      }));
    });
    assert.equal(timing.length, clicks);
    const sorted = (/** @type {number[]} */ v) => [...v].sort((a, b) => a - b);
    const median = (/** @type {number[]} */ v) => sorted(v)[Math.floor(v.length / 2)];
    const fetch = timing.map((t) => t.toFetchMs), sent = timing.map((t) => t.toRequestMs), answered = timing.map((t) => t.responseMs);
    const dispatch = timing.map((t) => t.dispatchMs), handler = timing.map((t) => t.handlerMs);
    console.log(`# click → goal request (medians of ${clicks}): the browser dispatches the pointerup after ${median(dispatch).toFixed(2)} ms, ` +
      `the page's handler calls fetch() ${median(handler).toFixed(2)} ms later (max ${Math.max(...handler).toFixed(2)})`);
    console.log(`# click → goal request: fetch() called after ${median(fetch).toFixed(2)} ms (max ${Math.max(...fetch).toFixed(2)}), ` +
      `request sent after ${median(sent).toFixed(2)} ms (max ${Math.max(...sent).toFixed(2)}), ` +
      `answer after ${median(answered).toFixed(1)} ms (max ${Math.max(...answered).toFixed(1)}), over ${clicks} clicks`);
    assert.ok(median(sent) < 50, `a click takes ${median(sent)} ms to become a request`);
  });

  it('a click on a wall shows the planner\'s error', async () => {
    const { page } = suite.dash;
    const T = await mapTransform(page);
    const before = (await status(suite.server.url)).navigation.state;
    const { px, py } = T.toPage(ON_THE_WALL.x, ON_THE_WALL.y);
    const [response] = await Promise.all([page.waitForResponse((r) => isGoalPost(r.request())), page.mouse.click(px, py)]);
    assert.equal(response.status(), 422);
    assert.equal((await response.json()).error.code, 'goal_in_collision');
    await page.waitForSelector('#nav-error:not([hidden])');
    await waitForText(page, '#nav-error', /goal_in_collision.*collision/);
    assert.equal((await status(suite.server.url)).navigation.state, before, 'a goal in collision changes nothing');
    await screenshot(page, '08-planner-error');
  });

  it('shift-drag gives the goal a heading', async () => {
    const { page } = suite.dash;
    const T = await mapTransform(page);
    const goal = { x: 0.3, y: 1.0 };
    const { px, py } = T.toPage(goal.x, goal.y);
    await page.keyboard.down('Shift');
    await page.mouse.move(px, py);
    await page.mouse.down();
    await page.mouse.move(px, py + 30, { steps: 3 });
    const [request] = await Promise.all([page.waitForRequest(isGoalPost), page.mouse.up()]);
    await page.keyboard.up('Shift');
    const body = request.postDataJSON();
    assert.ok(dist(body, goal) < 0.03, `goal ${JSON.stringify(body)}`);
    assert.ok(Math.abs(wrap(body.theta + Math.PI / 2)) < 0.05, `a drag down the screen is heading −π/2, not ${body.theta}`);
    // The status is refreshed every 100 ms: wait for this goal's "reached", not the last one's.
    const reached = await eventually(async () => {
      const s = await status(suite.server.url);
      const nav = s.navigation;
      return nav.state === 'reached' && nav.goal && dist(nav.goal, goal) < 0.03 ? s : null;
    }, { timeoutMs: 30000, what: 'reached' });
    assert.ok(Math.abs(wrap(/** @type {any} */ (reached.navigation.goal).theta + Math.PI / 2)) < 0.05);
    assert.ok(Math.abs(wrap(reached.pose.theta + Math.PI / 2)) < 0.2, `arrived facing ${reached.pose.theta}`);
  });

  it('right-drag sets the initial pose', async () => {
    const { page } = suite.dash;
    const T = await mapTransform(page);
    const truth = /** @type {{x: number, y: number, theta: number}} */ ((await status(suite.server.url)).truth);
    const { px, py } = T.toPage(truth.x, truth.y);
    await page.mouse.move(px, py);
    await page.mouse.down({ button: 'right' });
    await page.mouse.move(px + 40 * Math.cos(truth.theta), py - 40 * Math.sin(truth.theta), { steps: 3 });
    const [request] = await Promise.all([
      page.waitForRequest((r) => r.url().endsWith('/api/localization')),
      page.mouse.up({ button: 'right' }),
    ]);
    const body = request.postDataJSON();
    assert.ok(dist(body, truth) < 0.03 && Math.abs(wrap(body.theta - truth.theta)) < 0.1, `pose ${JSON.stringify(body)} vs truth ${JSON.stringify(truth)}`);
    await eventually(async () => dist((await status(suite.server.url)).pose, truth) < 0.05, { what: 'the pose to be set' });
  });

  it('the E-STOP button and Escape engage the emergency stop; goals are refused meanwhile', async () => {
    const { page } = suite.dash;
    await page.click('#estop');
    await eventually(async () => (await status(suite.server.url)).estop, { what: 'status.estop' });
    await page.waitForSelector('#estop-banner:not([hidden])');
    await screenshot(page, '09-estop');
    // A goal is refused, and the page says why.
    const T = await mapTransform(page);
    const { px, py } = T.toPage(UP_THE_CORRIDOR.x, UP_THE_CORRIDOR.y);
    const [response] = await Promise.all([page.waitForResponse((r) => isGoalPost(r.request())), page.mouse.click(px, py)]);
    assert.equal(response.status(), 409);
    await waitForText(page, '#nav-error', /estop_engaged/);
    await page.click('#estop-release');
    await eventually(async () => !(await status(suite.server.url)).estop, { what: 'the release' });
    await page.waitForSelector('#estop-banner', { state: 'hidden' });
    // Escape works wherever the focus is, a text field included.
    await page.click('[data-tab="tune"]');
    await page.waitForSelector('#pid-form input[type=number]');
    await page.focus('#pid-form input[type=number]');
    await page.keyboard.press('Escape');
    await eventually(async () => (await status(suite.server.url)).estop, { what: 'Escape to engage the e-stop' });
    await page.click('#estop-release');
    await eventually(async () => !(await status(suite.server.url)).estop, { what: 'the release' });
    assert.deepEqual(unexpectedErrors(suite.dash.consoleErrors, [409, 422]), []);
  });

  it('the Global localization button asks the server for it', async () => {
    const { page } = suite.dash;
    await page.click('[data-tab="navigate"]');
    const [request] = await Promise.all([
      page.waitForRequest((r) => r.url().endsWith('/api/localization')),
      page.click('#global-loc'),
    ]);
    assert.deepEqual(request.postDataJSON(), { global: true });
    assert.equal((await request.response())?.status(), 200);
    await waitForText(page, '#toast', /Global localization/);
  });
});
