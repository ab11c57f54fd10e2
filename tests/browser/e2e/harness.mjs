// @ts-check
// What the end-to-end tests share: a real `botlab serve` on a free port, headless Chromium
// through playwright-core, the REST calls a test makes to check the server, and the map's
// screen ↔ world transform read off the page's own cursor readout.

import { spawn } from 'node:child_process';
import { after, before } from 'node:test';
import { mkdirSync } from 'node:fs';
import { createInterface } from 'node:readline';
import { fileURLToPath } from 'node:url';
import path from 'node:path';
import { chromium } from 'playwright-core';

const here = path.dirname(fileURLToPath(import.meta.url));
export const REPO = path.resolve(here, '../../..');
export const ARTIFACTS = path.resolve(here, '../artifacts');
const BINARY = process.env.BOTLAB_BIN ?? path.join(REPO, 'target/release/botlab');
const CHROMIUM = process.env.CHROMIUM ?? '/usr/bin/chromium';
export const VIEWPORT = { width: 1280, height: 800 };

/**
 * @typedef {object} Server
 * @property {string} url
 * @property {() => Promise<void>} stop
 * @property {string[]} stderr
 */

/**
 * Starts `botlab serve --bind 127.0.0.1:0 --speed N` and reads its address from the first line.
 * `BOTLAB_WEB_DIR=web` serves the dashboard from disk instead of the copy in the binary.
 * @param {{speed: number, token?: string, bind?: string, world?: string, timeoutMs?: number}} options
 * @returns {Promise<Server>}
 */
export async function startServer({ speed, token, bind = '127.0.0.1:0', world, timeoutMs = 15000 }) {
  const args = ['serve', '--bind', bind, '--speed', String(speed)];
  if (token) args.push('--token', token);
  if (world) args.push('--world', world);
  if (process.env.BOTLAB_WEB_DIR) args.push('--web-dir', path.resolve(REPO, process.env.BOTLAB_WEB_DIR));
  const child = spawn(BINARY, args, { stdio: ['ignore', 'pipe', 'pipe'] });
  /** @type {string[]} */
  const stderr = [];
  child.stderr.setEncoding('utf8').on('data', (d) => stderr.push(d));
  const exited = new Promise((resolve) => child.once('exit', resolve));
  const url = await new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`botlab did not start in ${timeoutMs} ms: ${stderr.join('')}`)), timeoutMs);
    const lines = createInterface({ input: child.stdout });
    lines.once('line', (line) => {
      clearTimeout(timer);
      const m = /^listening on (http:\/\/\S+)$/.exec(line);
      if (m) resolve(m[1]);
      else reject(new Error(`unexpected first line from botlab: ${line}`));
    });
    child.once('exit', (code) => reject(new Error(`botlab exited (${code}): ${stderr.join('')}`)));
  });
  return {
    url,
    stderr,
    stop: async () => {
      if (child.exitCode !== null) return;
      child.kill('SIGTERM');
      const killer = setTimeout(() => child.kill('SIGKILL'), 5000);
      await exited;
      clearTimeout(killer);
    },
  };
}

export async function launchBrowser() {
  return chromium.launch({
    executablePath: CHROMIUM,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking',
      '--disable-component-update', '--disable-sync', '--no-first-run'],
  });
}

/**
 * @typedef {object} Dashboard
 * @property {import('playwright-core').Page} page
 * @property {string[]} consoleErrors console errors and uncaught exceptions
 */

/**
 * Opens the dashboard at 1280 × 800 and waits until it is connected and has a map.
 * @param {import('playwright-core').Browser} browser
 * @param {string} url
 * @param {{waitForMap?: boolean}} [options]
 * @returns {Promise<Dashboard>}
 */
export async function openDashboard(browser, url, { waitForMap = true } = {}) {
  const context = await browser.newContext({ viewport: VIEWPORT, acceptDownloads: true });
  const page = await context.newPage();
  /** @type {string[]} */
  const consoleErrors = [];
  page.on('console', (m) => { if (m.type() === 'error') consoleErrors.push(m.text()); });
  page.on('pageerror', (e) => consoleErrors.push(`uncaught: ${e.message}`));
  await page.goto(url);
  if (waitForMap) {
    await page.waitForSelector('#conn-pill[data-state="open"]', { timeout: 10000 });
    await page.waitForFunction(() => Number(document.getElementById('map-info')?.dataset.known ?? 0) > 0, null, { timeout: 10000 });
  }
  return { page, consoleErrors };
}

/**
 * @typedef {object} Fixture
 * @property {Server} server
 * @property {import('playwright-core').Browser} browser
 * @property {Dashboard} dash
 */

/**
 * Registers the hooks of a suite that runs against one server at `speed`, seen through one
 * dashboard: started before its tests, stopped after them. The fields are set once `before`
 * has run.
 * @param {number} speed
 * @returns {Fixture}
 */
export function dashboardFixture(speed) {
  const fixture = /** @type {Fixture} */ ({});
  before(async () => {
    fixture.server = await startServer({ speed });
    fixture.browser = await launchBrowser();
    fixture.dash = await openDashboard(fixture.browser, fixture.server.url);
  });
  after(async () => {
    await fixture.browser?.close();
    await fixture.server?.stop();
  });
  return fixture;
}

