// @ts-check
/**
 * The WebSocket's binary frames (docs/api.md, "Binary frames") and `GET /api/map/distance`'s
 * field in the keyframe's layout, decoded without the DOM; and the landmarks' JSON made into
 * one shape (`decodeLandmark`).
 *
 * Every frame starts with a 4-byte header whose byte 0 is the type. Numbers are little-endian.
 * Decoders check lengths and throw a `FrameError` on a frame that does not fit its own header,
 * so a bad frame is counted and skipped, never half-applied.
 * @module
 */

/** The streams of `/ws`, for `{"subscribe": [...]}` (a server ignores names it does not know). */
export const STREAMS = /** @type {const} */ ([
  'status', 'pose', 'map', 'particles', 'scan', 'path', 'telemetry', 'pid', 'frontiers', 'landmarks', 'camera',
]);

export const FRAME_KEYFRAME = 1;
export const FRAME_DELTA = 2;
export const FRAME_PARTICLES = 3;
export const FRAME_SCAN = 4;
export const FRAME_CAMERA = 5;
/** `GET /api/map/distance`'s body; never a WebSocket frame. */
export const FRAME_DISTANCE = 6;

const KEYFRAME_HEADER_BYTES = 32;
const DELTA_HEADER_BYTES = 16;
const TILE_HEADER_BYTES = 8;
const PARTICLES_HEADER_BYTES = 8;
const PARTICLE_BYTES = 16;
const SCAN_HEADER_BYTES = 20;
const BEAM_BYTES = 8;
const CAMERA_HEADER_BYTES = 8;

/** A frame that does not match the layout of docs/api.md. */
export class FrameError extends Error {
  /** @param {string} message */
  constructor(message) {
    super(message);
    this.name = 'FrameError';
  }
}

/**
 * The occupancy grid: int8 log-odds, row-major, row 0 the lowest y (see grid.js for what the
 * values mean).
 * @typedef {object} GridMap
 * @property {number} epoch grid replaced (mode change, reset, loaded map)
 * @property {number} version changes with every update
 * @property {number} width cells
 * @property {number} height cells
 * @property {number} resolutionM metres per cell
 * @property {number} originXM x of the lower-left corner of cell (0, 0), m
 * @property {number} originYM y of the lower-left corner of cell (0, 0), m
 * @property {Int8Array} cells width·height log-odds
 */

/** A block of cells, in cells. @typedef {{x: number, y: number, w: number, h: number}} CellRect */

/** @typedef {{x: number, y: number, theta: number}} Pose */

/**
 * Particles as one flat array: x m, y m, theta rad, weight for each.
 * @typedef {{count: number, data: Float32Array}} Particles
 */

/**
 * A lidar scan in the robot frame, with the estimated pose of the robot when it arrived.
 * @typedef {object} Scan
 * @property {Pose} poseInMap
 * @property {Float32Array} anglesRad counter-clockwise from forward
 * @property {Float32Array} rangesM 0 = no return
 */

/**
 * A camera frame: the JPEG that the `camera` text message just before it describes.
 * @typedef {object} CameraFrame
 * @property {number} seq the low 32 bits of the camera message's `seq`
 * @property {Uint8Array<ArrayBuffer>} jpeg a view into the frame's buffer
 */

/**
 * @typedef {{type: 'keyframe', map: GridMap}
 *   | {type: 'delta', epoch: number, version: number, tiles: DeltaTile[]}
 *   | {type: 'particles', particles: Particles}
 *   | {type: 'scan', scan: Scan}
 *   | {type: 'camera-frame'} & CameraFrame} Frame
 */

/** @typedef {CellRect & {cells: Int8Array}} DeltaTile */

/**
 * The type byte of a frame.
 * @param {ArrayBuffer} buf
 * @returns {number}
 */
export function frameType(buf) {
  if (buf.byteLength < 4) throw new FrameError(`frame of ${buf.byteLength} bytes has no header`);
  return new DataView(buf).getUint8(0);
}

/**
 * Decodes any binary frame.
 * @param {ArrayBuffer} buf
 * @returns {Frame}
 */
