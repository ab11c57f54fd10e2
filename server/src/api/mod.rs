//! The HTTP API: REST endpoints, the WebSocket streams and the dashboard's files, over the
//! runtime. Errors have one shape: `{"error":{"code":..,"message":..}}`. A request meets, from
//! the outside in: the `Host` check (loopback binds), the refusal of other origins' pages, the
//! token, the request timeout, then its route's content types and body limit (docs/api.md,
//! "Limits" and "Other web pages").

mod codec;
mod files;
pub mod rest;
pub mod ws;

use crate::config::RobotConfig;
use crate::runtime::perception::PerceptionStreams;
use crate::runtime::{ErrorKind, Runtime, RuntimeError};
use axum::extract::rejection::JsonRejection;
use axum::extract::{DefaultBodyLimit, FromRequest, Request, State};
use axum::http::uri::Authority;
use axum::http::{header, Method, StatusCode, Uri};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use axum::{Json, Router};
use serde::de::DeserializeOwned;
use serde_json::json;
use std::net::{Ipv4Addr, Ipv6Addr};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tower_http::csrf::{CsrfLayer, ProtectionError};
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::timeout::TimeoutLayer;

/// Largest JSON body, bytes.
const JSON_LIMIT: usize = 64 * 1024;
/// Largest `.map` upload, bytes (an 800 × 800 course map is about 2.6 MB of text).
const MAP_LIMIT: usize = 16 * 1024 * 1024;
/// Longest an `/api` request may take, its body's upload included: a stalled client or a
/// stuck robot loop frees its connection.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(30);

/// Which `Host` names the server answers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Hosts {
    /// Bound to loopback: loopback names only, so that a web page cannot reach the server
    /// through a name of its own that resolves to 127.0.0.1 (DNS rebinding).
    Loopback,
    /// Bound to a network address: any name; the token guards the server.
    Any,
}

