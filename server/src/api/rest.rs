//! The REST endpoints. Every body is checked before anything changes: malformed JSON, unknown
//! fields and non-finite numbers are 400s.

use super::{codec, ApiError, ApiJson, AppState};
use crate::runtime::navigation::Goal;
use crate::runtime::perception::{CameraUpdate, LandmarksUpdate};
use crate::runtime::state::{PoseDto, Status};
use crate::runtime::{PidSettings, Request};
use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use robot_core::control::{analyze_step, StepAnalysisConfig, StepMetrics};
use robot_core::geometry::{Point2, Pose2};
use robot_core::grid::{is_free, is_occupied, OccupancyGrid};
use robot_core::slam::SlamMode;
use serde::Deserialize;
use serde_json::{json, Value};
use std::sync::Arc;

type Shared = State<Arc<AppState>>;

fn finite(values: &[(&str, f64)]) -> Result<(), ApiError> {
    match values.iter().find(|(_, v)| !v.is_finite()) {
        Some((name, _)) => Err(ApiError::bad_request(
            "not_finite",
            format!("{name} must be a finite number"),
        )),
        None => Ok(()),
    }
}

fn ok() -> Json<Value> {
    Json(json!({"ok": true}))
}

/// `GET /api/status`.
pub async fn status(State(s): Shared) -> Json<Status> {
    Json(s.runtime.streams.status.borrow().clone())
}

/// `POST /api/goal`'s body (public for the fuzz targets, as are the other bodies).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalBody {
    x: f64,
    y: f64,
    theta: Option<f64>,
}

/// `POST /api/goal`: plans and starts following; answers with the path.
pub async fn set_goal(
    State(s): Shared,
    ApiJson(b): ApiJson<GoalBody>,
) -> Result<Json<Value>, ApiError> {
    finite(&[("x", b.x), ("y", b.y), ("theta", b.theta.unwrap_or(0.0))])?;
    let goal = Goal {
        position: Point2::new(b.x, b.y),
        theta: b.theta,
    };
    let path: Vec<PoseDto> = s.runtime.request(|r| Request::Goal(goal, r)).await?;
    Ok(Json(json!({"path": path})))
}

/// `DELETE /api/goal`.
pub async fn cancel_goal(State(s): Shared) -> Result<Json<Value>, ApiError> {
    s.runtime.request(Request::CancelGoal).await?;
    Ok(ok())
}

/// `POST /api/exploration/start`: frontier exploration from here, then home.
pub async fn exploration_start(State(s): Shared) -> Result<Json<Value>, ApiError> {
    s.runtime.request(Request::ExplorationStart).await?;
    Ok(ok())
}

/// `POST /api/exploration/stop`.
pub async fn exploration_stop(State(s): Shared) -> Result<Json<Value>, ApiError> {
    s.runtime.request(Request::ExplorationStop).await?;
    Ok(ok())
}

/// `POST /api/teleop`'s body.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeleopBody {
    vx: f64,
    wz: f64,
}

/// `POST /api/teleop`: drive for the next 0.5 s.
pub async fn teleop(
    State(s): Shared,
    ApiJson(b): ApiJson<TeleopBody>,
) -> Result<Json<Value>, ApiError> {
    finite(&[("vx", b.vx), ("wz", b.wz)])?;
    s.runtime
        .request(|r| Request::Teleop(b.vx, b.wz, r))
        .await?;
    Ok(ok())
}

/// `POST /api/estop`: zero duty at once; answers with the robot time the stop was sent.
pub async fn estop(State(s): Shared) -> Result<Json<Value>, ApiError> {
    let time_us = s.runtime.request(|r| Request::EStop(true, r)).await?;
    Ok(Json(json!({"ok": true, "time_us": time_us})))
}

/// `DELETE /api/estop`.
pub async fn release_estop(State(s): Shared) -> Result<Json<Value>, ApiError> {
    s.runtime.request(|r| Request::EStop(false, r)).await?;
    Ok(ok())
}

/// `GET /api/pid`.
pub async fn get_pid(State(s): Shared) -> Json<PidSettings> {
    Json(s.runtime.pid.borrow().clone())
}

