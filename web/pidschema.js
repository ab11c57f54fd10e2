// @ts-check
/**
 * The settings of GET/PUT /api/pid as form fields: their bounds (docs/api.md, "Checks"), choices,
 * labels with units, and validation, so a value out of bounds is caught before it is sent. Pure.
 * @module
 */

/** @typedef {import('./types.js').PidSettings} PidSettings */

/**
 * @typedef {object} Bound
 * @property {number} [min] inclusive
 * @property {number} [above] exclusive minimum
 * @property {number} [max] inclusive
 * @property {boolean} [integer]
 */

/** @type {ReadonlyArray<[RegExp, Bound]>} */
const BOUNDS = [
  [/^firmware\.(angular|wheel)\.k[pid]$/, { min: 0, max: 10 }],
  [/^firmware\.(accel|decel)_mps2$/, { above: 0, max: 100 }],
  [/^firmware\.cmd_timeout_ms$/, { min: 10, max: 10000, integer: true }],
  [/\.limits\.max_speed_mps$/, { above: 0, max: 1.5 }],
  [/\.limits\.max_turn_rate_radps$/, { above: 0, max: 10 }],
  [/\.limits\.max_accel_mps2$/, { above: 0, max: 20 }],
  [/\.limits\.max_angular_accel_radps2$/, { above: 0, max: 100 }],
  [/\.limits\.stop_decel_mps2$/, { above: 0, max: 20 }],
  [/\.limits\.turn_decel_radps2$/, { above: 0, max: 100 }],
  [/^motion\.pure_pursuit\.lookahead_m$/, { above: 0, max: 5 }],
];
/** Every other number: finite and not negative. */
const DEFAULT_BOUND = /** @type {Bound} */ ({ min: 0 });

/** @type {Readonly<Record<string, readonly string[]>>} */
export const CHOICES = {
  'firmware.mode': ['feed-forward', 'pid', 'feed-forward-pid'],
  'motion.kind': ['pure-pursuit', 'pid'],
};

/** Which block of `motion` each `motion.kind` uses. */
export const MOTION_BLOCK = /** @type {const} */ ({ 'pure-pursuit': 'pure_pursuit', pid: 'pid' });

/** Unit suffixes of the field names, longest first. */
const UNITS = /** @type {ReadonlyArray<[string, string]>} */ ([
  ['_radps2', 'rad/s²'], ['_mps2', 'm/s²'], ['_radps', 'rad/s'], ['_mps', 'm/s'],
  ['_per_s', '1/s'], ['_rad', 'rad'], ['_ms', 'ms'], ['_us', 'µs'], ['_m', 'm'], ['_s', 's'],
]);

/**
 * @param {string} path e.g. `firmware.wheel.kp`
 * @returns {Bound}
 */
export function boundFor(path) {
  for (const [re, bound] of BOUNDS) if (re.test(path)) return bound;
  return DEFAULT_BOUND;
}

/**
 * A field's label and unit from its name: `max_speed_mps` → `max speed`, `m/s`.
 * @param {string} key
 * @returns {{label: string, unit: string}}
 */
export function labelFor(key) {
  for (const [suffix, unit] of UNITS) {
    if (key.endsWith(suffix)) return { label: key.slice(0, -suffix.length).replaceAll('_', ' '), unit };
  }
  return { label: key.replaceAll('_', ' '), unit: '' };
}

/**
 * @param {Bound} b
 * @returns {string} e.g. `0 … 10`, `> 0 … 100`
 */
export function describeBound(b) {
  const lo = b.above !== undefined ? `> ${b.above}` : b.min !== undefined ? `${b.min}` : '';
  const hi = b.max !== undefined ? `${b.max}` : '';
  return lo && hi ? `${lo} … ${hi}` : lo ? (b.above !== undefined ? lo : `≥ ${lo}`) : hi ? `≤ ${hi}` : 'any';
}

