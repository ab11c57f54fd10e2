// @ts-check
/**
 * The REST client of docs/api.md. Every failure becomes an `ApiError` with the server's stable
 * `code` (or `network` when the server could not be reached).
 * @module
 */

/** @typedef {import('./types.js').Status} Status */
/** @typedef {import('./types.js').PidSettings} PidSettings */
/** @typedef {import('./types.js').SlamMode} SlamMode */
/** @typedef {import('./protocol.js').Pose} Pose */

export class ApiError extends Error {
  /**
   * @param {number} status HTTP status, 0 for a network failure
   * @param {string} code
   * @param {string} message
   */
  constructor(status, code, message) {
    super(message);
    this.name = 'ApiError';
    this.status = status;
    this.code = code;
  }
}

export class Api {
  /**
   * @param {string} baseUrl the server's origin, e.g. `location.origin`
   * @param {string | null} token
   */
  constructor(baseUrl, token) {
    this.baseUrl = baseUrl;
    this.token = token;
    /** Called with every 401, so the page can ask for the token. @type {(e: ApiError) => void} */
    this.onUnauthorized = () => {};
  }

  /**
   * A URL with the token as a query parameter, for links and the WebSocket, which cannot carry
   * a header. The server compares the token byte for byte without URL-decoding it.
   * @param {string} path
   */
  url(path) {
    return this.token ? `${this.baseUrl}${path}?token=${this.token}` : `${this.baseUrl}${path}`;
  }

  wsUrl() {
    return this.url('/ws').replace(/^http/, 'ws');
  }

  /**
   * The body of a request as JSON (or text when it is not JSON).
   * @param {string} method
   * @param {string} path
   * @param {{json?: unknown, text?: string}} [body]
   * @returns {Promise<any>}
   */
  async request(method, path, body = {}) {
    const text = await (await this.#send(method, path, body)).text();
    if (!text) return text;
    try { return JSON.parse(text) ?? text; } catch { return text; }
  }

  /**
   * The body of a `GET` as bytes.
   * @param {string} path
   * @returns {Promise<ArrayBuffer>}
   */
  async bytes(path) {
    return (await this.#send('GET', path, {})).arrayBuffer();
  }

  /**
   * Sends a request; a failure becomes an `ApiError`.
   * @param {string} method
   * @param {string} path
   * @param {{json?: unknown, text?: string}} body
   * @returns {Promise<Response>}
   */
  async #send(method, path, body) {
    /** @type {Record<string, string>} */
    const headers = {};
    if (this.token) headers.Authorization = `Bearer ${this.token}`;
    /** @type {string | undefined} */
    let payload;
    if (body.json !== undefined) {
      headers['Content-Type'] = 'application/json';
      payload = JSON.stringify(body.json);
    } else if (body.text !== undefined) {
      headers['Content-Type'] = 'text/plain';
      payload = body.text;
    }
    let response;
    try {
      response = await fetch(this.baseUrl + path, { method, headers, body: payload, cache: 'no-store' });
    } catch (e) {
      throw new ApiError(0, 'network', `the server did not answer (${e instanceof Error ? e.message : e})`);
    }
    if (response.ok) return response;
    const text = await response.text();
    /** @type {any} */
    let json = null;
    try { json = text ? JSON.parse(text) : null; } catch { /* not JSON: the text is the message */ }
    const err = new ApiError(response.status, json?.error?.code ?? `http_${response.status}`,
      json?.error?.message ?? (text || response.statusText));
    if (response.status === 401) this.onUnauthorized(err);
    throw err;
  }

  /** @returns {Promise<Status>} */
  status() { return this.request('GET', '/api/status'); }

  /**
   * @param {number} x
   * @param {number} y
   * @param {number | null} [theta]
   * @returns {Promise<{path: Pose[]}>}
   */
  goal(x, y, theta = null) {
    return this.request('POST', '/api/goal', { json: theta === null ? { x, y } : { x, y, theta } });
  }

  cancelGoal() { return this.request('DELETE', '/api/goal'); }

  /**
   * @param {number} vx m/s
   * @param {number} wz rad/s
   */
  teleop(vx, wz) { return this.request('POST', '/api/teleop', { json: { vx, wz } }); }

  estop() { return this.request('POST', '/api/estop'); }
  releaseEstop() { return this.request('DELETE', '/api/estop'); }

  /** @returns {Promise<PidSettings>} */
  getPid() { return this.request('GET', '/api/pid'); }
  /**
   * @param {PidSettings} settings
   * @returns {Promise<PidSettings>}
   */
  putPid(settings) { return this.request('PUT', '/api/pid', { json: settings }); }

  /** @param {SlamMode} mode */
  setSlamMode(mode) { return this.request('PUT', '/api/slam/mode', { json: { mode } }); }
  resetSlam() { return this.request('POST', '/api/slam/reset'); }

  /** @param {Pose} pose */
  setPose(pose) { return this.request('POST', '/api/localization', { json: pose }); }
  globalLocalization() { return this.request('POST', '/api/localization', { json: { global: true } }); }

  /** @returns {Promise<ArrayBuffer>} the obstacle distance field, for protocol.js's decodeDistanceField */
  obstacleDistance() { return this.bytes('/api/map/distance'); }

  /**
   * The server's measures of a recorded step (422 when there is no step to measure).
   * @param {{t: number[], cmd: number[], measured: number[]}} recording
   * @param {number} targetMps
   * @returns {Promise<import('./types.js').StepMetrics>}
   */
  stepResponse(recording, targetMps) {
    const { t, cmd, measured } = recording;
    return this.request('POST', '/api/step-response', { json: { target_mps: targetMps, t, cmd, measured } });
  }

  /**
   * @param {string} mapText a `.map` file
   * @returns {Promise<{ok: boolean, width: number, height: number, slam_mode: string}>}
   */
  putMap(mapText) { return this.request('PUT', '/api/map', { text: mapText }); }

  /** @returns {Promise<import('./types.js').CameraInfo>} 404 `no_frame` without a camera */
  camera() { return this.request('GET', '/api/camera'); }
  /** @returns {Promise<unknown>} the landmarks, as protocol.js's decodeLandmarks takes them */
  landmarks() { return this.request('GET', '/api/landmarks'); }

  startExploration() { return this.request('POST', '/api/exploration/start'); }
  stopExploration() { return this.request('POST', '/api/exploration/stop'); }
}
