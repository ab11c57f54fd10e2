//! SLAM on its own thread. It always works on the newest scan: while it is busy, a newer scan
//! replaces the waiting one (counted as dropped), so it never falls further and further behind.

use super::state::{MapSnapshot, Publishers};
use robot_core::geometry::Pose2;
use robot_core::grid::OccupancyGrid;
use robot_core::scan::{LidarScan, StampedPose};
use robot_core::slam::{Slam, SlamConfig, SlamMode};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

/// One scan and the trajectories that cover it.
pub struct SlamJob {
    /// The scan.
    pub scan: LidarScan,
    /// Odometry covering the scan and the time since the previous one.
    pub odometry: Vec<StampedPose>,
    /// Ground truth over the same span (mapping-only mode), if the link has it.
    pub truth: Vec<StampedPose>,
}

/// Changes to SLAM itself.
pub enum SlamCommand {
    /// Switch mode, keeping the map (or taking `map`) and the current pose.
    SetMode(SlamMode, Option<OccupancyGrid>),
    /// Start over with an empty map at the current pose.
    Reset,
    /// Re-initialise the particles around a pose.
    InitialPose(Pose2),
    /// Spread the particles over the map's free space.
    Global,
}

/// The most changes that may wait for SLAM: each costs up to a scan update.
pub const MAX_QUEUED_COMMANDS: usize = 8;

/// SLAM has too many changes waiting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("SLAM has {MAX_QUEUED_COMMANDS} changes waiting: try again in a moment")]
pub struct SlamBusy;

/// What one update produced, for the runtime.
pub struct SlamResult {
    /// The estimate at the scan's end.
    pub estimate: StampedPose,
    /// The map after the update.
    pub map: Arc<MapSnapshot>,
    /// Status figures.
    pub n_eff: f64,
    /// Particles.
    pub particles: usize,
    /// Time the update took, ms.
    pub update_ms: f64,
    /// The mode in force.
    pub mode: SlamMode,
    /// Scans dropped so far.
    pub dropped: u64,
    /// Whether global localization is converging.
    pub global: bool,
}

#[derive(Default)]
struct Slot {
    job: Option<SlamJob>,
    /// End of the scan being processed, µs.
    working_on_us: Option<i64>,
    commands: Vec<SlamCommand>,
    dropped: u64,
    stop: bool,
}

/// The SLAM thread.
pub struct SlamWorker {
    slot: Arc<(Mutex<Slot>, Condvar)>,
    thread: Option<JoinHandle<()>>,
}

/// SLAM state the thread owns.
struct Engine {
    slam: Slam,
    config: SlamConfig,
    mode: SlamMode,
    blank: OccupancyGrid,
    pose: Pose2,
    version: u64,
    epoch: u64,
    global: bool,
}

impl Engine {
    fn apply(&mut self, command: SlamCommand) {
        match command {
            SlamCommand::SetMode(mode, map) => {
                // A new grid needs a new keyframe; the same grid in another mode does not.
                if map.is_some() {
                    self.epoch += 1;
                }
                let map = map.unwrap_or_else(|| self.slam.map().clone());
                self.mode = mode;
                self.slam = Slam::new(mode, self.config.clone(), map, self.pose);
                self.global = false;
            }
            SlamCommand::Reset => {
                self.epoch += 1;
                self.slam = Slam::new(
                    self.mode,
                    self.config.clone(),
                    self.blank.clone(),
                    self.pose,
                );
                self.global = false;
            }
            SlamCommand::InitialPose(pose) => {
                self.pose = pose;
                self.slam = Slam::new(
                    self.mode,
                    self.config.clone(),
                    self.slam.map().clone(),
                    pose,
                );
                self.global = false;
            }
            SlamCommand::Global => {
                self.slam.localize_globally();
                self.global = true;
            }
        }
        self.version += 1;
    }
}