export function decodeFrame(buf) {
  const type = frameType(buf);
  switch (type) {
    case FRAME_KEYFRAME: return { type: 'keyframe', map: decodeKeyframe(buf) };
    case FRAME_DELTA: return { type: 'delta', ...decodeDelta(buf) };
    case FRAME_PARTICLES: return { type: 'particles', particles: decodeParticles(buf) };
    case FRAME_SCAN: return { type: 'scan', scan: decodeScan(buf) };
    case FRAME_CAMERA: return { type: 'camera-frame', ...decodeCameraFrame(buf) };
    default: throw new FrameError(`unknown frame type ${type}`);
  }
}

/**
 * The keyframe's header (the distance field's too), its cells checked to follow it.
 * @param {ArrayBuffer} buf
 * @param {string} what
 * @returns {Omit<GridMap, 'cells'>}
 */
function gridHeader(buf, what) {
  expectAtLeast(buf, KEYFRAME_HEADER_BYTES, `${what} header`);
  const v = new DataView(buf);
  const width = v.getUint32(12, true);
  const height = v.getUint32(16, true);
  expectAtLeast(buf, KEYFRAME_HEADER_BYTES + width * height, `${what} of ${width}×${height} cells`);
  return {
    epoch: v.getUint32(4, true),
    version: v.getUint32(8, true),
    width,
    height,
    resolutionM: v.getFloat32(20, true),
    originXM: v.getFloat32(24, true),
    originYM: v.getFloat32(28, true),
  };
}

/**
 * @param {ArrayBuffer} buf
 * @returns {GridMap}
 */
export function decodeKeyframe(buf) {
  const grid = gridHeader(buf, 'keyframe');
  const end = KEYFRAME_HEADER_BYTES + grid.width * grid.height;
  return { ...grid, cells: new Int8Array(buf.slice(KEYFRAME_HEADER_BYTES, end)) };
}

/**
 * The obstacle distance field of `GET /api/map/distance` (the server's exact transform of the
 * map of this epoch and version).
 * @typedef {Omit<GridMap, 'cells'> & {distancesM: Float32Array}} DistanceField
 */

/**
 * Every cell's distance to the nearest obstacle, m: a byte of centimetres each, 255 (2.55 m
 * or more, or no obstacle at all) as Infinity.
 * @param {ArrayBuffer} buf
 * @returns {DistanceField}
 */
export function decodeDistanceField(buf) {
  const type = frameType(buf);
  if (type !== FRAME_DISTANCE) throw new FrameError(`a distance field has type ${FRAME_DISTANCE}, not ${type}`);
  const grid = gridHeader(buf, 'distance field');
  const cm = new Uint8Array(buf, KEYFRAME_HEADER_BYTES, grid.width * grid.height);
  const distancesM = Float32Array.from(cm, (c) => (c === 255 ? Infinity : c / 100));
  return { ...grid, distancesM };
}

/**
 * The tiles of a delta frame. Their cells are views into `buf`.
 * @param {ArrayBuffer} buf
 * @returns {{epoch: number, version: number, tiles: DeltaTile[]}}
 */
export function decodeDelta(buf) {
  expectAtLeast(buf, DELTA_HEADER_BYTES, 'delta header');
  const v = new DataView(buf);
  const count = v.getUint32(12, true);
  /** @type {DeltaTile[]} */
  const tiles = [];
  let at = DELTA_HEADER_BYTES;
  for (let i = 0; i < count; i++) {
    expectAtLeast(buf, at + TILE_HEADER_BYTES, `header of tile ${i}`);
    const x = v.getUint16(at, true);
    const y = v.getUint16(at + 2, true);
    const w = v.getUint16(at + 4, true);
    const h = v.getUint16(at + 6, true);
    at += TILE_HEADER_BYTES;
    expectAtLeast(buf, at + w * h, `cells of tile ${i}`);
    tiles.push({ x, y, w, h, cells: new Int8Array(buf, at, w * h) });
    at += w * h;
  }
  return { epoch: v.getUint32(4, true), version: v.getUint32(8, true), tiles };
}

/**
 * Writes a delta's tiles into `map`. A delta of another epoch, or with a tile outside the map,
 * is not applied at all (the server sends a keyframe when the grid changes shape).
 * @param {GridMap} map
 * @param {{epoch: number, version: number, tiles: DeltaTile[]}} delta
 * @returns {CellRect[] | null} the rectangles that changed, or null if the delta did not apply
 */
