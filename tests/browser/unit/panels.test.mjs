// @ts-check
// What the panels say, from the pure functions behind them.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import { describeNavigation } from '../../../web/navpanel.js';
import { describeConnection, describeLink } from '../../../web/statusbar.js';
import { explorationFacts } from '../../../web/explorepanel.js';
import { RateMeter } from '../../../web/rates.js';
import { yRange } from '../../../web/plots.js';
import { heatColour, logOddsPalette } from '../../../web/mapimage.js';

describe('panels', () => {
  it('the link reads device by device on the real robot, and a pause is bad news', () => {
    const link = {
      kind: /** @type {'serial'} */ ('serial'), connected: true, lidar_connected: false, telemetry_hz: 220, scan_hz: 0,
      dropped_frames: 25, garbage_bytes: 600, frames: 9000, firmware: /** @type {'stock'} */ ('stock'), lidar: null,
      last_error: 'lidar: the lidar sent nothing for 500 ms',
    };
    const d = describeLink(link, 50, 'lidar down: the lidar sent nothing for 500 ms');
    assert.equal(d.text, 'serial pico up (stock firmware), lidar DOWN: telemetry 220 Hz, scans 0 Hz, control 50 Hz' +
      ' · 25 bad frames, 600 garbage bytes · PAUSED, lidar down: the lidar sent nothing for 500 ms');
    assert.equal(d.bad, true);
    const sim = { ...link, kind: /** @type {'sim'} */ ('sim'), lidar_connected: true, dropped_frames: 0, garbage_bytes: 0, last_error: null };
    assert.deepEqual(describeLink(sim, 50, null), { text: 'sim link up: telemetry 220 Hz, scans 0 Hz, control 50 Hz', bad: false });
  });

  it('navigation states read as people say them, with the planner\'s reason', () => {
    assert.equal(describeNavigation({ state: 'failed', code: 'unreachable', reason: 'the goal is unreachable from the start' }).text,
      'failed: the goal is unreachable from the start');
    assert.deepEqual(describeNavigation({ state: 'following', remaining_m: 1.234 }), { text: 'following, 1.23 m to go', tone: 'busy' });
    assert.equal(describeNavigation({ state: 'reached', error_m: 0.0165 }).tone, 'ok');
    assert.equal(describeNavigation({ state: 'cancelled', by: 'estop' }).text, 'cancelled by estop');
  });

  it('the connection shows its countdown and a stalled stream', () => {
    assert.equal(describeConnection({ phase: 'open', attempt: 0, retryAtMs: 0, detail: '' }, 0, 100).state, 'open');
    assert.equal(describeConnection({ phase: 'open', attempt: 0, retryAtMs: 0, detail: '' }, 0, 5000).state, 'stale');
    assert.equal(describeConnection({ phase: 'waiting', attempt: 2, retryAtMs: 2100, detail: 'connection lost' }, 0, 0).text,
      'disconnected (connection lost), retrying in 3 s');
  });

  it('exploration that is not available says so; when it is, its state and progress', () => {
    assert.deepEqual(explorationFacts({ available: false }), [['state', 'not available']]);
    const facts = Object.fromEntries(explorationFacts({
      available: true, active: true, state: 'EXPLORING_MAP', status_code: 0, frontiers: 4, elapsed_s: 12, reason: 'frontiers found',
      frontier_ms: { mean: 1.25, max: 3 }, blacklist: [], home: { x: 0.3, y: 0.3, theta: 0 }, coverage: 0.875, mapped_m2: 7.5,
    }));
    assert.equal(facts.state, 'EXPLORING_MAP');
    assert.equal(facts.status, 'in progress');
    assert.equal(facts.frontiers, '4');
    assert.equal(facts.mapped, '7.5 m² free');
    assert.equal(facts.coverage, '87.5 % of the reachable world');
    assert.equal(facts.elapsed, '12.0 s');
    assert.equal(facts.reason, 'frontiers found');
    assert.equal(explorationFacts({ available: true, active: false, state: null })[0][1], 'not started');
  });

  it('rates are events per second over the window', () => {
    const r = new RateMeter(2000, 8);
    for (let t = 0; t < 3000; t += 10) r.add(t);
    assert.ok(Math.abs(r.rate(3000) - 100) < 6, String(r.rate(3000)));
    assert.equal(r.rate(10000), 0);
  });

  it('plots hold zero and at least the minimum span', () => {
    const lines = [{ label: '', colour: '', xs: [0, 1], ys: [0.2, 0.3], from: 0, to: 2 }];
    const { lo, hi } = yRange(lines, 1);
    assert.ok(lo <= 0 && hi >= 0.3 && hi - lo >= 1);
  });

  it('map colours: occupied darker than unknown darker than free; heat fades out', () => {
    const lut = logOddsPalette();
    const grey = (/** @type {number} */ v) => lut[v + 128] & 0xff;
    assert.ok(grey(127) < grey(0) && grey(0) < grey(-127));
    assert.ok(grey(10) > grey(100), 'more confident walls are darker');
    assert.equal(heatColour(10), 0);
    assert.ok(heatColour(0) >>> 24 > heatColour(0.5) >>> 24);
  });
});
