//! The simulated robot as a [`Link`]: the simulator steps on its own thread, at most a speed
//! factor faster than real time and never further ahead than the runtime allows
//! ([`Link::pace`]), and talks through the same messages a Pico would.

use crate::runtime::link::{Link, LinkEvent, LinkHealth, RateMeter};
use mbot_firmware::protocol::Message;
use mbot_firmware::FirmwareConfig;
use robot_core::geometry::Pose2;
use robot_core::robot::RobotGeometry;
use robot_core::scan::StampedPose;
use robot_core::sim::{ReachableArea, SimConfig, Simulator, WorldFile};
use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU64, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Cell size of the reachable area that coverage is measured on, m.
const COVERAGE_CELL_M: f64 = 0.05;

/// Truth poses go out at this rate of robot time (the course logs' TRUE_POSE runs at 100 Hz).
const TRUTH_EVERY_TICKS: u64 = 2;

/// The longest the simulator waits for the runtime to catch up (wall time): a runtime that hung
/// leaves the robot to its firmware's watchdog, as on a real one.
const PACE_WAIT_LIMIT: Duration = Duration::from_secs(2);

struct Shared {
    now_us: AtomicI64,
    /// Robot time the runtime lets the simulator run to, µs.
    paced_until_us: AtomicI64,
    ticks: AtomicU64,
    scans: AtomicU64,
    stop: AtomicBool,
    contacts: AtomicU64,
    /// f64 bits of the distance driven.
    distance_m: AtomicU64,
}

/// The simulator behind a link.
pub struct SimLink {
    commands: Sender<Message>,
    events: Option<Receiver<LinkEvent>>,
    shared: Arc<Shared>,
    start: Pose2,
    reachable: Option<ReachableArea>,
    thread: Option<JoinHandle<()>>,
    rates: RateMeter,
}

impl SimLink {
    /// Starts the simulator with `robot` in `world`, running `speed` times faster than real
    /// time.
    pub fn start(
        world: WorldFile,
        robot: RobotGeometry,
        config: SimConfig,
        firmware: FirmwareConfig,
        speed: f64,
    ) -> Self {
        let (cmd_tx, cmd_rx) = channel::<Message>();
        let (ev_tx, ev_rx) = channel::<LinkEvent>();
        let shared = Arc::new(Shared {
            now_us: AtomicI64::new(0),
            paced_until_us: AtomicI64::new(i64::MAX),
            ticks: AtomicU64::new(0),
            scans: AtomicU64::new(0),
            stop: AtomicBool::new(false),
            contacts: AtomicU64::new(0),
            distance_m: AtomicU64::new(0),
        });
        let start = world.start;
        let reachable = ReachableArea::new(&world.world, start.position(), COVERAGE_CELL_M).ok();
        let sim = Simulator::new(robot, config, firmware, world.world, world.start);
        let thread_shared = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("sim".into())
            .spawn(move || {
                let _span = tracing::info_span!("sim").entered();
                run(sim, cmd_rx, ev_tx, &thread_shared, speed)
            })
            .ok();
        SimLink {
            commands: cmd_tx,
            events: Some(ev_rx),
            shared,
            start,
            reachable,
            thread,
            rates: RateMeter::default(),
        }
    }
}

fn run(
    mut sim: Simulator,
    commands: Receiver<Message>,
    events: Sender<LinkEvent>,
    shared: &Shared,
    speed: f64,
) {
    let period_s = 1.0 / sim.config().tick_hz / speed.max(1e-3);
    // Wall time and ticks the rate limit counts from.
    let (mut base, mut base_ticks) = (Instant::now(), 0u64);
    let mut ticks: u64 = 0;
    while !shared.stop.load(Ordering::Relaxed) {
        let waiting_since = Instant::now();
        while sim.time_us() >= shared.paced_until_us.load(Ordering::Relaxed)
            && waiting_since.elapsed() < PACE_WAIT_LIMIT
            && !shared.stop.load(Ordering::Relaxed)
        {
            std::thread::sleep(Duration::from_micros(100));
        }
        while let Ok(msg) = commands.try_recv() {
            sim.send(&msg);
        }
        let out = sim.step();
        ticks += 1;
        let sent = out
            .telemetry
            .iter()
            .flatten()
            .chain(out.echo.iter())
            .all(|m| events.send(LinkEvent::Telemetry(*m)).is_ok());
        if let Some(scan) = out.scan {
            shared.scans.fetch_add(1, Ordering::Relaxed);
            if events.send(LinkEvent::Scan(scan)).is_err() {
                break;
            }
        }
        if ticks % TRUTH_EVERY_TICKS == 0 {
            let truth = StampedPose {
                time_us: sim.time_us(),
                pose: sim.true_pose(),
            };
            if events.send(LinkEvent::Truth(truth)).is_err() {
                break;
            }
        }
        if !sent {
            break;
        }
        shared.now_us.store(sim.time_us(), Ordering::Relaxed);
        shared.ticks.store(ticks, Ordering::Relaxed);
        shared.contacts.store(sim.contacts(), Ordering::Relaxed);
        shared
            .distance_m
            .store(sim.distance_m().to_bits(), Ordering::Relaxed);
        // At most `speed` times real time; time lost waiting is not made up by running faster.
        let due = Duration::from_secs_f64((ticks - base_ticks) as f64 * period_s);
        match due.checked_sub(base.elapsed()) {
            Some(wait) => std::thread::sleep(wait),
            None => (base, base_ticks) = (Instant::now(), ticks),
        }
    }
}

impl Link for SimLink {
    fn send(&self, msg: Message) {
        // The simulator thread only stops when the link is dropped.
        let _ = self.commands.send(msg);
    }

    fn now_us(&self) -> i64 {
        self.shared.now_us.load(Ordering::Relaxed)
    }

    fn pace(&self, until_us: i64) {
        self.shared
            .paced_until_us
            .store(until_us, Ordering::Relaxed);
    }

    fn initial_pose(&self) -> Pose2 {
        self.start
    }

    fn health(&self) -> LinkHealth {
        let ticks = self.shared.ticks.load(Ordering::Relaxed);
        let scans = self.shared.scans.load(Ordering::Relaxed);
        // Rates per second of wall time: at --speed N they are N times the robot's own.
        let [telemetry_hz, scan_hz] = self.rates.rates([ticks, scans]);
        LinkHealth {
            kind: "sim",
            connected: ticks > 0,
            lidar_connected: scans > 0,
            telemetry_hz,
            scan_hz,
            firmware: Some("botlab"),
            ..LinkHealth::default()
        }
    }

    fn contacts(&self) -> Option<u64> {
        Some(self.shared.contacts.load(Ordering::Relaxed))
    }

    fn truth_distance_m(&self) -> Option<f64> {
        Some(f64::from_bits(
            self.shared.distance_m.load(Ordering::Relaxed),
        ))
    }

    fn reachable_area(&self) -> Option<&ReachableArea> {
        self.reachable.as_ref()
    }

    fn events(&mut self) -> Option<Receiver<LinkEvent>> {
        self.events.take()
    }
}

impl Drop for SimLink {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