export function applyDelta(map, delta) {
  if (delta.epoch !== map.epoch) return null;
  for (const t of delta.tiles) {
    if (t.x + t.w > map.width || t.y + t.h > map.height) return null;
  }
  for (const t of delta.tiles) {
    for (let row = 0; row < t.h; row++) {
      map.cells.set(t.cells.subarray(row * t.w, (row + 1) * t.w), (t.y + row) * map.width + t.x);
    }
  }
  map.version = delta.version;
  return delta.tiles.map(({ x, y, w, h }) => ({ x, y, w, h }));
}

/**
 * @param {ArrayBuffer} buf
 * @returns {Particles}
 */
export function decodeParticles(buf) {
  expectAtLeast(buf, PARTICLES_HEADER_BYTES, 'particles header');
  const v = new DataView(buf);
  const count = v.getUint32(4, true);
  expectAtLeast(buf, PARTICLES_HEADER_BYTES + PARTICLE_BYTES * count, `${count} particles`);
  const data = new Float32Array(count * 4);
  for (let i = 0, at = PARTICLES_HEADER_BYTES; i < data.length; i++, at += 4) {
    data[i] = v.getFloat32(at, true);
  }
  return { count, data };
}

/**
 * @param {ArrayBuffer} buf
 * @returns {Scan}
 */
export function decodeScan(buf) {
  expectAtLeast(buf, SCAN_HEADER_BYTES, 'scan header');
  const v = new DataView(buf);
  const count = v.getUint32(4, true);
  expectAtLeast(buf, SCAN_HEADER_BYTES + BEAM_BYTES * count, `${count} beams`);
  const anglesRad = new Float32Array(count);
  const rangesM = new Float32Array(count);
  for (let i = 0, at = SCAN_HEADER_BYTES; i < count; i++, at += BEAM_BYTES) {
    anglesRad[i] = v.getFloat32(at, true);
    rangesM[i] = v.getFloat32(at + 4, true);
  }
  return {
    poseInMap: { x: v.getFloat32(8, true), y: v.getFloat32(12, true), theta: v.getFloat32(16, true) },
    anglesRad,
    rangesM,
  };
}

/**
 * Type 5: the header, u32 `seq`, then the JPEG to the end of the frame.
 * @param {ArrayBuffer} buf
 * @returns {CameraFrame}
 */
export function decodeCameraFrame(buf) {
  expectAtLeast(buf, CAMERA_HEADER_BYTES, 'camera frame header');
  const seq = new DataView(buf).getUint32(4, true);
  return { seq, jpeg: new Uint8Array(buf, CAMERA_HEADER_BYTES) };
}

/**
 * Whether a camera message's `seq` (up to 2^53) is the one a binary frame carries (its low 32
 * bits).
 * @param {number} messageSeq
 * @param {number} frameSeq
 */
export function sameCameraSeq(messageSeq, frameSeq) {
  return messageSeq % 2 ** 32 === frameSeq;
}

/**
 * A landmark as the page uses it, whatever the server's spelling.
 * @typedef {object} Landmark
 * @property {number} id
 * @property {'crate' | 'cone'} kind
 * @property {number[]} tagIds a crate's tags (empty for a cone)
 * @property {string | null} colour lower case: a cone's, or the cone on a crate (null: none seen)
 * @property {number} x map frame, m
 * @property {number} y map frame, m
 * @property {number} stdM standard deviation of the position, m (NaN when not given)
 * @property {number} sightings
 * @property {boolean} confirmed
 */

/**
 * `GET /api/landmarks`, the `landmarks` stream's object.
 * @typedef {{frames: number, landmarks: Landmark[], report: string[]}} Landmarks
 */

/**
 * Makes one landmark of the server's JSON into a `Landmark`, or null when it has no position.
 * The server's: `{"kind": {"type": "crate", "ids": [1, 2], "colour": "red"}}` or
 * `{"type": "cone", "colour"}`, `mean` as `{x, y}`, `std_m`. Also takes `kind` keyed by
 * variant (`{"crate": {"tag_ids", "colour"}}`, any case) or a string with the fields beside it,
 * `mean` as `[x, y]` (or `position`), and `std` or a 2 × 2 `covariance` for `std_m`.
 * @param {any} raw
 * @returns {Landmark | null}
 */
