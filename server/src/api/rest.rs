//! The REST endpoints. Every body is checked before anything changes: malformed JSON, unknown
//! fields and non-finite numbers are 400s.

use super::{ApiError, ApiJson, AppState};
use crate::runtime::navigation::Goal;
use crate::runtime::perception::{CameraUpdate, LandmarksUpdate};
use crate::runtime::state::{PoseDto, Status};
use crate::runtime::{PidSettings, Request};
use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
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

/// `GET /api/map.map`: the course's text format.
pub async fn map_text(State(s): Shared) -> Response {
    file(
        "text/plain; charset=utf-8",
        "map.map",
        current_map(&s).to_map_string().into_bytes(),
    )
}

/// `GET /api/map.pgm`: ROS map_server's image (occupied 0, free 254, unknown 205, north up).
pub async fn map_pgm(State(s): Shared) -> Response {
    let grid = current_map(&s);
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
    file("image/x-portable-graymap", "map.pgm", out)
}

/// `GET /api/map.yaml`: ROS map_server's metadata for `map.pgm`.
pub async fn map_yaml(State(s): Shared) -> Response {
    let grid = current_map(&s);
    let o = grid.origin();
    let yaml = format!(
        "image: map.pgm\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        grid.resolution_m(),
        o.x,
        o.y
    );
    file("application/x-yaml", "map.yaml", yaml.into_bytes())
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
