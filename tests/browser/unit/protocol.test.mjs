// @ts-check
// The binary frames of docs/api.md: decoded from bytes laid out by hand, and round trips
// through the page's own encoders (synthetic.js) for larger frames.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import {
  FrameError, STREAMS, applyDelta, decodeCameraFrame, decodeDelta, decodeDistanceField, decodeFrame, decodeKeyframe, decodeLandmark,
  decodeLandmarks, decodeParticles, decodeScan, frameType, point, sameCameraSeq,
} from '../../../web/protocol.js';
import { encodeCameraFrame, encodeDelta, encodeKeyframe, encodeParticles, encodeScan, syntheticMaze } from '../../../web/synthetic.js';

/** A 3 × 2 keyframe written byte by byte from the table in docs/api.md. */
function handMadeKeyframe() {
  const buf = new ArrayBuffer(32 + 6);
  const v = new DataView(buf);
  v.setUint8(0, 1);
  v.setUint32(4, 7, true); // epoch
  v.setUint32(8, 42, true); // version
  v.setUint32(12, 3, true); // width
  v.setUint32(16, 2, true); // height
  v.setFloat32(20, 0.05, true);
  v.setFloat32(24, -4.695, true);
  v.setFloat32(28, -1.5, true);
  new Int8Array(buf, 32).set([-127, 0, 127, 5, -5, 0]);
  return buf;
}

describe('keyframes', () => {
  it('decode every header field and the cells, row 0 first', () => {
    const map = decodeKeyframe(handMadeKeyframe());
    assert.equal(map.epoch, 7);
    assert.equal(map.version, 42);
    assert.equal(map.width, 3);
    assert.equal(map.height, 2);
    assert.ok(Math.abs(map.resolutionM - 0.05) < 1e-7);
    assert.ok(Math.abs(map.originXM + 4.695) < 1e-6);
    assert.equal(map.originYM, -1.5);
    assert.deepEqual([...map.cells], [-127, 0, 127, 5, -5, 0]);
  });

  it('own their cells: the frame buffer can be reused', () => {
    const buf = handMadeKeyframe();
    const map = decodeKeyframe(buf);
    new Int8Array(buf, 32).fill(9);
    assert.equal(map.cells[0], -127);
  });

  it('round-trip an 800 × 800 map', () => {
    const map = syntheticMaze(800, 800);
    const back = decodeKeyframe(encodeKeyframe(map));
    assert.equal(back.width, 800);
    assert.deepEqual(back.cells, map.cells);
  });

  it('refuse a frame shorter than its header says', () => {
    assert.throws(() => decodeKeyframe(handMadeKeyframe().slice(0, 36)), FrameError);
    assert.throws(() => decodeKeyframe(new ArrayBuffer(20)), FrameError);
  });
});

describe('the distance field', () => {
  it('has the keyframe header with type 6 and centimetres per cell, 255 for far or none', () => {
    const buf = handMadeKeyframe();
    new DataView(buf).setUint8(0, 6);
    new Uint8Array(buf, 32).set([0, 5, 255, 7, 60, 254]);
    const field = decodeDistanceField(buf);
    const { distancesM, ...header } = field;
    const { cells: _cells, ...keyframeHeader } = decodeKeyframe(handMadeKeyframe());
    assert.deepEqual(header, keyframeHeader);
    assert.deepEqual([...distancesM].map((d) => (d === Infinity ? d : Math.round(d * 100))), [0, 5, Infinity, 7, 60, 254]);
  });

  it('refuses a keyframe and a truncated field', () => {
    assert.throws(() => decodeDistanceField(handMadeKeyframe()), FrameError);
    const buf = handMadeKeyframe();
    new DataView(buf).setUint8(0, 6);
    assert.throws(() => decodeDistanceField(buf.slice(0, 36)), FrameError);
  });
});

describe('deltas', () => {
  it('applied to a keyframe give the cells of the newer keyframe', () => {
    const map = syntheticMaze(40, 33);
    const client = decodeKeyframe(encodeKeyframe(map));
    // The server's newer map: two tiles changed, one an edge tile of 8 × 1 cells.
    const newer = { ...map, version: map.version + 1, cells: map.cells.slice() };
    const tiles = [{ x: 16, y: 16, w: 16, h: 16 }, { x: 32, y: 32, w: 8, h: 1 }].map((t) => {
      const cells = new Int8Array(t.w * t.h);
      for (let i = 0; i < cells.length; i++) cells[i] = ((i * 37) % 255) - 127;
      for (let row = 0; row < t.h; row++) newer.cells.set(cells.subarray(row * t.w, (row + 1) * t.w), (t.y + row) * map.width + t.x);
      return { ...t, cells };
    });
    const delta = decodeDelta(encodeDelta(map.epoch, newer.version, tiles));
    const rects = applyDelta(client, delta);
    assert.deepEqual(rects, [{ x: 16, y: 16, w: 16, h: 16 }, { x: 32, y: 32, w: 8, h: 1 }]);
    assert.equal(client.version, newer.version);
    assert.deepEqual(client.cells, newer.cells);
  });

  it('of another epoch, or with a tile outside the map, change nothing', () => {
    const map = syntheticMaze(32, 32);
    const client = decodeKeyframe(encodeKeyframe(map));
    const tile = { x: 0, y: 0, w: 2, h: 1, cells: new Int8Array([99, 99]) };
    assert.equal(applyDelta(client, decodeDelta(encodeDelta(map.epoch + 1, 9, [tile]))), null);
    const outside = { x: 31, y: 0, w: 2, h: 1, cells: new Int8Array([99, 99]) };
    assert.equal(applyDelta(client, decodeDelta(encodeDelta(map.epoch, 9, [tile, outside]))), null);
    assert.deepEqual(client.cells, map.cells);
    assert.equal(client.version, map.version);
  });

  it('refuse a truncated tile', () => {
    const buf = encodeDelta(1, 2, [{ x: 0, y: 0, w: 4, h: 4, cells: new Int8Array(16) }]);
    assert.throws(() => decodeDelta(buf.slice(0, buf.byteLength - 1)), FrameError);
  });
});

