//! The robot loop's status: what it publishes every 100 ms (and at once after a request), and
//! the measures of the map it includes.

use super::behaviour::Behaviour;
use super::robot_loop::RobotLoop;
use super::state::{ExplorationStatus, PoseDto, Status, TimingDto};
use robot_core::exploration::Explorer;
use robot_core::grid::is_free;
use std::time::{Duration, Instant};

/// The status's own bookkeeping.
#[derive(Debug)]
pub(super) struct StatusReport {
    pub(super) control_steps: u64,
    /// The map's measures and the map (epoch, version) they were measured on.
    map_measures: Option<((u64, u64), MapMeasures)>,
    /// Control steps counted at a wall time, and the rate measured up to it.
    rate_mark: (Instant, u64, f64),
    last_published: Instant,
    /// Why the loop failed, once it has.
    pub(super) failure: Option<String>,
}

impl Default for StatusReport {
    fn default() -> Self {
        StatusReport {
            control_steps: 0,
            map_measures: None,
            rate_mark: (Instant::now(), 0, 0.0),
            last_published: Instant::now(),
            failure: None,
        }
    }
}

/// Status is published at most this often, unless a request or an event asks for it now.
const STATUS_PERIOD: Duration = Duration::from_millis(100);

/// What the status says of the map as a whole.
#[derive(Debug, Clone, Copy, Default)]
struct MapMeasures {
    /// Area known as free, m².
    mapped_m2: f64,
    /// Share of the world's reachable free space known as free (a simulator only).
    coverage: Option<f64>,
}

impl RobotLoop {
    /// Publishes the status if 100 ms have passed, or `now`; logs what changed.
    pub(super) fn publish_status(&mut self, now: bool) {
        if !now && self.report.last_published.elapsed() < STATUS_PERIOD {
            return;
        }
        self.report.last_published = Instant::now();
        let control_hz = self.control_hz();
        let measures = self.map_measures();
        let status = Status {
            time_s: self.link.now_us() as f64 * 1e-6,
            link: self.link.health(),
            slam: self.slam_status.clone(),
            pose: self.pose().into(),
            truth: self.truth.last().map(|t| t.pose.into()),
            navigation: self.nav.status().clone(),
            exploration: self.exploration_status(measures),
            estop: self.safety.estop(),
            paused: self.safety.paused(),
            teleop: matches!(self.behaviour, Some(Behaviour::Teleop(_))),
            control_hz,
            contacts: self.link.contacts(),
            truth_distance_m: self.link.truth_distance_m(),
            failure: self.report.failure.clone(),
        };
        status.log_changes(&self.publishers.status.borrow());
        self.publishers.status.send_replace(status);
    }

    /// Control steps per second of wall time, measured over windows of a second.
    fn control_hz(&mut self) -> f64 {
        let (mark_at, mark_steps, rate) = self.report.rate_mark;
        let elapsed = mark_at.elapsed();
        if elapsed < Duration::from_secs(1) {
            return rate;
        }
        let hz = (self.report.control_steps - mark_steps) as f64 / elapsed.as_secs_f64();
        self.report.rate_mark = (Instant::now(), self.report.control_steps, hz);
        hz
    }

    /// The map's free area and coverage, measured once per map version.
    fn map_measures(&mut self) -> MapMeasures {
        let Some(map) = &self.latest_map else {
            return MapMeasures::default();
        };
        let key = (map.epoch, map.version);
        if let Some((k, m)) = self.report.map_measures {
            if k == key {
                return m;
            }
        }
        let g = &map.grid;
        let free = g.cells().iter().filter(|&&c| is_free(c)).count();
        let measures = MapMeasures {
            mapped_m2: free as f64 * g.resolution_m() * g.resolution_m(),
            coverage: self.link.reachable_area().map(|area| area.coverage(g)),
        };
        self.report.map_measures = Some((key, measures));
        measures
    }

    /// The running exploration's status, or the last one's.
    fn exploration_status(&self, measures: MapMeasures) -> ExplorationStatus {
        let MapMeasures {
            mapped_m2,
            coverage,
        } = measures;
        let (explorer, active) = match (&self.behaviour, &self.explored) {
            (Some(Behaviour::Exploration(e)), _) => (Some(e.explorer()), true),
            (_, Some(e)) => (Some(e.explorer()), false),
            _ => (None, false),
        };
        let Some(e) = explorer else {
            return ExplorationStatus {
                available: true,
                mapped_m2,
                coverage,
                ..Default::default()
            };
        };
        ExplorationStatus {
            active,
            mapped_m2,
            coverage,
            ..explorer_status(e, self.link.now_us() as f64 * 1e-6)
        }
    }
}

/// An explorer's part of the status at `now_s` (robot time).
fn explorer_status(e: &Explorer, now_s: f64) -> ExplorationStatus {
    let ms = e.detection_ms();
    ExplorationStatus {
        available: true,
        state: Some(e.state()),
        state_code: Some(e.state().code()),
        status_code: Some(e.state().status_code()),
        reason: e.transitions().last().map(|t| t.reason.clone()),
        transitions: e.transitions().to_vec(),
        frontiers: e.frontiers().len(),
        blacklist: e
            .blacklist()
            .iter()
            .map(|p| PoseDto {
                x: p.x,
                y: p.y,
                theta: 0.0,
            })
            .collect(),
        home: Some(e.home().into()),
        elapsed_s: e.elapsed_s(now_s),
        frontier_ms: (!ms.is_empty()).then(|| TimingDto {
            mean: ms.iter().sum::<f64>() / ms.len() as f64,
            max: ms.iter().copied().fold(0.0, f64::max),
        }),
        ..Default::default()
    }
}