impl SlamWorker {
    /// Starts SLAM in `mode` on `map` at `pose`; results go to `results`, the map and the
    /// particles straight to their streams.
    pub fn start(
        mode: SlamMode,
        config: SlamConfig,
        map: OccupancyGrid,
        pose: Pose2,
        publishers: Arc<Publishers>,
        results: Sender<SlamResult>,
    ) -> Self {
        let slot = Arc::new((Mutex::new(Slot::default()), Condvar::new()));
        let engine = Engine {
            slam: Slam::new(mode, config.clone(), map.clone(), pose),
            config,
            mode,
            blank: OccupancyGrid::new(map.width(), map.height(), map.resolution_m(), map.origin())
                .unwrap_or_else(|_| map.clone()),
            pose,
            version: 0,
            epoch: 0,
            global: false,
        };
        let thread_slot = Arc::clone(&slot);
        let thread = std::thread::Builder::new()
            .name("slam".into())
            .spawn(move || {
                let _span = tracing::info_span!("slam").entered();
                run(engine, &thread_slot, &publishers, &results)
            })
            .ok();
        SlamWorker { slot, thread }
    }

    /// Hands SLAM the newest scan; a scan still waiting is dropped.
    pub fn submit(&self, job: SlamJob) {
        if let Ok(mut slot) = self.slot.0.lock() {
            if slot.job.replace(job).is_some() {
                slot.dropped += 1;
            }
            self.slot.1.notify_one();
        }
    }

    /// The end of the newest scan SLAM has been given and not finished (robot time, µs); `None`
    /// when it is idle. A finished scan's result is already on the results channel.
    pub fn pending_through_us(&self) -> Option<i64> {
        let slot = self.slot.0.lock().ok()?;
        let waiting = slot.job.as_ref().map(|j| j.scan.time_span_us().1);
        waiting.or(slot.working_on_us)
    }

    /// Queues changes to SLAM, applied in order before the next scan; all or none. A new
    /// starting pose (a pose or global localization) replaces one still waiting, since it would
    /// be undone at once; beyond that at most [`MAX_QUEUED_COMMANDS`] wait, so that a flood of
    /// requests cannot keep SLAM from its scans.
    pub fn command<const N: usize>(&self, commands: [SlamCommand; N]) -> Result<(), SlamBusy> {
        let Ok(mut slot) = self.slot.0.lock() else {
            return Err(SlamBusy);
        };
        enqueue(&mut slot.commands, commands)?;
        self.slot.1.notify_one();
        Ok(())
    }
}

/// See [`SlamWorker::command`].
fn enqueue<const N: usize>(
    queue: &mut Vec<SlamCommand>,
    commands: [SlamCommand; N],
) -> Result<(), SlamBusy> {
    let restarts = |c: &SlamCommand| matches!(c, SlamCommand::InitialPose(_) | SlamCommand::Global);
    if N == 1 && commands.iter().all(restarts) && queue.last().is_some_and(restarts) {
        queue.pop();
    } else if queue.len() + N > MAX_QUEUED_COMMANDS {
        return Err(SlamBusy);
    }
    queue.extend(commands);
    Ok(())
}

fn run(
    mut engine: Engine,
    slot: &(Mutex<Slot>, Condvar),
    publishers: &Publishers,
    results: &Sender<SlamResult>,
) {
    loop {
        let (job, commands, dropped) = {
            let Ok(mut guard) = slot.0.lock() else { return };
            while guard.job.is_none() && guard.commands.is_empty() && !guard.stop {
                guard = match slot.1.wait(guard) {
                    Ok(g) => g,
                    Err(_) => return,
                };
            }
            if guard.stop {
                return;
            }
            guard.working_on_us = guard.job.as_ref().map(|j| j.scan.time_span_us().1);
            (
                guard.job.take(),
                std::mem::take(&mut guard.commands),
                guard.dropped,
            )
        };
        let had_commands = !commands.is_empty();
        for c in commands {
            engine.apply(c);
        }
        if had_commands {
            publish_map(&engine, publishers);
        }
        let Some(job) = job else { continue };
        let result = update(&mut engine, &job, dropped, publishers);
        // The result goes out before the scan counts as finished (see `pending_through_us`).
        let sent = result.is_none_or(|r| results.send(r).is_ok());
        if let Ok(mut guard) = slot.0.lock() {
            guard.working_on_us = None;
        }
        if !sent {
            return;
        }
    }
}

