// @ts-check
// Driving by hand: what the keys and the stick command, and the repeat loop.

import { describe, it, mock } from 'node:test';
import assert from 'node:assert/strict';
import { TeleopDriver, commandFromKeys, commandFromStick, limited } from '../../../web/teleop.js';

describe('keys and stick', () => {
  it('W/S drive, Q/E and A/D turn, opposite keys cancel', () => {
    assert.deepEqual(commandFromKeys(['KeyW'], 0.3, 1.5), { vx: 0.3, wz: 0 });
    assert.deepEqual(commandFromKeys(['KeyS', 'KeyE'], 0.3, 1.5), { vx: -0.3, wz: -1.5 });
    assert.deepEqual(commandFromKeys(['KeyQ', 'KeyA'], 0.3, 1.5), { vx: 0, wz: 1.5 });
    assert.deepEqual(commandFromKeys(['KeyW', 'KeyS'], 0.3, 1.5), { vx: 0, wz: 0 });
    assert.equal(commandFromKeys(['KeyX', 'Space'], 0.3, 1.5), null);
  });

  it('up on the stick is forward, left turns counter-clockwise, the deflection is capped', () => {
    assert.deepEqual(commandFromStick(0, -1, 0.5, 2), { vx: 0.5, wz: -0 });
    const c = commandFromStick(-2, 0, 0.5, 2);
    assert.equal(c.wz, 2);
  });

  it('never asks for more than the server allows (0.8 m/s, 4 rad/s)', () => {
    assert.deepEqual(limited({ vx: 1.2, wz: -9 }), { vx: 0.8, wz: -4 });
    assert.deepEqual(limited({ vx: -0.3, wz: 1 }), { vx: -0.3, wz: 1 });
  });
});

describe('the teleop loop', () => {
  /** @returns {{api: any, sent: Array<[number, number]>}} */
  const fakeApi = () => {
    /** @type {Array<[number, number]>} */
    const sent = [];
    return { sent, api: { teleop: async (/** @type {number} */ vx, /** @type {number} */ wz) => { sent.push([vx, wz]); } } };
  };
  const settle = () => new Promise((r) => setImmediate(r));

  it('sends at once, repeats every 100 ms, and sends zero once when let go', async () => {
    mock.timers.enable({ apis: ['setInterval'] });
    try {
      const { api, sent } = fakeApi();
      const driver = new TeleopDriver(api, { onCommand: () => {}, onError: () => {} });
      driver.set('keys', { vx: 0.2, wz: 0 });
      await settle();
      assert.deepEqual(sent, [[0.2, 0]]);
      for (let i = 0; i < 3; i++) {
        mock.timers.tick(100);
        await settle();
      }
      assert.equal(sent.length, 4);
      driver.set('keys', null);
      await settle();
      assert.deepEqual(sent.at(-1), [0, 0]);
      mock.timers.tick(1000);
      await settle();
      assert.equal(sent.length, 5, 'nothing more after the zero');
    } finally {
      mock.timers.reset();
    }
  });

  it('the keys win over the stick; stop sends zero and forgets both', async () => {
    const { api, sent } = fakeApi();
    /** @type {Array<unknown>} */
    const commands = [];
    const driver = new TeleopDriver(api, { onCommand: (c) => commands.push(c), onError: () => {} });
    driver.set('stick', { vx: 0.1, wz: 0.1 });
    await settle();
    driver.set('keys', { vx: 0.3, wz: 0 });
    await settle();
    assert.deepEqual(driver.active(), { vx: 0.3, wz: 0 });
    driver.stop();
    await settle();
    assert.deepEqual(sent.at(-1), [0, 0]);
    assert.equal(driver.active(), null);
    assert.equal(commands.at(-1), null);
    driver.reset();
  });
});
