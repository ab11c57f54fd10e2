// @ts-check
// The page's model of the robot, fed messages as the WebSocket delivers them.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import { RobotState } from '../../../web/robotstate.js';
import { encodeCameraFrame, encodeDelta, encodeKeyframe, encodeParticles, syntheticMaze } from '../../../web/synthetic.js';

/**
 * @param {{x: number, y: number, theta: number}} pose
 * @param {{x: number, y: number, theta: number}} odometry
 */
const poseMessage = (pose, odometry) => JSON.stringify({ type: 'pose', pose: { pose, odometry, truth: null, time_us: 1, published_us: Date.now() * 1000 } });

describe('robot state', () => {
  it('holds the map with its deltas applied, and says what changed', () => {
    const s = new RobotState();
    /** @type {unknown[]} */
    const events = [];
    s.on('map', (e) => events.push(e));
    const map = syntheticMaze(64, 48);
    s.handleBinary(encodeKeyframe(map));
    s.handleBinary(encodeDelta(map.epoch, 5, [{ x: 16, y: 0, w: 2, h: 1, cells: new Int8Array([7, 8]) }]));
    assert.deepEqual(events, [{ full: true, rects: [] }, { full: false, rects: [{ x: 16, y: 0, w: 2, h: 1 }] }]);
    assert.equal(s.map?.version, 5);
    assert.deepEqual([...(s.map?.cells.subarray(16, 18) ?? [])], [7, 8]);
    // A delta of an old epoch is counted, not applied, and asks for a fresh keyframe.
    /** @type {string[]} */
    const desyncs = [];
    s.on('desync', (why) => desyncs.push(why));
    s.handleBinary(encodeDelta(map.epoch + 1, 6, []));
    assert.equal(s.badFrames, 1);
    assert.equal(s.map?.version, 5);
    assert.equal(desyncs.length, 1);
  });

  it('a keyframe of a new grid clears the trails and the frontiers drawn on the old one', () => {
    const s = new RobotState();
    const map = syntheticMaze(64, 48);
    s.handleBinary(encodeKeyframe(map));
    s.handleText(poseMessage({ x: 1, y: 1, theta: 0 }, { x: 0, y: 0, theta: 0 }));
    s.handleText(JSON.stringify({ type: 'frontiers', frontiers: [{ x: 1, y: 2, size_m: 0.5, path_distance_m: 1 }] }));
    // The same grid again (a reconnect): the trail stays.
    s.handleBinary(encodeKeyframe(map));
    assert.equal(s.trails.slam.length, 1);
    s.handleBinary(encodeKeyframe({ ...map, epoch: map.epoch + 1 }));
    assert.equal(s.trails.slam.length, 0);
    assert.equal(s.frontiers, null);
    // The odometry trail is anchored again at the next pose.
    s.handleText(poseMessage({ x: 2, y: 1, theta: 0 }, { x: 5, y: 5, theta: 0 }));
    assert.deepEqual(s.trails.odometry.at(0), { x: 2, y: 1 });
  });

  it('counts bad frames and bad JSON instead of throwing', () => {
    const s = new RobotState();
    s.handleBinary(new ArrayBuffer(3));
    s.handleText('{not json');
    assert.equal(s.badFrames, 2);
  });

  it('draws the odometry trail in the map frame, anchored at the first pose', () => {
    const s = new RobotState();
    s.handleText(poseMessage({ x: 1, y: 1, theta: Math.PI / 2 }, { x: 0, y: 0, theta: 0 }));
    s.handleText(poseMessage({ x: 1, y: 1.5, theta: Math.PI / 2 }, { x: 0.5, y: 0, theta: 0 }));
    const last = s.trails.odometry.at(s.trails.odometry.length - 1);
    assert.ok(Math.abs(last.x - 1) < 1e-9 && Math.abs(last.y - 1.5) < 1e-9, JSON.stringify(last));
    assert.equal(s.trails.slam.length, 2);
  });

  it('keeps particles, telemetry and status', () => {
    const s = new RobotState();
    s.handleBinary(encodeParticles([1, 2, 3, 0.5]));
    assert.equal(s.particles?.count, 1);
    let added = 0;
    s.on('telemetry', (n) => { added += n; });
    s.handleText(JSON.stringify({ type: 'telemetry', samples: [{ seq: 1, t: 0.1, cmd: [0, 0], measured: [0, 0], wheel_target: [0, 0], wheel_measured: [0, 0], pwm: [0, 0] }] }));
    assert.equal(added, 1);
    /** @type {string[]} */
    const states = [];
    s.on('status', (st) => states.push(st.navigation.state));
    s.handleText(JSON.stringify({ type: 'status', status: { navigation: { state: 'idle' } } }));
    assert.deepEqual(states, ['idle']);
    assert.equal(s.frontiers, null, 'no frontiers before the server streams them');
    s.handleText(JSON.stringify({ type: 'frontiers', frontiers: [{ x: 1, y: 2, size_m: 0.4, path_distance_m: 3 }] }));
    assert.equal(/** @type {any} */ (s).frontiers.length, 1);
  });

  it('pairs a camera frame with the message of its seq, and keeps only the newest', () => {
    const s = new RobotState();
    /** @type {Array<number | null>} */
    const shots = [];
    s.on('camera', (shot) => shots.push(shot.info?.seq ?? null));
    const info = (/** @type {number} */ seq) => JSON.stringify({
      type: 'camera', camera: { seq, time_us: 1, camera: 'sim', width: 640, height: 480, process_ms: 3, tags: [], cones: [], sightings: 0 },
    });
    s.handleText(info(7));
    s.handleBinary(encodeCameraFrame(7, new Uint8Array([0xff, 0xd8])));
    assert.equal(s.camera?.info?.width, 640);
    assert.deepEqual([...(s.camera?.jpeg ?? [])], [0xff, 0xd8]);
    // A frame whose message went missing is shown without detections, not with another frame's.
    s.handleText(info(8));
    s.handleBinary(encodeCameraFrame(9, new Uint8Array([1])));
    assert.equal(s.camera?.seq, 9);
    assert.equal(s.camera?.info, null);
    // Nor is a message used twice.
    s.handleBinary(encodeCameraFrame(8, new Uint8Array([1])));
    assert.equal(s.camera?.info, null);
    // The seq past 2^32 still pairs.
    s.handleText(info(2 ** 32 + 3));
    s.handleBinary(encodeCameraFrame(3, new Uint8Array([1])));
    const shot = /** @type {import('../../../web/robotstate.js').CameraShot} */ (s.camera);
    assert.equal(shot.info?.seq, 2 ** 32 + 3);
    assert.deepEqual(shots, [7, null, null, 2 ** 32 + 3]);
    assert.equal(s.cameraFrames, 4);
    s.handleBinary(encodeCameraFrame(1, new Uint8Array(0)).slice(0, 6));
    assert.equal(s.badFrames, 1);
  });

  it('keeps the landmarks, decoded, and redraws for them', () => {
    const s = new RobotState();
    assert.equal(s.landmarks === null, true, "no landmarks before the server sends them");
    /** @type {number[]} */
    const counts = [];
    s.on('landmarks', (l) => counts.push(l.landmarks.length));
    const r0 = s.revision;
    s.handleText(JSON.stringify({
      type: 'landmarks',
      landmarks: {
        frames: 3,
        landmarks: [{ id: 1, kind: { crate: { tag_ids: [1, 2], colour: 'red' } }, mean: [1, 2], std_m: 0.01, sightings: 4, confirmed: true }],
        report: ['Pos: (1.0, 2.0), ID: 1 & 2, Color: Red'],
      },
    }));
    assert.equal(s.landmarks?.landmarks[0].tagIds.join(), '1,2');
    assert.deepEqual(s.landmarks?.report, ['Pos: (1.0, 2.0), ID: 1 & 2, Color: Red']);
    assert.ok(s.revision > r0);
    s.setLandmarks({ frames: 4, landmarks: [], report: [] });
    assert.deepEqual(counts, [1, 0]);
  });
});