/// What every handler shares.
pub struct AppState {
    /// The robot.
    pub runtime: Runtime,
    /// Required on /api and /ws when set.
    pub token: Option<String>,
    /// The `Host` names served.
    pub hosts: Hosts,
    /// Serve the dashboard from here instead of the embedded copy.
    pub web_dir: Option<PathBuf>,
    /// The robot configuration, and where to save it when gains change.
    pub config: Mutex<RobotConfig>,
    /// The configuration file, if one was given.
    pub config_path: Option<PathBuf>,
    /// The camera's frames and the landmarks.
    pub perception: PerceptionStreams,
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

/// A loopback `Host` (or request-target authority): `localhost` and its subdomains, 127.0.0.0/8
/// and `[::1]`, with any port (an ssh tunnel's, say).
fn is_loopback_host(authority: &str) -> bool {
    let Ok(authority) = authority.parse::<Authority>() else {
        return false;
    };
    if authority.as_str().contains('@') {
        return false;
    }
    let host = authority.host().to_ascii_lowercase();
    host == "localhost"
        || host.ends_with(".localhost")
        || host.parse::<Ipv4Addr>().is_ok_and(|ip| ip.is_loopback())
        || host
            .strip_prefix('[')
            .and_then(|h| h.strip_suffix(']'))
            .and_then(|h| h.parse::<Ipv6Addr>().ok())
            .is_some_and(|ip| ip.is_loopback())
}

/// On a loopback bind, refuses requests addressed to any other host name. A request without a
/// `Host` (HTTP/1.0 tools) is no browser's, so it passes.
async fn check_host(State(state): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    if state.hosts == Hosts::Any {
        return next.run(req).await;
    }
    let header = req
        .headers()
        .get(header::HOST)
        .map(|h| h.to_str().unwrap_or(""));
    let target = req.uri().authority().map(Authority::as_str);
    if [header, target].into_iter().flatten().all(is_loopback_host) {
        next.run(req).await
    } else {
        ApiError::new(
            StatusCode::FORBIDDEN,
            "forbidden_host",
            "this server answers only to localhost, 127.0.0.1 and [::1]; serve on a network \
             address (with its token) to be reached by another name",
        )
        .into_response()
    }
}

fn forbidden_origin() -> Response {
    ApiError::new(
        StatusCode::FORBIDDEN,
        "forbidden_origin",
        "requests from another origin's page are refused",
    )
    .into_response()
}

/// tower-http's refusal of a cross-origin request, in the API's shape.
fn csrf_refusal(_: ProtectionError) -> Response {
    forbidden_origin()
}

/// Whether `origin` names the host the request came to (the `Origin`'s authority against the
/// request's `Host`), as tower-http's CSRF layer judges it for the other methods.
fn is_same_origin(origin: &[u8], req: &Request) -> bool {
    let Ok(origin) = Uri::try_from(origin) else {
        return false;
    };
    let host = req.uri().authority().map(Authority::as_str).or_else(|| {
        req.headers()
            .get(header::HOST)
            .and_then(|h| h.to_str().ok())
    });
    matches!(origin.scheme_str(), Some("http" | "https"))
        && origin
            .authority()
            .zip(host)
            .is_some_and(|(a, h)| a.as_str().eq_ignore_ascii_case(h))
}

/// Refuses a WebSocket upgrade from another origin's page. Browsers send `Origin` on every
/// upgrade; tools send none and pass.
async fn same_origin_upgrade(req: Request, next: Next) -> Response {
    match req.headers().get(header::ORIGIN) {
        Some(origin) if !is_same_origin(origin.as_bytes(), &req) => forbidden_origin(),
        _ => next.run(req).await,
    }
}

/// What a state-changing endpoint takes as its body's `Content-Type`. Limiting it keeps a
/// cross-site form (`text/plain`, `application/x-www-form-urlencoded`, `multipart/form-data`)
/// from reaching an endpoint even where a browser sends no `Origin`.
#[derive(Clone, Copy)]
enum Accepts {
    /// JSON, or no `Content-Type` (the endpoints without a body; curl sends none).
    Json,
    /// The `.map` file: text, bytes, or no `Content-Type`.
    MapText,
}

async fn require_content_type(
    State(accepts): State<Accepts>,
    req: Request,
    next: Next,
) -> Response {
    if matches!(*req.method(), Method::GET | Method::HEAD | Method::OPTIONS) {
        return next.run(req).await;
    }
    let Some(value) = req.headers().get(header::CONTENT_TYPE) else {
        return next.run(req).await;
    };
    let essence = value
        .to_str()
        .ok()
        .and_then(|v| v.split(';').next())
        .map(|v| v.trim().to_ascii_lowercase());
    let (ok, code, message) = match (accepts, essence.as_deref()) {
        (Accepts::Json, m) => (
            m.is_some_and(|m| {
                m == "application/json" || (m.starts_with("application/") && m.ends_with("+json"))
            }),
            "expected_json",
            "this endpoint takes application/json (or, without a body, no Content-Type)",
        ),
        (Accepts::MapText, m) => (
            m.is_some_and(|m| m == "text/plain" || m == "application/octet-stream"),
            "expected_text",
            "PUT /api/map takes the .map file as text/plain or application/octet-stream",
        ),
    };
    if ok {
        next.run(req).await
    } else {
        ApiError::new(StatusCode::UNSUPPORTED_MEDIA_TYPE, code, message).into_response()
    }
}

/// The tower-http limits answer with a bare status (and plain text); gives those answers the
/// API's error shape.
async fn shape_layer_errors(res: Response) -> Response {
    let is_json = res
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if is_json {
        return res;
    }
    match res.status() {
        StatusCode::PAYLOAD_TOO_LARGE => ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "body_too_large",
            "the body is larger than this endpoint takes (64 KiB of JSON, 16 MiB for PUT /api/map)",
        )
        .into_response(),
        StatusCode::REQUEST_TIMEOUT => ApiError::new(
            StatusCode::REQUEST_TIMEOUT,
            "request_timeout",
            format!(
                "the request took longer than {} s",
                REQUEST_TIMEOUT.as_secs()
            ),
        )
        .into_response(),
        _ => res,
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
    let token = || middleware::from_fn_with_state(Arc::clone(&state), require_token);
    let api = Router::new()
        .route("/status", get(rest::status))
        .route("/goal", post(rest::set_goal).delete(rest::cancel_goal))
        .route("/exploration/start", post(rest::exploration_start))
        .route("/exploration/stop", post(rest::exploration_stop))
        .route("/teleop", post(rest::teleop))
        .route("/estop", post(rest::estop).delete(rest::release_estop))
        .route("/pid", get(rest::get_pid).put(rest::put_pid))
        .route("/map.png", get(rest::map_png))
        .route("/landmarks", get(rest::landmarks))
        .route("/camera", get(rest::camera))
        .route("/camera/frame.jpg", get(rest::camera_frame))
        .route("/map.map", get(rest::map_text))
        .route("/map.pgm", get(rest::map_pgm))
        .route("/map.yaml", get(rest::map_yaml))
        .route("/localization", post(rest::localization))
        .route("/slam/mode", put(rest::slam_mode))
        .route("/slam/reset", post(rest::slam_reset))
        // Route layers: the routes above, not /map below.
        .route_layer(RequestBodyLimitLayer::new(JSON_LIMIT))
        .route_layer(middleware::from_fn_with_state(
            Accepts::Json,
            require_content_type,
        ))
        .route(
            "/map",
            put(rest::put_map)
                .route_layer(RequestBodyLimitLayer::new(MAP_LIMIT))
                .route_layer(middleware::from_fn_with_state(
                    Accepts::MapText,
                    require_content_type,
                )),
        )
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        // The tower-http limits above are the limits.
        .layer(DefaultBodyLimit::disable())
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            REQUEST_TIMEOUT,
        ))
        .layer(middleware::map_response(shape_layer_errors))
        // A layer, not a route layer: unknown /api paths need the token too.
        .layer(token())
        .layer(CsrfLayer::new().with_rejection_response(csrf_refusal));
    let ws = Router::new()
        .route("/ws", get(ws::upgrade))
        .method_not_allowed_fallback(method_not_allowed)
        .route_layer(token())
        .route_layer(middleware::from_fn(same_origin_upgrade));
    Router::new()
        .nest("/api", api)
        .merge(ws)
        .fallback(files::serve)
        .layer(middleware::from_fn_with_state(
            Arc::clone(&state),
            check_host,
        ))
        .with_state(state)
}
