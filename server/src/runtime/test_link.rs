//! A link for tests: it keeps what the robot loop sends, delivers what the test sends, and
//! can make the loop panic.

use super::link::{Link, LinkEvent, LinkHealth};
use super::{Runtime, RuntimeConfig};
use mbot_firmware::protocol::Message;
use robot_core::geometry::Pose2;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// A link the test drives: it keeps what the loop sends, delivers what the test sends, and
/// panics on the loop's next `pace` once armed.
pub struct TestLink {
    sent: Arc<Mutex<Vec<Message>>>,
    panic_armed: Arc<AtomicBool>,
    events: Option<Receiver<LinkEvent>>,
}

impl Link for TestLink {
    fn send(&self, msg: Message) {
        if let Ok(mut sent) = self.sent.lock() {
            sent.push(msg);
        }
    }
    fn now_us(&self) -> i64 {
        0
    }
    fn initial_pose(&self) -> Pose2 {
        Pose2::default()
    }
    fn health(&self) -> LinkHealth {
        LinkHealth::default()
    }
    fn pace(&self, _until_us: i64) {
        assert!(
            !self.panic_armed.load(Ordering::SeqCst),
            "a bug in the loop"
        );
    }
    fn events(&mut self) -> Option<Receiver<LinkEvent>> {
        self.events.take()
    }
}

/// A runtime on a [`TestLink`], with the link's controls.
pub struct Harness {
    /// The runtime on the link.
    pub runtime: Runtime,
    sent: Arc<Mutex<Vec<Message>>>,
    /// Makes the loop panic on its next pace.
    pub panic_armed: Arc<AtomicBool>,
    /// Dropping it closes the link.
    pub events: Option<Sender<LinkEvent>>,
}

/// What a test holds of a [`TestLink`]: what the loop sent, the switch that makes it panic,
/// and the sender of the link's events (dropping it closes the link).
pub struct Controls {
    /// What the loop sent so far.
    pub sent: Arc<Mutex<Vec<Message>>>,
    /// Makes the loop panic on its next pace.
    pub panic_armed: Arc<AtomicBool>,
    /// Events for the loop.
    pub events: Sender<LinkEvent>,
}

impl TestLink {
    /// A link and its controls.
    pub fn new() -> (Self, Controls) {
        let (events_tx, events_rx) = channel();
        let sent = Arc::new(Mutex::new(Vec::new()));
        let panic_armed = Arc::new(AtomicBool::new(false));
        let link = TestLink {
            sent: Arc::clone(&sent),
            panic_armed: Arc::clone(&panic_armed),
            events: Some(events_rx),
        };
        let controls = Controls {
            sent,
            panic_armed,
            events: events_tx,
        };
        (link, controls)
    }
}

/// A runtime with default settings on a test link.
pub fn start() -> Harness {
    let (link, controls) = TestLink::new();
    let runtime = Runtime::start(
        Box::new(link),
        RuntimeConfig::default(),
        &mbot_firmware::FirmwareConfig::default(),
    )
    .expect("the runtime starts");
    Harness {
        runtime,
        sent: controls.sent,
        panic_armed: controls.panic_armed,
        events: Some(controls.events),
    }
}

impl Harness {
    /// The loop's failure, waited for (10 s at most).
    pub async fn failure(&self) -> String {
        tokio::time::timeout(Duration::from_secs(10), self.runtime.failed())
            .await
            .expect("the loop's failure is reported")
    }

    /// What the loop sent so far.
    pub fn sent_messages(&self) -> Vec<Message> {
        self.sent.lock().map(|s| s.clone()).unwrap_or_default()
    }
}
