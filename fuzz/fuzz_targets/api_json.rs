//! The REST API's JSON bodies (the first byte picks the body); for `PUT /api/pid` the checks
//! the runtime makes before applying them: gains that pass drive a follower whose commands stay
//! finite and inside the limits that passed; for `POST /api/step-response` the analysis, whose
//! measures of a step it accepts are finite.
#![no_main]

use botlab_server::api::rest::{GoalBody, LocalizationBody, SlamModeBody, StepBody, TeleopBody};
use botlab_server::runtime::PidSettings;
use libfuzzer_sys::fuzz_target;
use robot_core::control::{ControllerKind, MotionController};
use robot_core::geometry::Pose2;

fuzz_target!(|data: &[u8]| {
    let Some((&kind, body)) = data.split_first() else {
        return;
    };
    match kind % 6 {
        0 => drop(serde_json::from_slice::<GoalBody>(body)),
        1 => drop(serde_json::from_slice::<TeleopBody>(body)),
        2 => drop(serde_json::from_slice::<LocalizationBody>(body)),
        3 => drop(serde_json::from_slice::<SlamModeBody>(body)),
        4 => step(body),
        _ => pid(body),
    }
});

fn step(body: &[u8]) {
    let Ok(step) = serde_json::from_slice::<StepBody>(body) else {
        return;
    };
    if let Ok(m) = step.measure() {
        let measures = [
            m.onset_s,
            m.final_mps,
            m.rise_time_s,
            m.delay_s,
            m.overshoot_pct,
            m.peak_mps,
            m.steady_state_error_mps,
            m.settling_time_s.unwrap_or(0.0),
        ];
        assert!(measures.iter().all(|v| v.is_finite()), "{measures:?}");
    }
}

fn pid(body: &[u8]) {
    let Ok(settings) = serde_json::from_slice::<PidSettings>(body) else {
        return;
    };
    if settings.validate().is_err() {
        return;
    }
    let motion = &settings.motion;
    let limits = match motion.kind {
        ControllerKind::PurePursuit => &motion.pure_pursuit.limits,
        ControllerKind::Pid => &motion.pid.limits,
    };
    let mut follower = MotionController::new(motion);
    let path = [
        Pose2::new(0.0, 0.0, 0.0),
        Pose2::new(0.5, 0.0, 0.0),
        Pose2::new(0.5, 0.5, std::f64::consts::FRAC_PI_2),
    ];
    follower.set_path(&path).expect("a finite path");
    let (mut pose, dt) = (Pose2::new(0.0, 0.0, 0.3), 0.02);
    for _ in 0..300 {
        let (cmd, _) = follower.update(pose, dt);
        assert!(
            cmd.vx_mps.is_finite() && cmd.wz_radps.is_finite(),
            "{cmd:?}"
        );
        assert!(
            cmd.vx_mps >= 0.0 && cmd.vx_mps <= limits.max_speed_mps + 1e-9,
            "{cmd:?}"
        );
        assert!(
            cmd.wz_radps.abs() <= limits.max_turn_rate_radps + 1e-9,
            "{cmd:?}"
        );
        let theta = pose.theta + cmd.wz_radps * dt;
        pose = Pose2::new(
            pose.x + cmd.vx_mps * dt * theta.cos(),
            pose.y + cmd.vx_mps * dt * theta.sin(),
            theta,
        );
    }
}
