//! The dashboard's files: embedded in the binary (so the Pi needs only the binary), or from a
//! directory with `--web-dir` while developing.

use super::AppState;
use axum::extract::State;
use axum::http::{header, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use rust_embed::RustEmbed;
use std::sync::Arc;

#[derive(RustEmbed)]
#[folder = "../web/"]
struct Web;

#[derive(RustEmbed)]
#[folder = "../static/"]
struct Static;

fn content_type(path: &str) -> &'static str {
    match path.rsplit('.').next().unwrap_or("") {
        "html" => "text/html; charset=utf-8",
        "js" | "mjs" => "text/javascript; charset=utf-8",
        "css" => "text/css; charset=utf-8",
        "svg" => "image/svg+xml",
        "png" => "image/png",
        "json" => "application/json",
        "ico" => "image/x-icon",
        _ => "application/octet-stream",
    }
}

/// `/` is `index.html`; `/static/…` comes from `static/`, the rest from `web/`.
pub async fn serve(State(state): State<Arc<AppState>>, uri: Uri) -> Response {
    let path = uri.path().trim_start_matches('/');
    let path = if path.is_empty() { "index.html" } else { path };
    if path.split('/').any(|part| part == "..") {
        return StatusCode::NOT_FOUND.into_response();
    }
    let bytes = if let Some(rest) = path.strip_prefix("static/") {
        Static::get(rest).map(|f| f.data.into_owned())
    } else if let Some(dir) = &state.web_dir {
        tokio::fs::read(dir.join(path)).await.ok()
    } else {
        Web::get(path).map(|f| f.data.into_owned())
    };
    match bytes {
        None if path.starts_with("api/") || path == "api" => {
            super::ApiError::new(StatusCode::NOT_FOUND, "not_found", "no such endpoint")
                .into_response()
        }
        Some(b) => (
            [
                (header::CONTENT_TYPE, content_type(path)),
                (header::CACHE_CONTROL, "no-cache"),
            ],
            b,
        )
            .into_response(),
        None => (StatusCode::NOT_FOUND, "not found").into_response(),
    }
}