/// `PUT /api/pid`: checked, sent to the firmware, saved to the configuration file.
pub async fn put_pid(
    State(s): Shared,
    ApiJson(b): ApiJson<PidSettings>,
) -> Result<Json<PidSettings>, ApiError> {
    let applied = s
        .runtime
        .request(|r| Request::SetPid(Box::new(b), r))
        .await?;
    // Saved on a blocking thread: the save waits for the disk.
    let state = Arc::clone(&s);
    tokio::task::spawn_blocking(move || save_gains_in_force(&state))
        .await
        .map_err(|e| save_failed(e.to_string()))??;
    Ok(Json(applied))
}

fn save_failed(message: String) -> ApiError {
    ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "save_failed", message)
}

/// Copies the gains in force into the configuration and saves it, if it has a file. The
/// gains in force, not one request's: concurrent requests resume in any order, and the file
/// must end with what the robot runs. Under the lock, so that saves land in the order of the
/// changes.
fn save_gains_in_force(s: &AppState) -> Result<(), ApiError> {
    let mut config = s.config.lock().map_err(|_| {
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "config_lock",
            "the configuration is unavailable",
        )
    })?;
    let in_force = s.runtime.pid.borrow().clone();
    let f = &in_force.firmware;
    let c = &mut config.firmware.controller;
    (c.mode, c.angular, c.wheel, c.accel_mps2, c.decel_mps2) =
        (f.mode, f.angular, f.wheel, f.accel_mps2, f.decel_mps2);
    config.firmware.watchdog.cmd_timeout_us = u64::from(f.cmd_timeout_ms) * 1000;
    config.runtime.navigation.motion = in_force.motion;
    match &s.config_path {
        Some(path) => {
            config
                .save(path)
                .map_err(|e| save_failed(format!("{e:#}")))?;
            tracing::info!("gains saved to {}", path.display());
            Ok(())
        }
        None => Ok(()),
    }
}

fn current_map(s: &AppState) -> OccupancyGrid {
    s.runtime.streams.map.borrow().grid.clone()
}

fn file(content_type: &'static str, name: &str, body: Vec<u8>) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type.to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{name}\""),
            ),
        ],
        body,
    )
        .into_response()
}

/// `GET /api/landmarks`: every landmark and the course's printout of the confirmed crates.
pub async fn landmarks(State(s): Shared) -> Json<LandmarksUpdate> {
    Json(LandmarksUpdate::clone(&s.perception.landmarks.borrow()))
}

/// The newest camera frame, or 404 `no_frame` (no camera, or none processed yet).
fn latest_frame(s: &AppState) -> Result<Arc<CameraUpdate>, ApiError> {
    s.perception.camera.borrow().clone().ok_or_else(|| {
        let why = s.perception.failure.borrow().clone();
        ApiError::new(
            StatusCode::NOT_FOUND,
            "no_frame",
            why.unwrap_or_else(|| "no camera frame yet".into()),
        )
    })
}

/// `GET /api/camera`: what perception found on the newest frame.
pub async fn camera(State(s): Shared) -> Result<Json<CameraUpdate>, ApiError> {
    latest_frame(&s).map(|frame| Json(CameraUpdate::clone(&frame)))
}

/// `GET /api/camera/frame.jpg`: the newest frame itself.
pub async fn camera_frame(State(s): Shared) -> Result<Response, ApiError> {
    let frame = latest_frame(&s)?;
    Ok((
        [
            (header::CONTENT_TYPE, "image/jpeg"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        frame.jpeg.to_vec(),
    )
        .into_response())
}

/// `GET /api/map.png`.
pub async fn map_png(State(s): Shared) -> Result<Response, ApiError> {
    let png = current_map(&s).to_png().map_err(|e| {
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "png_failed",
            e.to_string(),
        )
    })?;
    Ok(file("image/png", "map.png", png))
}

/// `GET /api/map/distance`: every cell's distance to the nearest obstacle, for the dashboard's
/// heat map; computed here with robot-core's transform, so the page has no second one.
pub async fn map_distance(State(s): Shared) -> Result<Response, ApiError> {
    let map = Arc::clone(&s.runtime.streams.map.borrow());
    // A large map's transform takes milliseconds: off the request threads.
    let field = tokio::task::spawn_blocking(move || {
        codec::distance_field(map.epoch, map.version, &map.grid)
    })
    .await
    .map_err(|e| {
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "distance_failed",
            e.to_string(),
        )
    })?;
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        field,
    )
        .into_response())
}

/// `GET /api/map.map`: the course's text format.
pub async fn map_text(State(s): Shared) -> Response {
    file(
        "text/plain; charset=utf-8",
        "map.map",
        current_map(&s).to_map_string().into_bytes(),
    )
}

