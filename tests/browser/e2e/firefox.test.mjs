// @ts-check
// The dashboard in Firefox (Debian's firefox-esr, headless, driven over WebDriver BiDi by
// puppeteer-core): it loads without console errors, fits a laptop screen, draws the map as it
// grows, sends a goal from a click that the robot drives to, and drives from the keys. One
// server, at --speed 5.

import { after, before, describe, it } from 'node:test';
import assert from 'node:assert/strict';
import { existsSync, mkdirSync } from 'node:fs';
import path from 'node:path';
import puppeteer from 'puppeteer-core';
import { ARTIFACTS, VIEWPORT, eventually, mapTransform, rest, startServer, status } from './harness.mjs';

const FIREFOX = process.env.FIREFOX ?? '/usr/bin/firefox-esr';
// The maze's corridor above the start (see navigate.test.mjs).
const UP_THE_CORRIDOR = { x: 0.3, y: 1.5 };

/** @type {Awaited<ReturnType<typeof startServer>>} */
let server;
/** @type {import('puppeteer-core').Browser} */
let browser;
/** @type {import('puppeteer-core').Page} */
let page;
/** @type {string[]} */
const consoleErrors = [];

const known = () => page.evaluate(() => Number(document.getElementById('map-info')?.dataset.known ?? 0));

/** @param {string} name */
async function screenshot(name) {
  mkdirSync(ARTIFACTS, { recursive: true });
  await page.screenshot({ path: /** @type {`${string}.png`} */ (path.join(ARTIFACTS, `${name}.png`)) });
}

describe('the dashboard in Firefox', { skip: !existsSync(FIREFOX) && `no ${FIREFOX}` }, () => {
  before(async () => {
    server = await startServer({ speed: 5 });
    browser = await puppeteer.launch({ browser: 'firefox', executablePath: FIREFOX, headless: true, defaultViewport: null });
    page = await browser.newPage();
    // puppeteer sends the viewport and a screen-orientation override together; Firefox 140's
    // BiDi knows only the first, which it applies (checked below).
    await page.setViewport(VIEWPORT).catch(() => {});
    page.on('console', (m) => { if (m.type() === 'error') consoleErrors.push(m.text()); });
    page.on('pageerror', (e) => consoleErrors.push(`uncaught: ${e}`));
    await page.goto(server.url);
  });
  after(async () => {
    await browser?.close();
    await server?.stop();
  });

  it('loads without console errors, connects and draws the map as it grows, within 1280 × 800', async () => {
    await page.waitForSelector('#conn-pill[data-state="open"]', { timeout: 10000 });
    const inner = await page.evaluate(() => ({ width: innerWidth, height: innerHeight }));
    assert.deepEqual(inner, VIEWPORT);
    const first = await eventually(known, { what: 'the first map' });
    const box = await (await page.$('#map'))?.boundingBox();
    assert.ok(box && box.width > 400 && box.height > 300, `map box ${JSON.stringify(box)}`);
    assert.ok(box.x >= 0 && box.y >= 0 && box.x + box.width <= VIEWPORT.width && box.y + box.height <= VIEWPORT.height,
      `the map leaves the screen: ${JSON.stringify(box)}`);
    // The robot turns on the spot and sees more of the maze.
    await eventually(async () => {
      await rest(server.url, 'POST', '/api/teleop', { vx: 0, wz: 1.5 });
      return (await known()) > first;
    }, { timeoutMs: 15000, intervalMs: 200, what: 'the map to grow' });
    await rest(server.url, 'POST', '/api/teleop', { vx: 0, wz: 0 });
    await screenshot('firefox-01-loaded');
    assert.deepEqual(consoleErrors, []);
  });

  it('a click on a free cell sends a goal and the robot drives towards it', async () => {
    await page.click('[data-view="free"]');
    await page.click('#fit');
    const { px, py } = (await mapTransform(page)).toPage(UP_THE_CORRIDOR.x, UP_THE_CORRIDOR.y);
    const start = (await status(server.url)).pose;
    const d0 = Math.hypot(start.x - UP_THE_CORRIDOR.x, start.y - UP_THE_CORRIDOR.y);
    await page.mouse.click(px, py);
    const goal = await eventually(async () => {
      const n = (await status(server.url)).navigation;
      return n.state === 'following' || n.state === 'reached' ? n.goal : null;
    }, { what: 'the goal from the click' });
    assert.ok(goal && Math.hypot(goal.x - UP_THE_CORRIDOR.x, goal.y - UP_THE_CORRIDOR.y) < 0.05, `goal ${JSON.stringify(goal)}`);
    await eventually(async () => {
      const p = (await status(server.url)).pose;
      return Math.hypot(p.x - UP_THE_CORRIDOR.x, p.y - UP_THE_CORRIDOR.y) < d0 - 0.3;
    }, { timeoutMs: 15000, what: 'the robot to drive towards the goal' });
    await screenshot('firefox-02-goal');
    await rest(server.url, 'DELETE', '/api/goal');
    assert.deepEqual(consoleErrors, []);
  });

  it('W drives and space stops', async () => {
    await page.click('[data-tab="drive"]');
    const start = (await status(server.url)).pose;
    await page.keyboard.down('w');
    await eventually(async () => {
      const s = await status(server.url);
      return s.teleop && Math.hypot(s.pose.x - start.x, s.pose.y - start.y) > 0.05;
    }, { what: 'W to drive the robot' });
    await page.keyboard.press('Space');
    await eventually(async () => {
      const a = (await status(server.url)).pose;
      await new Promise((r) => setTimeout(r, 300));
      const b = (await status(server.url)).pose;
      return Math.hypot(a.x - b.x, a.y - b.y) < 0.005;
    }, { timeoutMs: 5000, what: 'space to stop the robot' });
    await page.keyboard.up('w');
    assert.deepEqual(consoleErrors, []);
  });
});
