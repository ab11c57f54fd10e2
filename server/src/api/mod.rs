//! The HTTP API: REST endpoints, the WebSocket streams and the dashboard's files, over the
//! runtime. Errors have one shape: `{"error":{"code":..,"message":..}}`.

mod codec;
mod files;
pub mod rest;
pub mod ws;

use crate::config::RobotConfig;
use crate::runtime::{ErrorKind, Runtime, RuntimeError};
use axum::extract::rejection::JsonRejection;
use axum::extract::{DefaultBodyLimit, FromRequest, Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use axum::{Json, Router};
use serde::de::DeserializeOwned;
use serde_json::json;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// Largest JSON body, bytes.
const JSON_LIMIT: usize = 64 * 1024;
/// Largest `.map` upload, bytes (an 800 × 800 course map is about 2.6 MB of text).
const MAP_LIMIT: usize = 16 * 1024 * 1024;

/// What every handler shares.
pub struct AppState {
    /// The robot.
    pub runtime: Runtime,
    /// Required on /api and /ws when set.
    pub token: Option<String>,
    /// Serve the dashboard from here instead of the embedded copy.
    pub web_dir: Option<PathBuf>,
    /// The robot configuration, and where to save it when gains change.
    pub config: Mutex<RobotConfig>,
    /// The configuration file, if one was given.
    pub config_path: Option<PathBuf>,
}

/// An API error: status, stable code, message.
#[derive(Debug)]
pub struct ApiError {
    status: StatusCode,
    code: &'static str,
    message: String,
}

impl ApiError {
    /// An error with this status, code and message.
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        ApiError {
            status,
            code,
            message: message.into(),
        }
    }

    /// 400 with a code.
    pub fn bad_request(code: &'static str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, code, message)
    }
}

impl From<RuntimeError> for ApiError {
    fn from(e: RuntimeError) -> Self {
        let status = match e.kind {
            ErrorKind::BadRequest => StatusCode::BAD_REQUEST,
            ErrorKind::Conflict => StatusCode::CONFLICT,
            ErrorKind::Unprocessable => StatusCode::UNPROCESSABLE_ENTITY,
            ErrorKind::Unavailable => StatusCode::SERVICE_UNAVAILABLE,
        };
        ApiError::new(status, e.code, e.message)
    }
}

impl From<JsonRejection> for ApiError {
    fn from(r: JsonRejection) -> Self {
        let (status, code) = match &r {
            JsonRejection::JsonSyntaxError(_) => (StatusCode::BAD_REQUEST, "malformed_json"),
            JsonRejection::JsonDataError(_) => (StatusCode::BAD_REQUEST, "invalid_body"),
            JsonRejection::MissingJsonContentType(_) => {
                (StatusCode::UNSUPPORTED_MEDIA_TYPE, "expected_json")
            }
            JsonRejection::BytesRejection(_) => (StatusCode::PAYLOAD_TOO_LARGE, "body_too_large"),
            _ => (StatusCode::BAD_REQUEST, "invalid_body"),
        };
        ApiError::new(status, code, r.body_text())
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = Json(json!({"error": {"code": self.code, "message": self.message}}));
        (self.status, body).into_response()
    }
}

impl From<axum::extract::rejection::StringRejection> for ApiError {
    fn from(r: axum::extract::rejection::StringRejection) -> Self {
        let (status, code) = match &r {
            axum::extract::rejection::StringRejection::InvalidUtf8(_) => {
                (StatusCode::BAD_REQUEST, "invalid_body")
            }
            _ => (StatusCode::PAYLOAD_TOO_LARGE, "body_too_large"),
        };
        ApiError::new(status, code, r.body_text())
    }
}

/// A JSON body whose rejections come out as [`ApiError`]s.
pub struct ApiJson<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let Json(value) = Json::<T>::from_request(req, state).await?;
        Ok(ApiJson(value))
    }
}

/// Rejects /api and /ws requests without the token (header `Authorization: Bearer T` or query
/// `token=T`). The dashboard's own files load without it, so the page can ask for it.
async fn require_token(State(state): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let Some(token) = &state.token else {
        return next.run(req).await;
    };
    let bearer = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "));
    let query = req
        .uri()
        .query()
        .unwrap_or("")
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="));
    if bearer == Some(token.as_str()) || query == Some(token.as_str()) {
        next.run(req).await
    } else {
        ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "this server needs its token",
        )
        .into_response()
    }
}

async fn method_not_allowed() -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        "this endpoint does not take that method",
    )
}

async fn not_found() -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, "not_found", "no such endpoint")
}

/// The whole application.
pub fn router(state: Arc<AppState>) -> Router {
    let api = Router::new()
        .route("/status", get(rest::status))
        .route("/goal", post(rest::set_goal).delete(rest::cancel_goal))
        .route("/exploration/start", post(rest::exploration_start))
        .route("/exploration/stop", post(rest::exploration_stop))
        .route("/teleop", post(rest::teleop))
        .route("/estop", post(rest::estop).delete(rest::release_estop))
        .route("/pid", get(rest::get_pid).put(rest::put_pid))
        .route("/map.png", get(rest::map_png))
        .route("/map.map", get(rest::map_text))
        .route("/map.pgm", get(rest::map_pgm))
        .route("/map.yaml", get(rest::map_yaml))
        .route(
            "/map",
            put(rest::put_map).layer(DefaultBodyLimit::max(MAP_LIMIT)),
        )
        .route("/localization", post(rest::localization))
        .route("/slam/mode", put(rest::slam_mode))
        .route("/slam/reset", post(rest::slam_reset))
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(JSON_LIMIT))
        // A layer, not a route layer: unknown /api paths need the token too.
        .layer(middleware::from_fn_with_state(
            Arc::clone(&state),
            require_token,
        ));
    let ws = Router::new()
        .route("/ws", get(ws::upgrade))
        .method_not_allowed_fallback(method_not_allowed)
        .route_layer(middleware::from_fn_with_state(
            Arc::clone(&state),
            require_token,
        ));
    Router::new()
        .nest("/api", api)
        .merge(ws)
        .fallback(files::serve)
        .with_state(state)
}
