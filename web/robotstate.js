// @ts-check
/**
 * What the page knows about the robot: the newest value of every stream, the map with its
 * deltas applied, the trails and the telemetry history, the landmarks, and the newest camera
 * frame paired with what perception found on it. Fed the WebSocket's messages, as text or as
 * binary frames; no DOM.
 * @module
 */

import { FrameError, STREAMS, applyDelta, decodeFrame, decodeLandmarks, sameCameraSeq } from './protocol.js';
import { RateMeter } from './rates.js';
import { TelemetryBuffer } from './telemetry.js';
import { Trail } from './trail.js';
import { compose, mapFromOdom } from './geometry.js';

/** @typedef {import('./protocol.js').GridMap} GridMap */
/** @typedef {import('./protocol.js').CellRect} CellRect */
/** @typedef {import('./protocol.js').Pose} Pose */
/** @typedef {import('./protocol.js').Particles} Particles */
/** @typedef {import('./protocol.js').Scan} Scan */
/** @typedef {import('./types.js').Status} Status */
/** @typedef {import('./types.js').PidSettings} PidSettings */
/** @typedef {import('./types.js').TextMessage} TextMessage */
/** @typedef {import('./types.js').Frontier} Frontier */
/** @typedef {import('./types.js').CameraInfo} CameraInfo */
/** @typedef {import('./protocol.js').Landmarks} Landmarks */
/** @typedef {typeof STREAMS[number]} Stream */

const TRAIL_POINTS = 20000;
const TRAIL_STEP_M = 0.01;

/**
 * The newest camera frame: its JPEG, and what perception found on it (null when the frame came
 * without its `camera` message, or after another one).
 * @typedef {object} CameraShot
 * @property {number} seq
 * @property {Uint8Array<ArrayBuffer>} jpeg
 * @property {CameraInfo | null} info
 * @property {number} receivedMs
 */

/**
 * @typedef {object} StateEvents
 * @property {{full: boolean, rects: CellRect[]}} map a keyframe (full) or the tiles of a delta
 * @property {Status} status
 * @property {PidSettings} pid
 * @property {number} telemetry samples added
 * @property {Pose[]} path
 * @property {Frontier[]} frontiers
 * @property {Landmarks} landmarks
 * @property {CameraShot} camera a frame arrived (only the newest is kept)
 * @property {{code: string, message: string}} error an error message from the server
 * @property {string} desync a delta did not fit the map held: a fresh keyframe is needed
 */

export class RobotState {
  constructor() {
    /** @type {GridMap | null} */
    this.map = null;
    /** @type {Pose | null} the fused estimate, at the control rate */
    this.pose = null;
    /** @type {Pose | null} */
    this.odometry = null;
    /** @type {Pose | null} */
    this.truth = null;
    /** Robot time of the newest pose, µs. */
    this.poseTimeUs = 0;
    /** Wall-clock latency of the newest pose, ms (the server stamps `published_us`). */
    this.poseLatencyMs = NaN;
    /** @type {Status | null} */
    this.status = null;
    /** @type {Pose[]} */
    this.path = [];
    /** @type {Particles | null} */
    this.particles = null;
    /** @type {Scan | null} */
    this.scan = null;
    /** @type {PidSettings | null} */
    this.pid = null;
    /** @type {Frontier[] | null} null until the server streams frontiers */
    this.frontiers = null;
    /** @type {Landmarks | null} null until the server sends its landmarks */
    this.landmarks = null;
    /** @type {CameraInfo | null} the newest camera message, waiting for its frame */
    this.cameraInfo = null;
    /** @type {CameraShot | null} */
    this.camera = null;
    /** Camera frames received. */
    this.cameraFrames = 0;
    /** Paths streamed so far: a goal's REST answer older than the latest is not drawn. */
    this.pathRevision = 0;
    this.telemetry = new TelemetryBuffer();
    this.trails = {
      slam: new Trail(TRAIL_POINTS, TRAIL_STEP_M),
      odometry: new Trail(TRAIL_POINTS, TRAIL_STEP_M),
      truth: new Trail(TRAIL_POINTS, TRAIL_STEP_M),
    };
    /** @type {Pose | null} where the odometry trail is anchored in the map */
    this.mapFromOdom = null;
    /** @type {Record<Stream, RateMeter>} messages per second, per stream */
    this.rates = /** @type {any} */ (Object.fromEntries(STREAMS.map((s) => [s, new RateMeter()])));
    this.telemetryRate = new RateMeter();
    /** Frames that did not decode, or deltas that did not apply. */
    this.badFrames = 0;
    /** Goes up with every change that the map view draws. */
    this.revision = 0;
    /** @type {{[K in keyof StateEvents]?: Array<(v: StateEvents[K]) => void>}} */
    this.listeners = {};
  }

  /**
   * @template {keyof StateEvents} K
   * @param {K} event
   * @param {(v: StateEvents[K]) => void} fn
   */
  on(event, fn) {
    (this.listeners[event] ??= /** @type {any} */ ([])).push(fn);
  }