describe('particles and scans', () => {
  it('particles decode as x, y, theta, weight', () => {
    const buf = new ArrayBuffer(8 + 32);
    const v = new DataView(buf);
    v.setUint8(0, 3);
    v.setUint32(4, 2, true);
    [1.5, -2, 0.25, 0.5, 3, 4, -1, 0.5].forEach((x, i) => v.setFloat32(8 + 4 * i, x, true));
    const p = decodeParticles(buf);
    assert.equal(p.count, 2);
    assert.deepEqual([...p.data], [1.5, -2, 0.25, 0.5, 3, 4, -1, 0.5]);
    assert.equal(decodeParticles(encodeParticles(p.data)).count, 2);
    assert.throws(() => decodeParticles(buf.slice(0, 30)), FrameError);
  });

  it('a scan decodes its pose and beams', () => {
    const angles = Float32Array.from({ length: 360 }, (_, i) => (i * Math.PI) / 180);
    const ranges = Float32Array.from({ length: 360 }, (_, i) => (i % 7 === 0 ? 0 : 1 + i / 100));
    const buf = encodeScan({ x: 1, y: 2, theta: 0.5 }, angles, ranges);
    assert.equal(buf.byteLength, 2900, 'the size docs/api.md gives for 360 beams');
    const s = decodeScan(buf);
    assert.deepEqual(s.poseInMap, { x: 1, y: 2, theta: 0.5 });
    assert.deepEqual(s.anglesRad, angles);
    assert.deepEqual(s.rangesM, ranges);
  });

  it('decodeFrame dispatches on the type byte and refuses unknown types', () => {
    assert.equal(decodeFrame(handMadeKeyframe()).type, 'keyframe');
    assert.equal(frameType(encodeParticles([])), 3);
    const odd = new ArrayBuffer(8);
    new DataView(odd).setUint8(0, 9);
    assert.throws(() => decodeFrame(odd), FrameError);
    assert.throws(() => frameType(new ArrayBuffer(2)), FrameError);
  });
});

describe('camera frames', () => {
  it('type 5 decodes its seq and the JPEG to the end, without copying', () => {
    const buf = new ArrayBuffer(8 + 5);
    const v = new DataView(buf);
    v.setUint8(0, 5);
    v.setUint32(4, 0x01020304, true);
    new Uint8Array(buf, 8).set([0xff, 0xd8, 0xff, 0xd9, 7]);
    const f = decodeCameraFrame(buf);
    assert.equal(f.seq, 0x01020304);
    assert.deepEqual([...f.jpeg], [0xff, 0xd8, 0xff, 0xd9, 7]);
    assert.equal(f.jpeg.buffer, buf);
    const d = decodeFrame(buf);
    assert.equal(d.type, 'camera-frame');
    assert.equal(d.type === 'camera-frame' && d.seq, 0x01020304);
    assert.deepEqual(decodeCameraFrame(encodeCameraFrame(9, new Uint8Array([1, 2]))).seq, 9);
  });

  it('an empty JPEG is a frame; a frame without its seq is refused', () => {
    assert.equal(decodeCameraFrame(encodeCameraFrame(1, new Uint8Array(0))).jpeg.length, 0);
    assert.throws(() => decodeCameraFrame(encodeCameraFrame(1, new Uint8Array(0)).slice(0, 7)), FrameError);
  });

  it('the message\'s seq matches the frame\'s low 32 bits', () => {
    assert.ok(sameCameraSeq(12, 12));
    assert.ok(sameCameraSeq(2 ** 32 + 5, 5));
    assert.ok(!sameCameraSeq(13, 12));
  });

  it('the streams include landmarks and camera, as the server lists them', () => {
    assert.deepEqual([...STREAMS], ['status', 'pose', 'map', 'particles', 'scan', 'path', 'telemetry', 'pid', 'frontiers', 'landmarks', 'camera']);
  });
});