/// Streams the engine's map and gives it back as a snapshot.
fn publish_map(engine: &Engine, publishers: &Publishers) -> Arc<MapSnapshot> {
    let snapshot = Arc::new(MapSnapshot {
        version: engine.version,
        epoch: engine.epoch,
        grid: engine.slam.map().clone(),
    });
    publishers.map.send_replace(Arc::clone(&snapshot));
    snapshot
}

/// One scan through SLAM; `None` for a scan SLAM cannot use (no truth in mapping-only mode, a
/// gap in odometry), which is skipped.
fn update(
    engine: &mut Engine,
    job: &SlamJob,
    dropped: u64,
    publishers: &Publishers,
) -> Option<SlamResult> {
    let started = Instant::now();
    let truth = (!job.truth.is_empty()).then_some(job.truth.as_slice());
    let estimate = engine.slam.process(&job.scan, &job.odometry, truth).ok()?;
    let update_ms = started.elapsed().as_secs_f64() * 1e3;
    engine.pose = estimate.pose;
    if engine.global && engine.slam.n_eff() > 0.5 * engine.slam.particles().len() as f64 {
        engine.global = false;
    }
    let map = if engine.mode.updates_map() {
        engine.version += 1;
        publish_map(engine, publishers)
    } else {
        publishers.map.borrow().clone()
    };
    let particles: Vec<[f32; 4]> = engine
        .slam
        .particles()
        .iter()
        .map(|p| {
            [
                p.pose.x as f32,
                p.pose.y as f32,
                p.pose.theta as f32,
                p.log_weight.exp() as f32,
            ]
        })
        .collect();
    let count = particles.len();
    publishers.particles.send_replace(Arc::new(particles));
    Some(SlamResult {
        estimate,
        map,
        n_eff: engine.slam.n_eff(),
        particles: count,
        update_ms,
        mode: engine.mode,
        dropped,
        global: engine.global,
    })
}

impl Drop for SlamWorker {
    fn drop(&mut self) {
        if let Ok(mut slot) = self.slot.0.lock() {
            slot.stop = true;
            self.slot.1.notify_one();
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flood_of_localization_requests_leaves_one_waiting() {
        let mut queue = Vec::new();
        for k in 0..3000 {
            let command = if k % 2 == 0 {
                SlamCommand::Global
            } else {
                SlamCommand::InitialPose(Pose2::new(f64::from(k), 0.0, 0.0))
            };
            assert_eq!(enqueue(&mut queue, [command]), Ok(()));
        }
        assert_eq!(queue.len(), 1);
        assert!(matches!(queue[0], SlamCommand::InitialPose(p) if p.x == 2999.0));
    }

    #[test]
    fn other_changes_wait_in_order_up_to_the_bound_then_are_refused_whole() {
        let mut queue = Vec::new();
        for _ in 0..MAX_QUEUED_COMMANDS - 1 {
            assert_eq!(enqueue(&mut queue, [SlamCommand::Reset]), Ok(()));
        }
        let pair = [
            SlamCommand::SetMode(SlamMode::Full, None),
            SlamCommand::Reset,
        ];
        assert_eq!(enqueue(&mut queue, pair), Err(SlamBusy));
        assert_eq!(
            queue.len(),
            MAX_QUEUED_COMMANDS - 1,
            "none of the pair queued"
        );
        assert_eq!(enqueue(&mut queue, [SlamCommand::Global]), Ok(()));
        assert_eq!(enqueue(&mut queue, [SlamCommand::Reset]), Err(SlamBusy));
        assert!(matches!(queue.last(), Some(SlamCommand::Global)));
    }
}