/**
 * @param {import('playwright-core').Page} page
 * @param {string} name
 */
export async function screenshot(page, name) {
  mkdirSync(ARTIFACTS, { recursive: true });
  const file = path.join(ARTIFACTS, `${name}.png`);
  await page.screenshot({ path: file });
  return file;
}

/**
 * A REST call from the test itself, to check what the server holds.
 * @param {string} base
 * @param {string} method
 * @param {string} route
 * @param {unknown} [body]
 */
export async function rest(base, method, route, body) {
  const r = await fetch(base + route, {
    method,
    headers: body === undefined ? {} : { 'Content-Type': 'application/json' },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  const text = await r.text();
  return { status: r.status, json: text ? JSON.parse(text) : null };
}

/**
 * @param {string} base
 * @returns {Promise<import('../../../web/types.js').Status>}
 */
export async function status(base) {
  return (await rest(base, 'GET', '/api/status')).json;
}

/**
 * Polls `fn` until it returns a truthy value.
 * @template T
 * @param {() => Promise<T> | T} fn
 * @param {{timeoutMs?: number, intervalMs?: number, what?: string}} [options]
 * @returns {Promise<NonNullable<T>>}
 */
export async function eventually(fn, { timeoutMs = 10000, intervalMs = 100, what = 'the condition' } = {}) {
  const end = Date.now() + timeoutMs;
  let last;
  for (;;) {
    last = await fn();
    if (last) return /** @type {NonNullable<T>} */ (last);
    if (Date.now() > end) throw new Error(`timed out after ${timeoutMs} ms waiting for ${what} (last: ${JSON.stringify(last)})`);
    await new Promise((r) => setTimeout(r, intervalMs));
  }
}

/** A Chromium (playwright-core) or Firefox (puppeteer-core) page. */
/** @typedef {import('playwright-core').Page | import('puppeteer-core').Page} AnyPage */

/**
 * The world point under page point (px, py), read as a person would: hover it and read the
 * cursor readout.
 * @param {AnyPage} page
 * @param {number} px
 * @param {number} py
 * @returns {Promise<{x: number, y: number}>}
 */
export async function worldAt(page, px, py) {
  await page.mouse.move(px, py);
  const read = () => {
    const d = /** @type {HTMLElement} */ (document.getElementById('readout')).dataset;
    return { x: Number(d.x), y: Number(d.y) };
  };
  return evaluate(page, read);
}

/**
 * Runs `fn` in the page. The two libraries' `evaluate` overloads do not unify; both take a
 * plain function.
 * @template T
 * @param {AnyPage} page
 * @param {() => T} fn
 * @returns {Promise<T>}
 */
function evaluate(page, fn) {
  return /** @type {import('playwright-core').Page} */ (page).evaluate(fn);
}

/**
 * The map's transform, measured with `worldAt` at two points. Returns page-coordinate ↔ world
 * converters.
 * @param {AnyPage} page
 */
export async function mapTransform(page) {
  const box = await evaluate(page, () => {
    const r = document.getElementById('map')?.getBoundingClientRect();
    return r && r.width > 0 ? { x: r.x, y: r.y, width: r.width, height: r.height } : null;
  });
  if (!box) throw new Error('the map canvas is not visible');
  const p0 = { px: box.x + box.width * 0.3, py: box.y + box.height * 0.7 };
  const p1 = { px: box.x + box.width * 0.7, py: box.y + box.height * 0.3 };
  const w0 = await worldAt(page, p0.px, p0.py), w1 = await worldAt(page, p1.px, p1.py);
  const kx = (p1.px - p0.px) / (w1.x - w0.x), ky = (p1.py - p0.py) / (w1.y - w0.y);
  return {
    box,
    /** @param {number} x @param {number} y */
    toPage: (x, y) => ({ px: p0.px + (x - w0.x) * kx, py: p0.py + (y - w0.y) * ky }),
    pxPerM: kx,
  };
}

/**
 * Puts the view in "Free" and fits the known map, so the transform stays put while a test
 * clicks.
 * @param {import('playwright-core').Page} page
 */
export async function freezeView(page) {
  await page.click('[data-view="free"]');
  await page.click('#fit');
}

/**
 * Console errors other than the failed requests a test provoked on purpose (Chromium logs
 * every 4xx/5xx answer as "Failed to load resource").
 * @param {string[]} errors
 * @param {number[]} expectedStatuses
 */
export function unexpectedErrors(errors, expectedStatuses) {
  return errors.filter((e) => !expectedStatuses.some((s) => e.includes(`status of ${s}`)));
}

/**
 * Waits until the element's text matches.
 * @param {import('playwright-core').Page} page
 * @param {string} selector
 * @param {RegExp} pattern
 * @param {number} [timeoutMs]
 */
export async function waitForText(page, selector, pattern, timeoutMs = 5000) {
  try {
    await page.waitForFunction(([sel, source, flags]) => new RegExp(source, flags).test(document.querySelector(sel)?.textContent ?? ''),
      [selector, pattern.source, pattern.flags], { timeout: timeoutMs });
  } catch {
    throw new Error(`${selector} never matched ${pattern}: "${await page.textContent(selector)}"`);
  }
}
