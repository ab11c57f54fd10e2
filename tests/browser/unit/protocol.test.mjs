// @ts-check
// The binary frames of docs/api.md: decoded from bytes laid out by hand, and round trips
// through the page's own encoders (synthetic.js) for larger frames.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import {
  FrameError, applyDelta, decodeDelta, decodeFrame, decodeKeyframe, decodeParticles, decodeScan, frameType,
} from '../../../web/protocol.js';
import { encodeDelta, encodeKeyframe, encodeParticles, encodeScan, syntheticMaze } from '../../../web/synthetic.js';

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