describe('landmarks', () => {
  it('decode the documented shape: a crate with its tags and cone colour, a cone', () => {
    const crate = decodeLandmark({
      id: 3, kind: { crate: { tag_ids: [1, 2], colour: 'red' } }, mean: [14.4, 10], std_m: 0.004, sightings: 12, confirmed: true,
    });
    assert.deepEqual(crate, {
      id: 3, kind: 'crate', tagIds: [1, 2], colour: 'red', x: 14.4, y: 10, stdM: 0.004, sightings: 12, confirmed: true,
    });
    const cone = decodeLandmark({ id: 4, kind: { cone: { colour: 'blue' } }, mean: [1, 2], std_m: 0.02, sightings: 2, confirmed: false });
    assert.equal(cone?.kind, 'cone');
    assert.equal(cone?.colour, 'blue');
    assert.deepEqual(cone?.tagIds, []);
    assert.equal(cone?.confirmed, false);
    const uncoloured = decodeLandmark({ id: 5, kind: { crate: { tag_ids: [7], colour: null } }, mean: [0, 0], std_m: 0.01, sightings: 1, confirmed: false });
    assert.equal(uncoloured?.colour, null);
  });

  it('decode the server\'s shape: kind tagged by type, ids, mean as {x, y}', () => {
    const crate = decodeLandmark({
      id: 0, kind: { type: 'crate', ids: [1, 2], colour: 'red' }, mean: { x: 14.4, y: 10 }, std_m: 0.004,
      covariance_m2: [[1.6e-5, 0], [0, 1e-5]], sightings: 12, frames: 9, outliers: 0, first_seen_s: 1, last_seen_s: 3, confirmed: true,
    });
    assert.deepEqual(crate, {
      id: 0, kind: 'crate', tagIds: [1, 2], colour: 'red', x: 14.4, y: 10, stdM: 0.004, sightings: 12, confirmed: true,
    });
    const cone = decodeLandmark({ id: 1, kind: { type: 'cone', colour: 'yellow' }, mean: { x: 1, y: 2 }, std_m: 0.02, sightings: 3, confirmed: false });
    assert.deepEqual([cone?.kind, cone?.colour, cone?.tagIds, cone?.x], ['cone', 'yellow', [], 1]);
    const bare = decodeLandmark({ id: 2, kind: { type: 'crate', ids: [7], colour: null }, mean: { x: 0, y: 0 }, std_m: 0.01, sightings: 1, confirmed: false });
    assert.equal(bare?.colour, null);
  });

  it('take the other spellings: {x, y}, a kind string, serde\'s variant names, a covariance', () => {
    const a = decodeLandmark({ id: 1, kind: 'Cone', colour: 'Yellow', mean: { x: 1.5, y: -2 }, std: 0.1, sightings: 3, confirmed: true });
    assert.deepEqual([a?.kind, a?.colour, a?.x, a?.y, a?.stdM], ['cone', 'yellow', 1.5, -2, 0.1]);
    const b = decodeLandmark({ id: 2, kind: { Crate: { tag_ids: [4], colour: 'Green' } }, position: [3, 4], covariance: [[0.04, 0], [0, 0.01]], sightings: 5 });
    assert.deepEqual([b?.kind, b?.tagIds, b?.colour, b?.x, b?.y], ['crate', [4], 'green', 3, 4]);
    assert.ok(Math.abs((b?.stdM ?? 0) - 0.2) < 1e-12);
    assert.equal(b?.confirmed, false);
    const c = decodeLandmark({ id: 6, kind: { type: 'crate', tag_id: 9 }, mean: [0, 1], std_m: 0.01, sightings: 1 });
    assert.deepEqual(c?.tagIds, [9]);
    const d = decodeLandmark({ id: 7, kind: { cone: 'red' }, mean: [0, 1] });
    assert.equal(d?.colour, 'red');
    assert.ok(Number.isNaN(d?.stdM));
  });

  it('without a position there is no landmark, and the set keeps the rest', () => {
    assert.equal(decodeLandmark({ id: 1, kind: 'cone' }), null);
    assert.equal(decodeLandmark({ id: 1, mean: [NaN, 1] }), null);
    assert.equal(decodeLandmark(null), null);
    const set = decodeLandmarks({
      frames: 40,
      landmarks: [{ id: 1, mean: [1, 1], kind: 'cone', colour: 'red' }, { id: 2 }],
      report: ['Pos: (14.4, 10.0), ID: 1 & 2, Color: Red'],
    });
    assert.equal(set.frames, 40);
    assert.deepEqual(set.landmarks.map((l) => l.id), [1]);
    assert.deepEqual(set.report, ['Pos: (14.4, 10.0), ID: 1 & 2, Color: Red']);
    assert.deepEqual(decodeLandmarks(undefined), { frames: 0, landmarks: [], report: [] });
  });

  it('points are [x, y] or {x, y}', () => {
    assert.deepEqual(point([1, 2]), [1, 2]);
    assert.deepEqual(point({ x: 1, y: 2 }), [1, 2]);
    assert.equal(point([1]), null);
    assert.equal(point('1,2'), null);
  });
});
