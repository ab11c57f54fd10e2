//! The API in-process for its unit tests: the whole router on a runtime with a test link (no
//! robot moves, no scan arrives), one request at a time through `tower::ServiceExt::oneshot`.

use super::{router, AppState, Hosts};
use crate::config::RobotConfig;
use crate::runtime::link::LinkEvent;
use crate::runtime::perception::no_camera;
use crate::runtime::{test_link, Request};
use axum::body::{to_bytes, Body, Bytes};
use axum::http::{self, HeaderMap, Method, StatusCode};
use serde_json::Value;
use std::path::PathBuf;
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use tower::ServiceExt;

/// An answer, read whole.
pub struct Reply {
    pub status: StatusCode,
    pub headers: HeaderMap,
    pub body: Bytes,
}

impl Reply {
    /// The body as JSON, which it must be.
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&self.body)))
    }

    /// A header's value as text.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers.get(name).and_then(|v| v.to_str().ok())
    }

    /// The status and the error's code, after checking the one error shape: JSON with an
    /// `error` of exactly `code` and `message`.
    #[track_caller]
    pub fn error(&self) -> (u16, String) {
        assert!(
            self.header("content-type")
                .is_some_and(|c| c.starts_with("application/json")),
            "an error as JSON: {:?}",
            self.headers
        );
        let v = self.json();
        let error = v["error"].as_object().expect("an error object");
        assert!(error["message"].is_string(), "{v}");
        assert_eq!(error.len(), 2, "only code and message: {v}");
        let code = error["code"].as_str().expect("a code").to_string();
        (self.status.as_u16(), code)
    }
}

/// The router on a fresh test runtime.
pub struct TestApp {
    pub state: Arc<AppState>,
    /// Keeps the test link open: the loop fails when it closes.
    _link: Option<Sender<LinkEvent>>,
}

impl TestApp {
    /// A loopback server without a token or configuration file.
    pub async fn start() -> Self {
        Self::with(None, Hosts::Loopback, None).await
    }

    /// With a token, the host names served and a configuration file to save gains to; once
    /// the robot loop has published its first status.
    pub async fn with(token: Option<&str>, hosts: Hosts, config_path: Option<PathBuf>) -> Self {
        let test_link::Harness {
            runtime, events, ..
        } = test_link::start();
        let state = Arc::new(AppState {
            runtime,
            token: token.map(str::to_string),
            hosts,
            web_dir: None,
            config: Mutex::new(RobotConfig::default()),
            config_path,
            perception: no_camera(),
        });
        // The loop publishes the status before it answers a request.
        state
            .runtime
            .request(Request::CancelGoal)
            .await
            .expect("the robot loop runs");
        TestApp {
            state,
            _link: events,
        }
    }

    /// Sends `request` to the whole application.
    pub async fn send(&self, request: http::Request<Body>) -> Reply {
        let response = router(Arc::clone(&self.state))
            .oneshot(request)
            .await
            .unwrap_or_else(|e| match e {});
        let status = response.status();
        let headers = response.headers().clone();
        let body = to_bytes(response.into_body(), usize::MAX)
            .await
            .expect("the body is read");
        Reply {
            status,
            headers,
            body,
        }
    }

    /// `method path` with these headers and body, addressed to `127.0.0.1`.
    pub async fn request(
        &self,
        method: &str,
        path: &str,
        headers: &[(&str, &str)],
        body: impl Into<Body>,
    ) -> Reply {
        let mut request = http::Request::builder()
            .method(Method::from_bytes(method.as_bytes()).expect("a method"))
            .uri(path);
        if !headers.iter().any(|(k, _)| k.eq_ignore_ascii_case("host")) {
            request = request.header("host", "127.0.0.1:8080");
        }
        for (k, v) in headers {
            request = request.header(*k, *v);
        }
        self.send(request.body(body.into()).expect("a request"))
            .await
    }

    /// `GET path`.
    pub async fn get(&self, path: &str) -> Reply {
        self.request("GET", path, &[], Body::empty()).await
    }

    /// `method path` with a JSON body (sent as given, so it may be malformed).
    pub async fn json(&self, method: &str, path: &str, json: &str) -> Reply {
        let ct = [("content-type", "application/json")];
        self.request(method, path, &ct, json.to_string()).await
    }

    /// `method path` without a body, as curl sends it.
    pub async fn empty(&self, method: &str, path: &str) -> Reply {
        self.request(method, path, &[], Body::empty()).await
    }

    /// The status code of `GET /api/status` with these headers.
    pub async fn status_with(&self, headers: &[(&str, &str)]) -> StatusCode {
        self.request("GET", "/api/status", headers, Body::empty())
            .await
            .status
    }

    /// The status the API serves now.
    pub async fn status(&self) -> Value {
        let r = self.get("/api/status").await;
        assert_eq!(r.status, StatusCode::OK);
        r.json()
    }
}
