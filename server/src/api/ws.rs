//! `GET /ws`: every stream to one client. Each stream is latest-value: the client's loop sends
//! what is newest when it gets to it, so a slow client skips frames and costs the robot nothing.

use super::{codec, ApiError, AppState};
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::ws::{close_code, CloseFrame, Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::json;
use std::collections::HashSet;
use std::sync::Arc;
use std::time::Duration;
use tokio::time::{interval, MissedTickBehavior};
use tokio_tungstenite::tungstenite;

/// The map goes out at most this often: SLAM changes some cells with every scan (8 Hz), and the
/// course's bridge polls at 4 Hz too.
const MAP_PERIOD: Duration = Duration::from_millis(250);

/// Largest client message or frame, bytes: a subscription is well under 1 KiB, and the
/// WebSocket library's default (64 MiB, fragments pinned until complete) lets each client hold
/// that much of the server's memory.
const MAX_MESSAGE: usize = 64 * 1024;

/// Streams a client can ask for; all but `camera` by default (its JPEGs are a few hundred
/// KiB a second: only a client that shows them asks).
const STREAMS: [&str; 11] = [
    "status",
    "pose",
    "map",
    "particles",
    "scan",
    "path",
    "telemetry",
    "pid",
    "frontiers",
    "landmarks",
    "camera",
];

/// A client's message: the streams it wants (public for the fuzz targets).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Subscribe {
    subscribe: Vec<String>,
}

/// Upgrades to a WebSocket.
pub async fn upgrade(
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
    State(state): State<Arc<AppState>>,
) -> Response {
    match ws {
        Ok(ws) => ws
            .max_message_size(MAX_MESSAGE)
            .max_frame_size(MAX_MESSAGE)
            .on_upgrade(move |socket| client(socket, state)),
        Err(r) => ApiError::new(r.status(), "websocket_expected", r.body_text()).into_response(),
    }
}

async fn send_json(socket: &mut WebSocket, value: serde_json::Value) -> bool {
    socket
        .send(Message::Text(Utf8Bytes::from(value.to_string())))
        .await
        .is_ok()
}

/// Tells a client whose message was over [`MAX_MESSAGE`] why it is closed (1009, message too
/// big); other failures end the socket without a word.
async fn close_after(socket: &mut WebSocket, error: axum::Error) {
    let too_big = error
        .into_inner()
        .downcast::<tungstenite::Error>()
        .is_ok_and(|e| matches!(*e, tungstenite::Error::Capacity(_)));
    if too_big {
        let frame = CloseFrame {
            code: close_code::SIZE,
            reason: Utf8Bytes::from_static("messages are limited to 64 KiB"),
        };
        // A client that does not read either is not waited for.
        let close = socket.send(Message::Close(Some(frame)));
        let _ = tokio::time::timeout(Duration::from_secs(1), close).await;
    }
}