/// `GET /api/map.pgm`: ROS map_server's image.
pub async fn map_pgm(State(s): Shared) -> Response {
    file("image/x-portable-graymap", "map.pgm", pgm(&current_map(&s)))
}

/// ROS map_server's binary PGM of `grid`: occupied 0, free 254, unknown 205, north up.
fn pgm(grid: &OccupancyGrid) -> Vec<u8> {
    let mut out = format!(
        "P5\n# botlab map, {} m/cell\n{} {}\n255\n",
        grid.resolution_m(),
        grid.width(),
        grid.height()
    )
    .into_bytes();
    for row in grid.cells().chunks(grid.width()).rev() {
        out.extend(row.iter().map(|&v| {
            if is_occupied(v) {
                0
            } else if is_free(v) {
                254
            } else {
                205
            }
        }));
    }
    out
}

/// `GET /api/map.yaml`: ROS map_server's metadata for `map.pgm`.
pub async fn map_yaml(State(s): Shared) -> Response {
    let yaml = yaml(&current_map(&s));
    file("application/x-yaml", "map.yaml", yaml.into_bytes())
}

/// map_server's metadata of `grid`'s PGM: its resolution and the lower-left corner.
fn yaml(grid: &OccupancyGrid) -> String {
    let o = grid.origin();
    format!(
        "image: map.pgm\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        grid.resolution_m(),
        o.x,
        o.y
    )
}

/// `PUT /api/map`: a `.map` file as the body; SLAM switches to localization on it.
pub async fn put_map(
    State(s): Shared,
    body: Result<String, axum::extract::rejection::StringRejection>,
) -> Result<Json<Value>, ApiError> {
    let body = body?;
    let grid = OccupancyGrid::from_map_str(&body)
        .map_err(|e| ApiError::bad_request("invalid_map", e.to_string()))?;
    let (w, h) = (grid.width(), grid.height());
    s.runtime
        .request(|r| Request::LoadMap(Box::new(grid), r))
        .await?;
    Ok(Json(
        json!({"ok": true, "width": w, "height": h, "slam_mode": "localization-only"}),
    ))
}

/// `POST /api/localization`'s body.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalizationBody {
    x: Option<f64>,
    y: Option<f64>,
    theta: Option<f64>,
    #[serde(default)]
    global: bool,
}

/// `POST /api/localization`: `{"x","y","theta"}` sets the pose, `{"global":true}` starts global
/// localization.
pub async fn localization(
    State(s): Shared,
    ApiJson(b): ApiJson<LocalizationBody>,
) -> Result<Json<Value>, ApiError> {
    let pose = match (b.global, b.x, b.y, b.theta) {
        (true, None, None, None) => None,
        (false, Some(x), Some(y), theta) => {
            let theta = theta.unwrap_or(0.0);
            finite(&[("x", x), ("y", y), ("theta", theta)])?;
            Some(Pose2::new(x, y, theta))
        }
        _ => {
            return Err(ApiError::bad_request(
                "invalid_body",
                "give either x, y (and theta), or global: true",
            ))
        }
    };
    s.runtime.request(|r| Request::Localize(pose, r)).await?;
    Ok(ok())
}

/// `PUT /api/slam/mode`'s body.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlamModeBody {
    mode: SlamMode,
}

/// `PUT /api/slam/mode`.
pub async fn slam_mode(
    State(s): Shared,
    ApiJson(b): ApiJson<SlamModeBody>,
) -> Result<Json<Value>, ApiError> {
    s.runtime.request(|r| Request::SlamMode(b.mode, r)).await?;
    Ok(Json(json!({"ok": true, "mode": b.mode.name()})))
}

/// `POST /api/slam/reset`: an empty map, the pose kept.
pub async fn slam_reset(State(s): Shared) -> Result<Json<Value>, ApiError> {
    s.runtime.request(Request::SlamReset).await?;
    Ok(ok())
}

/// The most samples `POST /api/step-response` takes: 18 s of the firmware's 220 Hz, a few
/// times the dashboard's step.
pub const MAX_STEP_SAMPLES: usize = 4096;

/// `POST /api/step-response`'s body: a recorded step, in columns of equal length.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepBody {
    /// The step's height, m/s.
    target_mps: f64,
    /// Robot time, s.
    t: Vec<f64>,
    /// The commanded forward speed, m/s.
    cmd: Vec<f64>,
    /// The measured forward speed, m/s.
    measured: Vec<f64>,
}

