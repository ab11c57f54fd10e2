// @ts-check
/**
 * The Tune tab: live plots of commanded against measured wheel speeds and body velocities, the
 * step response (driven from the page, measured by the server), and the controller settings.
 * @module
 */

import { byId, fmt, setFacts, setText } from './dom.js';
import { StripChart, drawChart } from './plots.js';
import { ApiError } from './api.js';
import { STEP_SPEED_MPS, recordStep, stepBlocker } from './stepresponse.js';
import { MOTION_STOP } from './teleop.js';
import { PidForm } from './pidform.js';

/** @typedef {import('./main.js').App} App */

const CMD = '#1f5fd6', MEAS = '#e0603c', CMD2 = '#14a05a', MEAS2 = '#a040c0';

/**
 * @param {App} app
 * @returns {{render: (nowMs: number) => void}}
 */
export function setupTuning(app) {
  const { api, state } = app;
  const windowSelect = /** @type {HTMLSelectElement} */ (byId('plot-window'));
  const pause = /** @type {HTMLInputElement} */ (byId('plot-pause'));
  const info = byId('telemetry-info');
  const tab = byId('tab-tune');

  const charts = [
    new StripChart(/** @type {HTMLCanvasElement} */ (byId('plot-wheels')), {
      unit: 'wheels, rad/s', minSpan: 1,
      series: [
        { label: 'L target', colour: CMD, column: 'targetLeft', dashed: true },
        { label: 'L', colour: MEAS, column: 'measLeft' },
        { label: 'R target', colour: CMD2, column: 'targetRight', dashed: true },
        { label: 'R', colour: MEAS2, column: 'measRight' },
      ],
    }),
    new StripChart(/** @type {HTMLCanvasElement} */ (byId('plot-vx')), {
      unit: 'vx, m/s', minSpan: 0.1,
      series: [
        { label: 'commanded', colour: CMD, column: 'cmdVx', dashed: true },
        { label: 'measured', colour: MEAS, column: 'measVx' },
      ],
    }),
    new StripChart(/** @type {HTMLCanvasElement} */ (byId('plot-wz')), {
      unit: 'wz, rad/s', minSpan: 0.5,
      series: [
        { label: 'commanded', colour: CMD, column: 'cmdWz', dashed: true },
        { label: 'measured', colour: MEAS, column: 'measWz' },
      ],
    }),
  ];
  let drawnReceived = -1;
  let drawnWindow = '';
  let lastInfoMs = 0;

  /** @param {number} nowMs */
  function render(nowMs) {
    const t = state.telemetry;
    if (nowMs - lastInfoMs > 250) {
      lastInfoMs = nowMs;
      info.dataset.received = String(t.received);
      info.dataset.latestT = String(t.latestTime() ?? '');
      setText(info, `${t.received} samples, ${fmt(state.telemetryRate.rate(nowMs), 0)}/s${t.missed ? `, ${t.missed} missed` : ''}`);
    }
    if (tab.hidden || pause.checked) return;
    if (t.received === drawnReceived && windowSelect.value === drawnWindow) return;
    drawnReceived = t.received;
    drawnWindow = windowSelect.value;
    for (const c of charts) c.render(t, Number(windowSelect.value));
  }

  // The step response.
  const runButton = /** @type {HTMLButtonElement} */ (byId('step-run'));
  const stepStatus = byId('step-status');
  const stepCanvas = /** @type {HTMLCanvasElement} */ (byId('plot-step'));
  const stepResult = byId('step-result');
  let stepRunning = false;
  state.on('status', (s) => {
    const simOnly = s.link.kind !== 'sim';
    runButton.disabled = stepRunning || simOnly;
    runButton.title = simOnly ? 'The step response runs on the simulated robot only' : '';
  });
  runButton.addEventListener('click', async () => {
    const blocker = stepBlocker({
      linkKind: state.status?.link.kind ?? null,
      estop: state.status?.estop ?? false,
      map: state.map,
      pose: state.pose,
      decelMps2: Number(state.pid?.firmware?.decel_mps2 ?? 1),
    });
    if (blocker) {
      setText(stepStatus, `Cannot run: ${blocker}`);
      stepStatus.classList.add('error');
      return;
    }
    stepStatus.classList.remove('error');
    stepRunning = true;
    runButton.disabled = true;
    setText(stepStatus, 'Driving the step…');
    // Space, Stop and the e-stop end the step too.
    const stop = new AbortController();
    const onStop = () => stop.abort();
    addEventListener(MOTION_STOP, onStop);
    try {
      const rec = await recordStep(api, state.telemetry, { signal: stop.signal });
      /** @type {import('./types.js').StepMetrics | null} */
      let metrics = null;
      let reason = '';
      try {
        metrics = await api.stepResponse(rec, STEP_SPEED_MPS);
      } catch (e) {
        // 422: a recording with nothing to measure; anything else fails the step.
        if (!(e instanceof ApiError && e.status === 422)) throw e;
        reason = e.message;
      }
      stepCanvas.hidden = false;
      const t0 = rec.t[0] ?? 0;
      const xs = rec.t.map((t) => t - t0);
      drawChart(stepCanvas, {
        x0: 0, x1: xs.at(-1) ?? 1, unit: 'vx, m/s', minSpan: 0.35,
        xLabel: (x) => `${x.toFixed(1)} s`,
        lines: [
          { label: 'commanded', colour: CMD, dashed: true, xs, ys: rec.cmd, from: 0, to: xs.length },
          { label: 'measured', colour: MEAS, xs, ys: rec.measured, from: 0, to: xs.length },
        ],
        markers: metrics ? [{ x: metrics.onset_s - t0, label: 'step' }] : [],
      });
      if (metrics) {
        const m = metrics;
        setFacts(stepResult, [
          ['rise time (10–90 %)', `${fmt(m.rise_time_s * 1000, 0)} ms`],
          ['overshoot', `${fmt(m.overshoot_pct, 1)} %`],
          ['settling (±5 %)', m.settling_time_s === null ? 'did not settle' : `${fmt(m.settling_time_s * 1000, 0)} ms`],
          ['delay to 10 %', `${fmt(m.delay_s * 1000, 0)} ms`],
          ['final speed', `${fmt(m.final_mps, 3)} m/s (error ${fmt(m.steady_state_error_mps * 1000, 0)} mm/s)`],
          ['peak', `${fmt(m.peak_mps, 3)} m/s`],
        ]);
        stepResult.dataset.riseTimeS = String(m.rise_time_s);
        stepResult.dataset.overshootPct = String(m.overshoot_pct);
        setText(stepStatus, `Done: ${rec.t.length} samples, measured by the server`);
      } else {
        setFacts(stepResult, []);
        setText(stepStatus, `Recorded, but: ${reason}`);
      }
    } catch (e) {
      setText(stepStatus, `Step failed: ${e instanceof Error ? e.message : e}`);
      stepStatus.classList.add('error');
    } finally {
      removeEventListener(MOTION_STOP, onStop);
      stepRunning = false;
      runButton.disabled = false;
    }
  });

  // The settings.
  const pidForm = new PidForm(/** @type {HTMLFormElement} */ (byId('pid-form')), byId('pid-status'), api);
  const live = /** @type {HTMLInputElement} */ (byId('pid-live'));
  live.addEventListener('change', () => { pidForm.live = live.checked; });
  byId('pid-apply').addEventListener('click', () => pidForm.apply());
  byId('pid-revert').addEventListener('click', () => { pidForm.reload().catch((e) => app.toast(String(e.message ?? e), 'bad')); });
  state.on('pid', (settings) => pidForm.show(settings));

  return { render };
}