  /**
   * @template {keyof StateEvents} K
   * @param {K} event
   * @param {StateEvents[K]} value
   */
  #emit(event, value) {
    for (const fn of this.listeners[event] ?? []) fn(value);
  }

  /**
   * @param {string} text a JSON message
   * @param {number} [nowMs]
   */
  handleText(text, nowMs = performance.now()) {
    /** @type {TextMessage} */
    let msg;
    try { msg = JSON.parse(text); } catch { this.badFrames++; return; }
    switch (msg.type) {
      case 'pose': {
        this.rates.pose.add(nowMs);
        const { pose, odometry, truth, time_us, published_us } = msg.pose;
        this.pose = pose;
        this.odometry = odometry;
        this.truth = truth;
        this.poseTimeUs = time_us;
        this.poseLatencyMs = Date.now() - published_us / 1000;
        this.mapFromOdom ??= mapFromOdom(pose, odometry);
        this.trails.slam.push(pose.x, pose.y);
        const odomInMap = compose(this.mapFromOdom, odometry);
        this.trails.odometry.push(odomInMap.x, odomInMap.y);
        if (truth) this.trails.truth.push(truth.x, truth.y);
        this.revision++;
        break;
      }
      case 'status':
        this.rates.status.add(nowMs);
        this.status = msg.status;
        this.revision++;
        this.#emit('status', msg.status);
        break;
      case 'path':
        this.rates.path.add(nowMs);
        this.path = msg.path;
        this.pathRevision++;
        this.revision++;
        this.#emit('path', msg.path);
        break;
      case 'telemetry': {
        this.rates.telemetry.add(nowMs);
        const added = this.telemetry.push(msg.samples);
        this.telemetryRate.add(nowMs, added);
        this.#emit('telemetry', added);
        break;
      }
      case 'pid':
        this.rates.pid.add(nowMs);
        this.pid = msg.pid;
        this.#emit('pid', msg.pid);
        break;
      case 'frontiers':
        this.rates.frontiers.add(nowMs);
        this.frontiers = msg.frontiers;
        this.revision++;
        this.#emit('frontiers', msg.frontiers);
        break;
      case 'landmarks':
        this.rates.landmarks.add(nowMs);
        this.setLandmarks(msg.landmarks);
        break;
      case 'camera':
        this.cameraInfo = msg.camera;
        break;
      case 'error':
        this.#emit('error', msg.error);
        break;
      default:
        break;
    }
  }

  /**
   * @param {ArrayBuffer} buf a binary frame
   * @param {number} [nowMs]
   */
  handleBinary(buf, nowMs = performance.now()) {
    let frame;
    try {
      frame = decodeFrame(buf);
    } catch (e) {
      if (!(e instanceof FrameError)) throw e;
      this.badFrames++;
      return;
    }
    switch (frame.type) {
      case 'keyframe': {
        this.rates.map.add(nowMs);
        const replaced = this.map !== null && this.map.epoch !== frame.map.epoch;
        this.map = frame.map;
        // A new grid (loaded, reset, another server): the old trails and frontiers were drawn
        // on the old one.
        if (replaced) this.clearTrails();
        this.frontiers = null;
        this.revision++;
        this.#emit('map', { full: true, rects: [] });
        break;
      }
      case 'delta': {
        if (!this.map) return;
        const rects = applyDelta(this.map, frame);
        if (!rects) {
          this.badFrames++;
          this.#emit('desync', `delta for epoch ${frame.epoch} version ${frame.version}`);
          return;
        }
        this.rates.map.add(nowMs);
        this.revision++;
        this.#emit('map', { full: false, rects });
        break;
      }
      case 'particles':
        this.rates.particles.add(nowMs);
        this.particles = frame.particles;
        this.revision++;
        break;
      case 'scan':
        this.rates.scan.add(nowMs);
        this.scan = frame.scan;
        this.revision++;
        break;
      case 'camera-frame': {
        this.rates.camera.add(nowMs);
        const info = this.cameraInfo && sameCameraSeq(this.cameraInfo.seq, frame.seq) ? this.cameraInfo : null;
        this.cameraInfo = null;
        // Only the newest: the previous frame's buffer is let go here.
        this.camera = { seq: frame.seq, jpeg: frame.jpeg, info, receivedMs: nowMs };
        this.cameraFrames++;
        this.#emit('camera', this.camera);
        break;
      }
    }
  }

  /**
   * Sets the landmarks from the stream's object or `GET /api/landmarks`.
   * @param {unknown} raw
   */
  setLandmarks(raw) {
    this.landmarks = decodeLandmarks(raw);
    this.revision++;
    this.#emit('landmarks', this.landmarks);
  }

  /**
   * Sets a goal's path as POST /api/goal returned it, before the stream confirms it.
   * @param {Pose[]} path
   */
  setPath(path) {
    this.path = path;
    this.revision++;
  }

  /** Clears the trails; the odometry trail is anchored again at the next pose (a pose just
   * set has not arrived yet). */
  clearTrails() {
    for (const t of Object.values(this.trails)) t.clear();
    this.mapFromOdom = null;
    this.revision++;
  }
}