/**
 * Why a number is not acceptable at `path`, or null.
 * @param {string} path
 * @param {number} value
 */
export function checkNumber(path, value) {
  if (!Number.isFinite(value)) return 'must be a finite number';
  const b = boundFor(path);
  if (b.integer && !Number.isInteger(value)) return 'must be a whole number';
  if ((b.min !== undefined && value < b.min) || (b.above !== undefined && value <= b.above) ||
      (b.max !== undefined && value > b.max)) {
    return `must be ${describeBound(b)}`;
  }
  return null;
}

/** Keys shown first, in this order; the rest follow alphabetically. */
const FIRST_KEYS = ['mode', 'kind', 'kp', 'ki', 'kd'];

/**
 * The entries of a settings object in the order the form shows them, whatever order the JSON
 * had (the WebSocket sorts keys, the REST answer does not): scalars before groups, then
 * `FIRST_KEYS`, then by name.
 * @param {Record<string, unknown>} obj
 * @returns {Array<[string, unknown]>}
 */
export function orderedEntries(obj) {
  const rank = (/** @type {string} */ k) => { const i = FIRST_KEYS.indexOf(k); return i < 0 ? FIRST_KEYS.length : i; };
  const isGroup = (/** @type {unknown} */ v) => v !== null && typeof v === 'object';
  return Object.entries(obj).sort(([ka, va], [kb, vb]) =>
    Number(isGroup(va)) - Number(isGroup(vb)) || rank(ka) - rank(kb) || ka.localeCompare(kb));
}

/**
 * Every scalar of the settings, depth first in the form's order, with its dotted path.
 * @param {PidSettings} settings
 * @param {string} [prefix]
 * @returns {Array<{path: string, key: string, value: number | string | boolean}>}
 */
export function leaves(settings, prefix = '') {
  /** @type {Array<{path: string, key: string, value: number | string | boolean}>} */
  const out = [];
  for (const [key, value] of orderedEntries(settings)) {
    const path = prefix ? `${prefix}.${key}` : key;
    if (value !== null && typeof value === 'object') out.push(...leaves(/** @type {PidSettings} */ (value), path));
    else out.push({ path, key, value: /** @type {number | string | boolean} */ (value) });
  }
  return out;
}

/**
 * A copy of `settings` with `path` set to `value`.
 * @param {PidSettings} settings
 * @param {string} path
 * @param {unknown} value
 * @returns {PidSettings}
 */
export function withValue(settings, path, value) {
  const copy = structuredClone(settings);
  const keys = path.split('.');
  let at = copy;
  for (const k of keys.slice(0, -1)) at = at[k];
  at[/** @type {string} */ (keys.at(-1))] = value;
  return copy;
}

/**
 * @param {PidSettings} settings
 * @param {string} path
 * @returns {unknown}
 */
export function valueAt(settings, path) {
  /** @type {any} */
  let at = settings;
  for (const k of path.split('.')) at = at?.[k];
  return at;
}

/**
 * Every problem in the settings, as the server would refuse them.
 * @param {PidSettings} settings
 * @returns {Array<{path: string, message: string}>}
 */
export function validate(settings) {
  /** @type {Array<{path: string, message: string}>} */
  const problems = [];
  for (const { path, value } of leaves(settings)) {
    if (typeof value === 'number') {
      const message = checkNumber(path, value);
      if (message) problems.push({ path, message });
    } else if (typeof value === 'string' && CHOICES[path] && !CHOICES[path].includes(value)) {
      problems.push({ path, message: `must be one of ${CHOICES[path].join(', ')}` });
    }
  }
  return problems;
}

/**
 * A number as the form shows it: the firmware echoes f32 values (0.15 comes back as
 * 0.15000000596046448), so six significant digits.
 * @param {number} value
 */
export function displayNumber(value) {
  return Number.isInteger(value) ? String(value) : String(Number(value.toPrecision(6)));
}