/// `POST /api/step-response`: the measures of a recorded step, by robot-core's analysis (the
/// one `botlab step-response` uses), with its default settling band (±5 %).
pub async fn step_response(ApiJson(b): ApiJson<StepBody>) -> Result<Json<StepMetrics>, ApiError> {
    b.measure().map(Json)
}

impl StepBody {
    /// The step's measures, or why it cannot be measured.
    pub fn measure(&self) -> Result<StepMetrics, ApiError> {
        let b = self;
        if b.t.len() > MAX_STEP_SAMPLES {
            return Err(ApiError::bad_request(
                "too_many_samples",
                format!(
                    "{} samples; at most {MAX_STEP_SAMPLES} are measured",
                    b.t.len()
                ),
            ));
        }
        let config = StepAnalysisConfig::default();
        analyze_step(&b.t, &b.cmd, &b.measured, b.target_mps, &config).map_err(|e| {
            let status = if e.is_malformed() {
                StatusCode::BAD_REQUEST
            } else {
                StatusCode::UNPROCESSABLE_ENTITY
            };
            ApiError::new(status, e.code(), e.to_string())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_app::TestApp;
    use super::*;
    use robot_core::grid::Cell;
    use serde_json::json;

    #[test]
    fn non_finite_numbers_are_refused_by_name() {
        assert!(finite(&[("x", 1.0), ("y", -2.0)]).is_ok());
        let e = finite(&[("x", 1.0), ("theta", f64::NAN)]).expect_err("NaN");
        assert_eq!((e.status, e.code), (StatusCode::BAD_REQUEST, "not_finite"));
        assert!(e.message.starts_with("theta"), "{}", e.message);
        assert!(finite(&[("vx", f64::INFINITY)]).is_err());
    }

    #[tokio::test]
    async fn the_status_is_the_runtime_s() {
        let app = TestApp::start().await;
        let s = app.status().await;
        assert_eq!(s["estop"], false, "{s}");
        assert_eq!(s["teleop"], false, "{s}");
        assert_eq!(s["navigation"]["state"], "idle", "{s}");
        assert_eq!(s["slam"]["mode"], "full", "{s}");
        assert!(s["pose"]["x"].is_number(), "{s}");
    }

    #[tokio::test]
    async fn a_goal_before_slam_s_first_map_is_409_no_map() {
        let app = TestApp::start().await;
        let r = app.json("POST", "/api/goal", r#"{"x":1,"y":1}"#).await;
        assert_eq!(r.error(), (409, "no_map".into()));
        assert_eq!(app.status().await["navigation"]["state"], "idle");
    }

    #[tokio::test]
    async fn invalid_goal_bodies_are_refused_with_their_codes_and_set_no_goal() {
        let app = TestApp::start().await;
        let json = Some("application/json");
        for (what, body, content_type, status, code) in [
            (
                "malformed JSON",
                r#"{"x":1,"y":1"#,
                json,
                400,
                "malformed_json",
            ),
            (
                "an unknown field",
                r#"{"x":1,"y":1,"z":3}"#,
                json,
                400,
                "invalid_body",
            ),
            ("a string", r#"{"x":"1","y":1}"#, json, 400, "invalid_body"),
            (
                "beyond f64",
                r#"{"x":1e999,"y":1}"#,
                json,
                400,
                "malformed_json",
            ),
            ("a missing field", r#"{"x":1}"#, json, 400, "invalid_body"),
            ("not an object", "[1,1]", json, 400, "invalid_body"),
            (
                "text",
                r#"{"x":1,"y":1}"#,
                Some("text/plain"),
                415,
                "expected_json",
            ),
            (
                "no content type",
                r#"{"x":1,"y":1}"#,
                None,
                415,
                "expected_json",
            ),
        ] {
            let headers: Vec<(&str, &str)> = content_type
                .map(|c| ("content-type", c))
                .into_iter()
                .collect();
            let r = app
                .request("POST", "/api/goal", &headers, body.to_string())
                .await;
            assert_eq!(r.error(), (status, code.to_string()), "{what}");
        }
        let s = app.status().await;
        assert_eq!(s["navigation"]["state"], "idle", "{s}");
        assert_eq!(s["teleop"], false, "{s}");
    }

    #[tokio::test]
    async fn teleop_beyond_the_limits_is_refused_and_within_them_takes_control() {
        let app = TestApp::start().await;
        for (body, code) in [
            (r#"{"vx":5,"wz":0}"#, "out_of_range"),
            (r#"{"vx":-0.9,"wz":0}"#, "out_of_range"),
            (r#"{"vx":0,"wz":40}"#, "out_of_range"),
            (r#"{"vx":0.1}"#, "invalid_body"),
            (r#"{"vx":0.1,"wz":1e999}"#, "malformed_json"),
        ] {
            let r = app.json("POST", "/api/teleop", body).await;
            assert_eq!(r.error(), (400, code.to_string()), "{body}");
        }
        assert_eq!(app.status().await["teleop"], false);
        let r = app
            .json("POST", "/api/teleop", r#"{"vx":0.1,"wz":0}"#)
            .await;
        assert_eq!(r.status, StatusCode::OK);
        assert_eq!(r.json(), json!({"ok": true}));
        assert_eq!(app.status().await["teleop"], true);
    }

    #[tokio::test]
    async fn the_estop_refuses_goals_and_teleop_until_it_is_released() {
        let app = TestApp::start().await;
        let r = app.empty("POST", "/api/estop").await;
        assert_eq!(r.status, StatusCode::OK);
        let v = r.json();
        assert_eq!(v["ok"], true, "{v}");
        assert!(v["time_us"].is_i64(), "the robot time of the stop: {v}");
        assert_eq!(app.status().await["estop"], true);
        let r = app
            .json("POST", "/api/teleop", r#"{"vx":0.1,"wz":0}"#)
            .await;
        assert_eq!(r.error(), (409, "estop_engaged".into()));
        let r = app.json("POST", "/api/goal", r#"{"x":1,"y":1}"#).await;
        assert_eq!(r.error(), (409, "estop_engaged".into()));
        let r = app.empty("POST", "/api/exploration/start").await;
        assert_eq!(r.error(), (409, "estop_engaged".into()));
        assert_eq!(
            app.empty("DELETE", "/api/estop").await.status,
            StatusCode::OK
        );
        assert_eq!(app.status().await["estop"], false);
        let r = app
            .json("POST", "/api/teleop", r#"{"vx":0.1,"wz":0}"#)
            .await;
        assert_eq!(r.status, StatusCode::OK);
    }

    #[tokio::test]
    async fn cancelling_a_goal_is_fine_with_none_to_cancel() {
        let app = TestApp::start().await;
        let r = app.empty("DELETE", "/api/goal").await;
        assert_eq!((r.status, r.json()), (StatusCode::OK, json!({"ok": true})));
        assert_eq!(app.status().await["navigation"]["state"], "idle");
    }

    #[tokio::test]
    async fn exploration_starts_refuses_a_second_start_and_stops() {
        let app = TestApp::start().await;
        assert_eq!(
            app.empty("POST", "/api/exploration/start").await.status,
            StatusCode::OK
        );
        let again = app.empty("POST", "/api/exploration/start").await;
        assert_eq!(again.error(), (409, "already_exploring".into()));
        assert_eq!(app.status().await["exploration"]["active"], true);
        assert_eq!(
            app.empty("POST", "/api/exploration/stop").await.status,
            StatusCode::OK
        );
        assert_eq!(app.status().await["exploration"]["active"], false);
    }

    #[tokio::test]
    async fn gains_in_range_are_applied_echoed_and_saved_to_the_configuration_file() {
        let dir = std::env::temp_dir().join(format!("botlab-rest-gains-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a temporary directory");
        let path = dir.join("robot.toml");
        let app = TestApp::with(None, super::super::Hosts::Loopback, Some(path.clone())).await;
        let mut gains = app.get("/api/pid").await.json();
        gains["firmware"]["wheel"]["kp"] = json!(0.625);
        let r = app.json("PUT", "/api/pid", &gains.to_string()).await;
        assert_eq!(
            r.status,
            StatusCode::OK,
            "{}",
            String::from_utf8_lossy(&r.body)
        );
        assert_eq!(r.json()["firmware"]["wheel"]["kp"], 0.625);
        assert_eq!(
            app.get("/api/pid").await.json(),
            gains,
            "only the kp changed"
        );
        let text = std::fs::read_to_string(&path).expect("the file was written");
        let saved: toml::Value = toml::from_str(&text).expect("TOML");
        assert_eq!(
            saved["firmware"]["controller"]["wheel"]["kp"].as_float(),
            Some(0.625),
            "{text}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[tokio::test]
    async fn gains_out_of_range_are_refused_naming_the_field_and_the_gains_stay() {
        let app = TestApp::start().await;
        let before = app.get("/api/pid").await.json();
        for (path, value) in [
            ("firmware.wheel.kp", json!(1000.0)),
            ("firmware.wheel.kp", json!(-0.5)),
            ("motion.pure_pursuit.limits.max_speed_mps", json!(-1.0)),
            ("motion.pure_pursuit.forward_gain_per_s", json!(-1e308)),
            ("motion.pid.heading_pid.kp", json!(1e308)),
            ("motion.pure_pursuit.lookahead_m", json!(0.0)),
            ("firmware.accel_mps2", json!(1e9)),
        ] {
            let mut gains = before.clone();
            let mut field = &mut gains;
            for key in path.split('.') {
                field = &mut field[key];
            }
            *field = value;
            let r = app.json("PUT", "/api/pid", &gains.to_string()).await;
            assert_eq!(r.error(), (400, "invalid_gains".into()), "{path}");
            let message = r.json()["error"]["message"]
                .as_str()
                .unwrap_or("")
                .to_string();
            assert!(message.starts_with(path), "{path}: {message}");
        }
        let mut unknown = before.clone();
        unknown["firmware"]["wheel"]["kq"] = json!(1.0);
        let r = app.json("PUT", "/api/pid", &unknown.to_string()).await;
        assert_eq!(r.error(), (400, "invalid_body".into()));
        assert_eq!(app.get("/api/pid").await.json(), before, "the gains stay");
    }

    #[tokio::test]
    async fn the_slam_mode_switches_and_mapping_only_needs_ground_truth() {
        let app = TestApp::start().await;
        for (body, code) in [
            (r#"{"mode":"bogus"}"#, "invalid_body"),
            ("{}", "invalid_body"),
            // serde_json calls a number where a name belongs a syntax error.
            (r#"{"mode":1}"#, "malformed_json"),
        ] {
            let r = app.json("PUT", "/api/slam/mode", body).await;
            assert_eq!(r.error(), (400, code.into()), "{body}");
        }
        let r = app
            .json("PUT", "/api/slam/mode", r#"{"mode":"mapping-only"}"#)
            .await;
        assert_eq!(r.error(), (409, "no_ground_truth".into()));
        assert_eq!(app.status().await["slam"]["mode"], "full");
        let r = app
            .json("PUT", "/api/slam/mode", r#"{"mode":"localization-only"}"#)
            .await;
        assert_eq!(r.json(), json!({"ok": true, "mode": "localization-only"}));
        assert_eq!(app.status().await["slam"]["mode"], "localization-only");
        // A reset maps again: an empty map to localize on would stay empty.
        let r = app.empty("POST", "/api/slam/reset").await;
        assert_eq!(r.json(), json!({"ok": true}));
        assert_eq!(app.status().await["slam"]["mode"], "full");
    }

    #[tokio::test]
    async fn localization_takes_a_pose_or_global_and_refuses_anything_between() {
        let app = TestApp::start().await;
        for body in [
            r#"{"x":0.3,"y":0.3,"theta":0}"#,
            r#"{"x":0.3,"y":0.3}"#,
            r#"{"global":true}"#,
        ] {
            let r = app.json("POST", "/api/localization", body).await;
            assert_eq!(r.status, StatusCode::OK, "{body}");
        }
        for body in [
            r#"{"x":1}"#,
            r#"{"global":true,"x":1,"y":1}"#,
            r#"{"x":1,"y":"a"}"#,
            r#"{"x":1,"y":1,"w":0}"#,
            "{}",
        ] {
            let r = app.json("POST", "/api/localization", body).await;
            assert_eq!(r.error(), (400, "invalid_body".into()), "{body}");
        }
    }

    #[tokio::test]
    async fn an_uploaded_map_switches_slam_to_localization_and_bad_ones_change_nothing() {
        let app = TestApp::start().await;
        let ct = [("content-type", "text/plain")];
        for (what, body) in [
            ("garbage", b"this is not a map\n1 2 3\n".to_vec()),
            ("truncated", b"0 0 10 10 0.05\n1 2 3\n".to_vec()),
            // 580 MB of grid once, and a SLAM thread that never came back.
            ("microscopic cells", b"0 0 2 2 0.00001\n0 0\n0 0\n".to_vec()),
        ] {
            let r = app.request("PUT", "/api/map", &ct, body).await;
            assert_eq!(r.error(), (400, "invalid_map".into()), "{what}");
        }
        let not_utf8 = app
            .request("PUT", "/api/map", &[], b"\xff\xfe 0 10 10 0.05\n".to_vec())
            .await;
        assert_eq!(not_utf8.error(), (400, "invalid_body".into()));
        assert_eq!(app.status().await["slam"]["mode"], "full", "unchanged");
        let map = app.get("/api/map.map").await;
        let r = app.request("PUT", "/api/map", &ct, map.body).await;
        assert_eq!(
            r.json(),
            json!({"ok": true, "width": 200, "height": 200, "slam_mode": "localization-only"})
        );
        assert_eq!(app.status().await["slam"]["mode"], "localization-only");
    }

    #[tokio::test]
    async fn a_map_upload_over_16_mib_is_refused_with_413() {
        let app = TestApp::start().await;
        let mut body = b"0 0 3000 3000 0.05\n".to_vec();
        body.resize(17 * 1024 * 1024, b'0');
        let length = body.len().to_string();
        let headers = [
            ("content-type", "text/plain"),
            ("content-length", length.as_str()),
        ];
        let r = app.request("PUT", "/api/map", &headers, body).await;
        assert_eq!(r.error(), (413, "body_too_large".into()));
        assert_eq!(app.status().await["slam"]["mode"], "full", "unchanged");
    }

    #[tokio::test]
    async fn the_map_downloads_as_the_course_s_text_ros_pgm_and_yaml_and_png() {
        let app = TestApp::start().await;
        let text = app.get("/api/map.map").await;
        assert_eq!(
            text.header("content-disposition"),
            Some("attachment; filename=\"map.map\"")
        );
        let served = OccupancyGrid::from_map_str(&String::from_utf8_lossy(&text.body))
            .expect("a course map");
        assert_eq!(served, app.state.runtime.streams.map.borrow().grid);
        let pgm = app.get("/api/map.pgm").await;
        assert_eq!(pgm.header("content-type"), Some("image/x-portable-graymap"));
        assert_eq!(
            pgm.body.len(),
            "P5\n# botlab map, 0.05 m/cell\n200 200\n255\n".len() + 200 * 200
        );
        let yaml = app.get("/api/map.yaml").await;
        let yaml = String::from_utf8_lossy(&yaml.body).into_owned();
        assert!(
            yaml.contains("image: map.pgm\nresolution: 0.05\n"),
            "{yaml}"
        );
        let png = app.get("/api/map.png").await;
        assert_eq!(png.header("content-type"), Some("image/png"));
        assert!(png.body.starts_with(b"\x89PNG\r\n\x1a\n"));
    }

    #[test]
    fn the_pgm_is_north_up_occupied_black_free_white_unknown_grey() {
        let mut grid = OccupancyGrid::new(2, 2, 0.1, Point2::new(-1.0, 2.0)).expect("grid");
        grid.set(Cell::new(0, 0), 100);
        grid.set(Cell::new(1, 1), -50);
        let image = pgm(&grid);
        let header = b"P5\n# botlab map, 0.1 m/cell\n2 2\n255\n";
        assert_eq!(&image[..header.len()], header);
        // The top row is the grid's last: unknown, free; then occupied, unknown.
        assert_eq!(&image[header.len()..], &[205, 254, 0, 205]);
        let meta = yaml(&grid);
        assert!(
            meta.contains("resolution: 0.1\norigin: [-1, 2, 0.0]\n"),
            "{meta}"
        );
    }

    #[tokio::test]
    async fn the_distance_field_is_the_served_map_s() {
        let app = TestApp::start().await;
        let r = app.get("/api/map/distance").await;
        assert_eq!(r.status, StatusCode::OK);
        assert_eq!(r.header("content-type"), Some("application/octet-stream"));
        let map = Arc::clone(&app.state.runtime.streams.map.borrow());
        assert_eq!(
            r.body,
            codec::distance_field(map.epoch, map.version, &map.grid)
        );
        assert_eq!(r.body.len(), 32 + 200 * 200);
    }

    #[tokio::test]
    async fn without_a_camera_the_frame_is_404_no_frame_and_there_are_no_landmarks() {
        let app = TestApp::start().await;
        for path in ["/api/camera", "/api/camera/frame.jpg"] {
            assert_eq!(
                app.get(path).await.error(),
                (404, "no_frame".into()),
                "{path}"
            );
        }
        let landmarks = app.get("/api/landmarks").await;
        assert_eq!(landmarks.status, StatusCode::OK);
        let v = landmarks.json();
        assert_eq!(v["landmarks"], json!([]), "{v}");
    }

    /// A first-order step of 0.3 m/s (τ = 50 ms) at 0.1 s, sampled at 220 Hz for 2.6 s.
    fn recorded_step() -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let dt = 1.0 / 220.0;
        let t: Vec<f64> = (0..572).map(|i| i as f64 * dt).collect();
        let cmd = t
            .iter()
            .map(|&t| if (0.1..2.1).contains(&t) { 0.3 } else { 0.0 })
            .collect();
        let measured = t
            .iter()
            .map(|&t| {
                if (0.1..2.1).contains(&t) {
                    0.3 * (1.0 - (-(t - 0.1) / 0.05).exp())
                } else {
                    0.0
                }
            })
            .collect();
        (t, cmd, measured)
    }

    #[tokio::test]
    async fn a_recorded_step_is_measured_by_the_analysis_botlab_step_response_uses() {
        let app = TestApp::start().await;
        let (t, cmd, measured) = recorded_step();
        let body = json!({"target_mps": 0.3, "t": t, "cmd": cmd, "measured": measured});
        let r = app
            .json("POST", "/api/step-response", &body.to_string())
            .await;
        assert_eq!(
            r.status,
            StatusCode::OK,
            "{}",
            String::from_utf8_lossy(&r.body)
        );
        let expected =
            analyze_step(&t, &cmd, &measured, 0.3, &StepAnalysisConfig::default()).expect("a step");
        // JSON numbers come back within an ulp or so.
        let served = r.json();
        let expected = serde_json::to_value(expected).expect("JSON");
        for (key, value) in expected.as_object().expect("an object") {
            let (a, b) = (served[key].as_f64(), value.as_f64());
            assert!(
                a.zip(b).is_some_and(|(a, b)| (a - b).abs() < 1e-9),
                "{key}: {served} vs {expected}"
            );
        }
        let rise = served["rise_time_s"].as_f64().expect("a rise time");
        assert!((rise - 0.05 * 9f64.ln()).abs() < 0.01, "{rise}");
    }

    #[tokio::test]
    async fn a_recording_without_a_step_or_out_of_shape_is_refused_with_its_code() {
        let app = TestApp::start().await;
        let (t, cmd, measured) = recorded_step();
        let zeros = vec![0.0; t.len()];
        let many = vec![0.0; MAX_STEP_SAMPLES + 1];
        let cases = [
            (
                json!({"target_mps": 0.3, "t": t, "cmd": zeros, "measured": measured}),
                422,
                "no_step",
            ),
            (
                json!({"target_mps": 0.3, "t": t, "cmd": cmd, "measured": zeros}),
                422,
                "did_not_move",
            ),
            (
                json!({"target_mps": 0.3, "t": t, "cmd": cmd, "measured": measured[1..]}),
                400,
                "lengths_differ",
            ),
            (
                json!({"target_mps": -1, "t": t, "cmd": cmd, "measured": measured}),
                400,
                "bad_target",
            ),
            (
                json!({"target_mps": 0.3, "t": many, "cmd": many, "measured": many}),
                400,
                "too_many_samples",
            ),
            (
                json!({"target_mps": 0.3, "t": t, "cmd": cmd}),
                400,
                "invalid_body",
            ),
        ];
        for (body, status, code) in cases {
            let r = app
                .json("POST", "/api/step-response", &body.to_string())
                .await;
            assert_eq!(r.error(), (status, code.to_string()), "{code}");
        }
    }

    #[tokio::test]
    async fn a_recording_over_256_kib_is_refused_with_413() {
        let app = TestApp::start().await;
        let body = format!(
            r#"{{"target_mps":0.3,"t":[{}0]}}"#,
            "0.000000000001,".repeat(20_000)
        );
        assert!(body.len() > 256 * 1024);
        let r = app.json("POST", "/api/step-response", &body).await;
        assert_eq!(r.error(), (413, "body_too_large".into()));
    }
}
