// @ts-check
// A server started with --token: the page asks for it, says when it is refused, and connects
// with the right one. One server, at --speed 1.

import { after, before, describe, it } from 'node:test';
import assert from 'node:assert/strict';
import { launchBrowser, openDashboard, screenshot, startServer, waitForText } from './harness.mjs';

const TOKEN = 'e2e-s3cret-0123456789';

/** @type {import('./harness.mjs').Server} */
let server;
/** @type {import('playwright-core').Browser} */
let browser;

describe('the token prompt', () => {
  before(async () => {
    server = await startServer({ speed: 1, token: TOKEN });
    browser = await launchBrowser();
  });
  after(async () => {
    await browser?.close();
    await server?.stop();
  });

  it('asks for the token, refuses a wrong one, connects with the right one', async () => {
    const { page } = await openDashboard(browser, server.url, { waitForMap: false });
    await page.waitForSelector('#token-dialog[open]');
    await screenshot(page, '15-token-prompt');
    await page.fill('#token-input', 'wrong');
    await page.press('#token-input', 'Enter');
    await page.waitForSelector('#token-dialog[open] #token-error:not([hidden])');
    await waitForText(page, '#token-error', /refused/);
    await page.fill('#token-input', TOKEN);
    await page.press('#token-input', 'Enter');
    await page.waitForSelector('#conn-pill[data-state="open"]');
    await page.waitForFunction(() => Number(document.getElementById('map-info')?.dataset.known ?? 0) > 0);
    assert.equal(await page.isVisible('#token-dialog'), false);
    // The download links carry the token, since a link cannot send a header.
    const href = await page.getAttribute('#dl-map', 'href');
    assert.match(href ?? '', new RegExp(`/api/map\\.map\\?token=${TOKEN}$`));
    const r = await page.evaluate((h) => fetch(/** @type {string} */ (h)).then((x) => x.status), href);
    assert.equal(r, 200);
  });
});
