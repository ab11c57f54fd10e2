// @ts-check
// When the page may drive its step. (The server measures it: robot-core's control::step_response
// and its tests.)

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import { roomNeededM, stepBlocker } from '../../../web/stepresponse.js';
import { syntheticMaze } from '../../../web/synthetic.js';

describe('the step runs only when it is safe', () => {
  const map = syntheticMaze(200, 200);
  // In the synthetic maze, rooms are 0.6 m: no room for the step's ~0.8 m anywhere.
  const pose = { x: 0.2, y: 0.2, theta: 0 };
  const at = { linkKind: 'sim', estop: false, map, pose, decelMps2: 1 };
  it('needs the simulator, no e-stop and room ahead', () => {
    assert.ok(roomNeededM(1) > 0.6 + 0.045);
    assert.match(/** @type {string} */ (stepBlocker({ ...at, linkKind: 'serial' })), /simulated robot/);
    assert.match(/** @type {string} */ (stepBlocker({ ...at, estop: true })), /emergency stop/);
    assert.match(/** @type {string} */ (stepBlocker(at)), /free space/);
    const open = { ...map, cells: new Int8Array(map.cells.length).fill(-50) };
    assert.equal(stepBlocker({ ...at, map: open }), null);
  });
});
