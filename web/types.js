// @ts-check
/**
 * The JSON shapes of docs/api.md, as JSDoc types for the type checker. No code.
 * @module
 */

/** @typedef {import('./protocol.js').Pose} Pose */

/**
 * @typedef {object} LinkStatus
 * @property {'sim' | 'serial' | 'replay'} kind
 * @property {boolean} connected the Pico (or the simulator)
 * @property {boolean} lidar_connected
 * @property {number} telemetry_hz
 * @property {number} scan_hz
 * @property {number} dropped_frames bad Pico frames and lidar nodes
 * @property {number} garbage_bytes
 * @property {number} frames
 * @property {'botlab' | 'stock' | null} firmware
 * @property {string | null} lidar what the lidar said about itself
 * @property {string | null} last_error
 */

/**
 * @typedef {object} SlamStatus
 * @property {SlamMode} mode
 * @property {number} n_eff
 * @property {number} particles
 * @property {number} scans
 * @property {number} scans_dropped
 * @property {number} update_ms
 * @property {boolean} global
 */

/** @typedef {'full' | 'mapping-only' | 'localization-only' | 'action-only'} SlamMode */

/**
 * Tagged by `state`; every state but idle carries `goal`.
 * @typedef {object} Navigation
 * @property {'idle' | 'following' | 'reached' | 'failed' | 'blocked' | 'cancelled'} state
 * @property {Pose} [goal]
 * @property {number} [remaining_m] following
 * @property {number} [error_m] reached
 * @property {string} [code] failed, blocked
 * @property {string} [reason] failed, blocked
 * @property {'user' | 'teleop' | 'estop'} [by] cancelled
 */

/**
 * `{available: false}` on a server without exploration; the rest when it has it.
 * @typedef {object} ExplorationStatus
 * @property {boolean} available
 * @property {boolean} [active] an exploration is running
 * @property {string | null} [state] INITIALIZING, EXPLORING_MAP, RETURNING_HOME, COMPLETED_EXPLORATION, FAILED_EXPLORATION; null before the first start
 * @property {number | null} [status_code] in progress 0, complete 1, failed 2
 * @property {string | null} [reason] why the last transition happened
 * @property {Array<{time_s: number, from: string, to: string, reason: string}>} [transitions]
 * @property {number} [frontiers] reachable frontiers at the last detection
 * @property {Pose[]} [blacklist] frontier goals given up on
 * @property {Pose | null} [home]
 * @property {number} [elapsed_s] robot time since the start
 * @property {number} [mapped_m2] area the server's map knows as free
 * @property {number | null} [coverage] share of the world's reachable free space the map knows (simulator only)
 * @property {{mean: number, max: number} | null} [frontier_ms] frontier detection time per update
 */

/**
 * A frontier for the overlay.
 * @typedef {{x: number, y: number, size_m: number, path_distance_m: number}} Frontier
 */

/**
 * @typedef {object} Status
 * @property {number} time_s
 * @property {LinkStatus} link
 * @property {SlamStatus} slam
 * @property {Pose} pose
 * @property {Pose | null} truth
 * @property {Navigation} navigation
 * @property {ExplorationStatus} exploration
 * @property {boolean} estop
 * @property {string | null} paused why the autonomy waits (a device of the link is down)
 * @property {boolean} teleop
 * @property {number} control_hz
 * @property {number | null} contacts
 */

/**
 * One sample of the firmware's wheel-speed loop.
 * @typedef {object} TelemetrySample
 * @property {number} seq
 * @property {number} t robot time, s
 * @property {[number, number]} cmd body velocity command [vx m/s, wz rad/s]
 * @property {[number, number]} measured body velocity [vx m/s, wz rad/s]
 * @property {[number, number]} wheel_target rad/s [left, right]
 * @property {[number, number]} wheel_measured rad/s [left, right]
 * @property {[number, number]} pwm duty
 */

/** The settings of GET /api/pid: nested objects of numbers, strings and booleans. @typedef {{[key: string]: any}} PidSettings */

/**
 * A tag the camera saw.
 * @typedef {object} SeenTag
 * @property {number} id
 * @property {number} hamming bits corrected
 * @property {number} decision_margin
 * @property {[number, number]} center_px
 * @property {Array<[number, number]>} corners_px four corners, px (image y down)
 * @property {object | null} pose its pose in the camera frame, when it could be solved
 * @property {[number, number] | null} crate_centre the crate it puts in the map (it was close and sure enough to be a sighting)
 */

/**
 * A cone the camera saw.
 * @typedef {object} SeenCone
 * @property {string} colour blue, yellow, red or green
 * @property {[number, number, number, number]} bbox_px x0, y0, x1, y1
 * @property {[number, number]} base_px
 * @property {number} area_px
 * @property {number} confidence 0…1
 * @property {number | null} on_tag the crate it stands on, by one of its tags
 * @property {[number, number] | null} position where it stands in the map (a cone on the floor)
 */

/**
 * The `camera` stream's object and `GET /api/camera`: what perception found on a frame.
 * @typedef {object} CameraInfo
 * @property {number} seq up by one per frame processed
 * @property {number} time_us robot time the frame was taken
 * @property {string} camera `sim` or the device
 * @property {number} width px
 * @property {number} height px
 * @property {number} process_ms detection and placement time
 * @property {SeenTag[]} tags
 * @property {SeenCone[]} cones
 * @property {number} sightings given to the landmark map
 */

/**
 * `POST /api/step-response`'s answer: the server's measures of a recorded step.
 * @typedef {object} StepMetrics
 * @property {number} onset_s robot time of the commanded step
 * @property {number} final_mps mean measured speed over the step's last quarter
 * @property {number} rise_time_s 10 % → 90 % of the final value
 * @property {number} delay_s onset → 10 %
 * @property {number} overshoot_pct above the final value, % of it (0 when there is none)
 * @property {number} peak_mps
 * @property {number | null} settling_time_s onset → the last time outside ±5 % of the final value; null if it never settled
 * @property {number} steady_state_error_mps target − final
 */

/**
 * @typedef {{type: 'pose', pose: {pose: Pose, odometry: Pose, truth: Pose | null, time_us: number, published_us: number}}
 *   | {type: 'status', status: Status}
 *   | {type: 'path', path: Pose[]}
 *   | {type: 'telemetry', samples: TelemetrySample[]}
 *   | {type: 'pid', pid: PidSettings}
 *   | {type: 'frontiers', frontiers: Frontier[]}
 *   | {type: 'landmarks', landmarks: unknown}
 *   | {type: 'camera', camera: CameraInfo}
 *   | {type: 'error', error: {code: string, message: string}}} TextMessage
 */

export {};