export function decodeLandmark(raw) {
  if (!raw || typeof raw !== 'object') return null;
  const xy = point(raw.mean ?? raw.position ?? raw.centre ?? raw.center ?? raw);
  if (!xy) return null;
  /** @type {any} */
  let fields = raw;
  let kind = '';
  if (typeof raw.kind === 'string') {
    kind = raw.kind.toLowerCase();
  } else if (raw.kind && typeof raw.kind === 'object') {
    const key = Object.keys(raw.kind)[0] ?? '';
    if (typeof raw.kind.type === 'string' || typeof raw.kind.kind === 'string') {
      kind = (raw.kind.type ?? raw.kind.kind).toLowerCase();
      fields = { ...raw, ...raw.kind };
    } else {
      kind = key.toLowerCase();
      fields = { ...raw, ...(typeof raw.kind[key] === 'object' ? raw.kind[key] : { colour: raw.kind[key] }) };
    }
  }
  const tags = fields.ids ?? fields.tag_ids ?? fields.tags ?? (fields.tag_id ?? fields.tag) ?? [];
  const tagIds = (Array.isArray(tags) ? tags : [tags]).map(Number).filter(Number.isFinite);
  const colour = fields.colour ?? fields.color ?? fields.cone ?? null;
  const cov = raw.covariance ?? raw.cov;
  const std = raw.std_m ?? raw.std ?? raw.sigma_m ?? (cov ? Math.sqrt(largestEigenvalue(cov)) : NaN);
  return {
    id: Number(raw.id ?? raw.landmark_id ?? NaN),
    kind: kind === 'cone' ? 'cone' : 'crate',
    tagIds,
    colour: typeof colour === 'string' ? colour.toLowerCase() : null,
    x: xy[0],
    y: xy[1],
    stdM: Number(std),
    sightings: Number(raw.sightings ?? raw.count ?? raw.observations ?? 0),
    confirmed: !!raw.confirmed,
  };
}

/**
 * The landmarks' object of the stream or `GET /api/landmarks`, landmarks without a position
 * left out.
 * @param {any} raw
 * @returns {Landmarks}
 */
export function decodeLandmarks(raw) {
  /** @type {Landmark[]} */
  const landmarks = [];
  for (const l of Array.isArray(raw?.landmarks) ? raw.landmarks : []) {
    const d = decodeLandmark(l);
    if (d) landmarks.push(d);
  }
  return {
    frames: Number(raw?.frames ?? 0),
    landmarks,
    report: Array.isArray(raw?.report) ? raw.report.map(String) : [],
  };
}

/**
 * `[x, y]` or `{x, y}` as `[x, y]`, or null when it is neither (or not finite).
 * @param {unknown} p
 * @returns {[number, number] | null}
 */
export function point(p) {
  const v = /** @type {any} */ (p);
  const xy = Array.isArray(v) ? [v[0], v[1]] : v && typeof v === 'object' ? [v.x, v.y] : [];
  return typeof xy[0] === 'number' && typeof xy[1] === 'number' && Number.isFinite(xy[0]) && Number.isFinite(xy[1])
    ? [xy[0], xy[1]] : null;
}

/**
 * The larger eigenvalue of a symmetric 2 × 2 matrix, given as `[[a, b], [b, d]]` or flat
 * `[a, b, b, d]` (or `[a, b, d]`).
 * @param {any} m
 */
function largestEigenvalue(m) {
  const f = Array.isArray(m) ? m.flat() : [];
  const [a, b, d] = f.length === 3 ? f : [f[0], f[1], f[3]];
  if (![a, b, d].every((v) => typeof v === 'number')) return NaN;
  return (a + d) / 2 + Math.sqrt(((a - d) / 2) ** 2 + b * b);
}

/**
 * @param {ArrayBuffer} buf
 * @param {number} bytes
 * @param {string} what
 */
function expectAtLeast(buf, bytes, what) {
  if (buf.byteLength < bytes) {
    throw new FrameError(`${what} needs ${bytes} bytes, the frame has ${buf.byteLength}`);
  }
}