async fn client(mut socket: WebSocket, state: Arc<AppState>) {
    let mut s = state.runtime.streams.clone();
    let mut pid = state.runtime.pid.clone();
    let mut perception = state.perception.clone();
    let mut wanted: HashSet<&'static str> =
        STREAMS.into_iter().filter(|&s| s != "camera").collect();
    // The client's copy of the map, to send only the tiles that changed.
    let mut sent_map: Option<(u64, usize, usize, Vec<i8>)> = None;
    // Slower streams go out at most this often, the map on its own clock.
    let mut slow = interval(Duration::from_millis(100));
    slow.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut map_tick = interval(MAP_PERIOD);
    map_tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
    // The newest telemetry sample sent.
    let mut telemetry_seq = 0u64;
    s.status.mark_changed();
    s.map.mark_changed();
    s.path.mark_changed();
    pid.mark_changed();
    loop {
        let ok = tokio::select! {
            changed = s.pose.changed() => {
                if changed.is_err() { break; }
                let pose = *s.pose.borrow_and_update();
                !wanted.contains("pose") || send_json(&mut socket, json!({"type": "pose", "pose": pose})).await
            }
            changed = s.scan.changed() => {
                if changed.is_err() { break; }
                let scan = s.scan.borrow_and_update().clone();
                let p = scan.pose;
                !wanted.contains("scan")
                    || socket.send(Message::Binary(codec::scan([p.x as f32, p.y as f32, p.theta as f32], &scan.beams).into())).await.is_ok()
            }
            _ = map_tick.tick() => {
                let mut ok = true;
                if s.map.has_changed().unwrap_or(false) {
                    let map = s.map.borrow_and_update().clone();
                    let g = &map.grid;
                    if wanted.contains("map") {
                        let frame = match &sent_map {
                            Some((epoch, w, h, cells)) if *epoch == map.epoch && *w == g.width() && *h == g.height() => {
                                codec::map_delta(map.epoch, map.version, cells, g)
                            }
                            _ => Some(codec::map_keyframe(map.epoch, map.version, g)),
                        };
                        if let Some(frame) = frame {
                            ok = socket.send(Message::Binary(frame.into())).await.is_ok();
                            sent_map = Some((map.epoch, g.width(), g.height(), g.cells().to_vec()));
                        }
                    }
                }
                ok
            }
            _ = slow.tick() => {
                let mut ok = true;
                if s.particles.has_changed().unwrap_or(false) {
                    let particles = s.particles.borrow_and_update().clone();
                    if wanted.contains("particles") {
                        ok &= socket.send(Message::Binary(codec::particles(&particles).into())).await.is_ok();
                    }
                }
                if s.status.has_changed().unwrap_or(false) {
                    let status = s.status.borrow_and_update().clone();
                    if wanted.contains("status") {
                        ok &= send_json(&mut socket, json!({"type": "status", "status": status})).await;
                    }
                }
                if s.path.has_changed().unwrap_or(false) {
                    let path = s.path.borrow_and_update().clone();
                    if wanted.contains("path") {
                        ok &= send_json(&mut socket, json!({"type": "path", "path": *path})).await;
                    }
                }
                if s.telemetry.has_changed().unwrap_or(false) {
                    let samples = s.telemetry.borrow_and_update().clone();
                    let new: Vec<_> = samples.iter().filter(|t| t.seq > telemetry_seq).collect();
                    if let Some(last) = new.last() {
                        telemetry_seq = last.seq;
                        if wanted.contains("telemetry") {
                            ok &= send_json(&mut socket, json!({"type": "telemetry", "samples": new})).await;
                        }
                    }
                }
                if s.frontiers.has_changed().unwrap_or(false) {
                    let frontiers = s.frontiers.borrow_and_update().clone();
                    if wanted.contains("frontiers") {
                        ok &= send_json(&mut socket, json!({"type": "frontiers", "frontiers": *frontiers})).await;
                    }
                }
                if perception.landmarks.has_changed().unwrap_or(false) {
                    let landmarks = perception.landmarks.borrow_and_update().clone();
                    if wanted.contains("landmarks") {
                        ok &= send_json(&mut socket, json!({"type": "landmarks", "landmarks": *landmarks})).await;
                    }
                }
                if perception.camera.has_changed().unwrap_or(false) {
                    let frame = perception.camera.borrow_and_update().clone();
                    if let Some(frame) = frame.filter(|_| wanted.contains("camera")) {
                        // What was found, then the frame it was found on.
                        ok &= send_json(&mut socket, json!({"type": "camera", "camera": *frame})).await;
                        ok &= socket.send(Message::Binary(codec::camera_frame(frame.seq, &frame.jpeg).into())).await.is_ok();
                    }
                }
                if pid.has_changed().unwrap_or(false) {
                    let settings = pid.borrow_and_update().clone();
                    if wanted.contains("pid") {
                        ok &= send_json(&mut socket, json!({"type": "pid", "pid": settings})).await;
                    }
                }
                ok
            }
            incoming = socket.recv() => match incoming {
                Some(Ok(Message::Text(text))) => {
                    match serde_json::from_str::<Subscribe>(&text) {
                        Ok(sub) => {
                            wanted = STREAMS.into_iter().filter(|name| sub.subscribe.iter().any(|w| w == name)).collect();
                            if wanted.contains("map") {
                                // A new subscriber to the map needs a keyframe.
                                sent_map = None;
                                s.map.mark_changed();
                            }
                            true
                        }
                        Err(e) => send_json(&mut socket, json!({"type": "error", "error": {"code": "invalid_message", "message": e.to_string()}})).await,
                    }
                }
                Some(Err(e)) => {
                    close_after(&mut socket, e).await;
                    break;
                }
                Some(Ok(Message::Close(_))) | None => break,
                Some(Ok(_)) => true,
            },
        };
        if !ok {
            break;
        }
    }
}
