// @ts-check
// The connection: when the server goes away the page says so and keeps trying; when a server
// is back on the same address it reconnects by itself and gets a fresh map. Two servers in
// turn, at --speed 1.

import { after, before, describe, it } from 'node:test';
import assert from 'node:assert/strict';
import { launchBrowser, openDashboard, screenshot, startServer, waitForText } from './harness.mjs';

/** @type {import('./harness.mjs').Server | null} */
let server = null;
/** @type {import('playwright-core').Browser} */
let browser;

describe('reconnecting', () => {
  before(async () => {
    server = await startServer({ speed: 1 });
    browser = await launchBrowser();
  });
  after(async () => {
    await browser?.close();
    await server?.stop();
  });

  it('shows the lost connection and reconnects by itself', async () => {
    const first = /** @type {import('./harness.mjs').Server} */ (server);
    const { page } = await openDashboard(browser, first.url);
    await first.stop();
    await page.waitForSelector('#conn-pill[data-state="waiting"]', { timeout: 5000 });
    await waitForText(page, '#conn-pill', /disconnected.*retrying in \d+ s/);
    await screenshot(page, '14-disconnected');
    server = await startServer({ speed: 1, bind: new URL(first.url).host });
    await page.waitForSelector('#conn-pill[data-state="open"]', { timeout: 10000 });
    await page.waitForFunction(() => Number(document.getElementById('map-info')?.dataset.known ?? 0) > 0);
    assert.match(await page.textContent('#sb-conn') ?? '', /connected/);
  });
});
