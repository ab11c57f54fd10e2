//! The HTTP API: REST endpoints, the WebSocket streams and the dashboard's files, over the
//! runtime. Errors have one shape: `{"error":{"code":..,"message":..}}`. A request meets, from
//! the outside in: the `Host` check (loopback binds), the refusal of other origins' pages, the
//! token, the request timeout, then its route's content types and body limit (docs/api.md,
//! "Limits" and "Other web pages").

mod codec;
mod files;
pub mod rest;
#[cfg(test)]
mod test_app;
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
use axum::routing::{get, post, put, MethodRouter};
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
use tower_http::trace::TraceLayer;

/// Largest JSON body, bytes.
const JSON_LIMIT: usize = 64 * 1024;
/// Largest `.map` upload, bytes (an 800 × 800 course map is about 2.6 MB of text).
const MAP_LIMIT: usize = 16 * 1024 * 1024;
/// Largest recorded step, bytes: `rest::MAX_STEP_SAMPLES` samples of three numbers as
/// JavaScript prints them (the dashboard's 2.6 s step is about 35 KB).
const STEP_LIMIT: usize = 256 * 1024;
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
            "the body is larger than this endpoint takes (64 KiB of JSON, 256 KiB for POST /api/step-response, 16 MiB for PUT /api/map)",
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

/// `route` with its own body limit and content types.
fn limited(
    route: MethodRouter<Arc<AppState>>,
    limit: usize,
    accepts: Accepts,
) -> MethodRouter<Arc<AppState>> {
    route
        .route_layer(RequestBodyLimitLayer::new(limit))
        .route_layer(middleware::from_fn_with_state(
            accepts,
            require_content_type,
        ))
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
        .route("/map/distance", get(rest::map_distance))
        .route("/map.pgm", get(rest::map_pgm))
        .route("/map.yaml", get(rest::map_yaml))
        .route("/localization", post(rest::localization))
        .route("/slam/mode", put(rest::slam_mode))
        .route("/slam/reset", post(rest::slam_reset))
        // Route layers: the routes above, not the two below with limits of their own.
        .route_layer(RequestBodyLimitLayer::new(JSON_LIMIT))
        .route_layer(middleware::from_fn_with_state(
            Accepts::Json,
            require_content_type,
        ))
        .route(
            "/step-response",
            limited(post(rest::step_response), STEP_LIMIT, Accepts::Json),
        )
        .route(
            "/map",
            limited(put(rest::put_map), MAP_LIMIT, Accepts::MapText),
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
        .layer(TraceLayer::new_for_http().make_span_with(request_span))
        .with_state(state)
}

/// A request's span: its method and path, never its query (which may carry the token).
fn request_span(req: &axum::http::Request<axum::body::Body>) -> tracing::Span {
    tracing::info_span!("request", method = %req.method(), path = req.uri().path())
}

#[cfg(test)]
mod tests {
    use super::test_app::TestApp;
    use super::*;
    use axum::body::Body;

    const TOKEN: &str = "s3cret-0123456789";
    /// A page on another site.
    const EVIL: &str = "http://evil.example";

    #[test]
    fn loopback_hosts_are_localhost_127_0_0_0_8_and_ipv6_s_with_any_port() {
        for host in [
            "localhost",
            "LocalHost:9000",
            "dash.localhost:8080",
            "127.0.0.1",
            "127.4.5.6:80",
            "[::1]:8080",
        ] {
            assert!(is_loopback_host(host), "{host}");
        }
        for host in [
            "evil.example",
            "localhost.evil.example",
            "192.168.1.20:8080",
            "0.0.0.0:8080",
            "[::2]",
            "user@localhost",
            "",
        ] {
            assert!(!is_loopback_host(host), "{host}");
        }
    }

    #[test]
    fn the_same_origin_is_the_origin_s_scheme_host_and_port_against_the_host() {
        let to = |host: &str| {
            Request::builder()
                .uri("/ws")
                .header(header::HOST, host)
                .body(Body::empty())
                .expect("a request")
        };
        let req = to("127.0.0.1:8080");
        assert!(is_same_origin(b"http://127.0.0.1:8080", &req));
        assert!(is_same_origin(b"https://127.0.0.1:8080", &req));
        assert!(is_same_origin(
            b"HTTP://127.0.0.1:8080",
            &to("127.0.0.1:8080")
        ));
        for origin in [
            "http://127.0.0.1:8081",
            "http://localhost:8080",
            "ws://127.0.0.1:8080",
            "null",
            EVIL,
        ] {
            assert!(!is_same_origin(origin.as_bytes(), &req), "{origin}");
        }
    }

    #[tokio::test]
    async fn a_loopback_server_answers_only_to_loopback_host_names() {
        let app = TestApp::start().await;
        for host in ["evil.example:8080", "evil.example", "192.168.1.20:8080"] {
            for path in ["/api/status", "/", "/ws"] {
                let r = app
                    .request("GET", path, &[("host", host)], Body::empty())
                    .await;
                assert_eq!(r.error(), (403, "forbidden_host".into()), "{host} {path}");
            }
        }
        for host in [
            "localhost:8080",
            "LocalHost:9000",
            "127.0.0.1:8080",
            "[::1]:8080",
        ] {
            let r = app
                .request("GET", "/api/status", &[("host", host)], Body::empty())
                .await;
            assert_eq!(r.status, StatusCode::OK, "{host}");
        }
    }

    #[tokio::test]
    async fn a_network_server_answers_to_any_name_with_its_token() {
        let app = TestApp::with(Some(TOKEN), Hosts::Any, None).await;
        let bearer = format!("Bearer {TOKEN}");
        let headers = [
            ("host", "robot.lab:8080"),
            ("authorization", bearer.as_str()),
        ];
        let r = app
            .request("GET", "/api/status", &headers, Body::empty())
            .await;
        assert_eq!(r.status, StatusCode::OK);
        let r = app
            .request("GET", "/api/status", &headers[..1], Body::empty())
            .await;
        assert_eq!(r.error(), (401, "unauthorized".into()));
    }

    #[tokio::test]
    async fn the_token_guards_the_api_and_the_websocket_but_not_the_page() {
        let app = TestApp::with(Some(TOKEN), Hosts::Loopback, None).await;
        let right = format!("Bearer {TOKEN}");
        let query = format!("/api/status?token={TOKEN}");
        for (what, path, auth) in [
            ("none", "/api/status", None),
            ("a wrong bearer", "/api/status", Some("Bearer wrong")),
            ("a wrong query", "/api/status?token=wrong", None),
            ("a change", "/api/estop", None),
            ("the WebSocket", "/ws", None),
        ] {
            let headers: Vec<(&str, &str)> =
                auth.map(|a| ("authorization", a)).into_iter().collect();
            let method = if path == "/api/estop" { "POST" } else { "GET" };
            let r = app.request(method, path, &headers, Body::empty()).await;
            assert_eq!(r.error(), (401, "unauthorized".into()), "{what}");
        }
        assert_eq!(
            app.status_with(&[("authorization", &right)]).await,
            StatusCode::OK
        );
        let status = app.get(&query).await;
        assert_eq!(status.status, StatusCode::OK);
        assert_eq!(
            status.json()["estop"],
            false,
            "the refused e-stop did nothing"
        );
        let page = app.get("/").await;
        assert_eq!(page.status, StatusCode::OK);
        assert!(page
            .header("content-type")
            .is_some_and(|c| c.starts_with("text/html")));
    }

    #[tokio::test]
    async fn unknown_api_paths_need_the_token_and_are_404_with_it() {
        let app = TestApp::with(Some(TOKEN), Hosts::Loopback, None).await;
        for (method, path) in [("GET", "/api/nope"), ("POST", "/api/status/x")] {
            let r = app.empty(method, path).await;
            assert_eq!(r.error(), (401, "unauthorized".into()), "{method} {path}");
        }
        let bearer = format!("Bearer {TOKEN}");
        let r = app
            .request(
                "GET",
                "/api/nope",
                &[("authorization", &bearer)],
                Body::empty(),
            )
            .await;
        assert_eq!(r.error(), (404, "not_found".into()));
    }

    #[tokio::test]
    async fn an_unknown_endpoint_is_404_and_a_wrong_method_405_with_the_allowed_ones() {
        let app = TestApp::start().await;
        for (method, path) in [("GET", "/api/nope"), ("POST", "/api/nope/deeper")] {
            let r = app.json(method, path, "{}").await;
            assert_eq!(r.error(), (404, "not_found".into()), "{method} {path}");
        }
        for (method, path, allow) in [
            ("GET", "/api/goal", "POST,DELETE"),
            ("POST", "/api/status", "GET,HEAD"),
            ("DELETE", "/api/pid", "GET,HEAD,PUT"),
            ("POST", "/ws", "GET,HEAD"),
        ] {
            let r = app.empty(method, path).await;
            assert_eq!(
                r.error(),
                (405, "method_not_allowed".into()),
                "{method} {path}"
            );
            assert_eq!(r.header("allow"), Some(allow), "{method} {path}");
        }
    }

    #[tokio::test]
    async fn cross_origin_writes_are_refused_with_403_and_change_nothing() {
        let app = TestApp::start().await;
        for path in ["/api/exploration/start", "/api/slam/reset", "/api/estop"] {
            for (content_type, body) in [
                ("text/plain", "{}"),
                ("application/x-www-form-urlencoded", "a=1"),
                ("multipart/form-data; boundary=x", "--x--\r\n"),
            ] {
                let headers = [("origin", EVIL), ("content-type", content_type)];
                let r = app.request("POST", path, &headers, body).await;
                assert_eq!(
                    r.error(),
                    (403, "forbidden_origin".into()),
                    "{path} {content_type}"
                );
            }
            let headers = [
                ("origin", EVIL),
                ("sec-fetch-site", "cross-site"),
                ("content-type", "application/json"),
            ];
            let r = app.request("POST", path, &headers, "{}").await;
            assert_eq!(
                r.error(),
                (403, "forbidden_origin".into()),
                "{path} cross-site JSON"
            );
        }
        let s = app.status().await;
        assert_eq!(s["estop"], false, "{s}");
        assert_eq!(s["exploration"]["active"], false, "{s}");
    }

    #[tokio::test]
    async fn the_page_s_own_origin_and_tools_without_one_may_write() {
        let app = TestApp::start().await;
        let own = [
            ("origin", "http://127.0.0.1:8080"),
            ("sec-fetch-site", "same-origin"),
        ];
        let r = app.request("POST", "/api/estop", &own, Body::empty()).await;
        assert_eq!(r.status, StatusCode::OK);
        assert_eq!(app.status().await["estop"], true);
        let r = app
            .request("DELETE", "/api/estop", &own, Body::empty())
            .await;
        assert_eq!(r.status, StatusCode::OK);
        let as_localhost = [
            ("host", "localhost:8080"),
            ("origin", "http://localhost:8080"),
        ];
        let r = app
            .request("POST", "/api/estop", &as_localhost, Body::empty())
            .await;
        assert_eq!(r.status, StatusCode::OK);
        assert_eq!(
            app.empty("DELETE", "/api/estop").await.status,
            StatusCode::OK
        );
        assert_eq!(app.status().await["estop"], false);
    }

    #[tokio::test]
    async fn a_text_or_form_post_to_a_bodyless_endpoint_is_415() {
        let app = TestApp::start().await;
        for content_type in ["text/plain", "application/x-www-form-urlencoded"] {
            for path in ["/api/estop", "/api/exploration/start", "/api/slam/reset"] {
                let r = app
                    .request("POST", path, &[("content-type", content_type)], "a=1")
                    .await;
                assert_eq!(
                    r.error(),
                    (415, "expected_json".into()),
                    "{path} {content_type}"
                );
            }
        }
        let r = app
            .request(
                "PUT",
                "/api/map",
                &[("content-type", "application/x-www-form-urlencoded")],
                "a=1",
            )
            .await;
        assert_eq!(r.error(), (415, "expected_text".into()));
        let s = app.status().await;
        assert_eq!(
            (s["estop"].clone(), s["exploration"]["active"].clone()),
            (false.into(), false.into())
        );
    }

    #[tokio::test]
    async fn a_body_over_64_kib_is_413_before_the_endpoint_acts() {
        let app = TestApp::start().await;
        let padded_goal = format!(r#"{{"x":1,"y":1,"pad":"{}"}}"#, "a".repeat(70 * 1024));
        let padded_teleop = format!(r#"{{"vx":0.1,"wz":0{}}}"#, " ".repeat(70 * 1024));
        let spaces = " ".repeat(100 * 1024);
        for (path, body) in [
            ("/api/goal", padded_goal),
            ("/api/teleop", padded_teleop),
            ("/api/estop", spaces),
        ] {
            let length = body.len().to_string();
            let headers = [
                ("content-type", "application/json"),
                ("content-length", length.as_str()),
            ];
            let r = app.request("POST", path, &headers, body).await;
            assert_eq!(r.error(), (413, "body_too_large".into()), "{path}");
        }
        let s = app.status().await;
        assert_eq!(s["estop"], false, "{s}");
        assert_eq!(s["teleop"], false, "{s}");
    }

    #[tokio::test]
    async fn a_websocket_upgrade_from_another_origin_is_403_and_a_plain_get_400() {
        let app = TestApp::start().await;
        let upgrade = |origin| {
            [
                ("connection", "upgrade"),
                ("upgrade", "websocket"),
                ("sec-websocket-version", "13"),
                ("sec-websocket-key", "dGhlIHNhbXBsZSBub25jZQ=="),
                ("origin", origin),
            ]
        };
        for origin in [EVIL, "null", "http://127.0.0.1:1"] {
            let r = app
                .request("GET", "/ws", &upgrade(origin), Body::empty())
                .await;
            assert_eq!(r.error(), (403, "forbidden_origin".into()), "{origin}");
        }
        let r = app.get("/ws").await;
        assert_eq!(r.error(), (400, "websocket_expected".into()));
    }

    #[tokio::test]
    async fn the_dashboard_is_served_and_a_missing_file_is_a_plain_404() {
        let app = TestApp::start().await;
        let page = app.get("/index.html").await;
        assert_eq!(page.status, StatusCode::OK);
        assert!(String::from_utf8_lossy(&page.body).contains("<title>botlab</title>"));
        let script = app.get("/main.js").await;
        assert_eq!(
            script.header("content-type"),
            Some("text/javascript; charset=utf-8")
        );
        let missing = app.get("/nope.js").await;
        assert_eq!(missing.status, StatusCode::NOT_FOUND);
        assert_eq!(&missing.body[..], b"not found");
        assert_eq!(
            app.get("/../Cargo.toml").await.status,
            StatusCode::NOT_FOUND
        );
    }
}
