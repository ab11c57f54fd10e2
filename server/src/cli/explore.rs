//! `botlab explore [WORLD]`: a whole frontier exploration, headless, on the simulated robot —
//! the same runtime `serve` runs, without the server — and how it went: final state, coverage
//! of the world's reachable free space, simulated time, distance driven, return error and
//! frontier detection time.

use crate::config::RobotConfig;
use crate::files::{read_world, write_atomically};
use crate::runtime::state::{NavStatus, PoseDto, Status};
use crate::runtime::{Request, Runtime};
use crate::sim_link::SimLink;
use anyhow::{ensure, Context, Result};
use robot_core::exploration::{ExplorationState, FrontierCost};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Serialize)]
struct Report {
    world: String,
    seed: u64,
    frontier_cost: FrontierCost,
    state: String,
    coverage: f64,
    sim_s: f64,
    path_m: f64,
    return_error_m: f64,
    /// How far SLAM's final pose is from the truth: its share of the return error.
    slam_error_m: f64,
    contacts: u64,
    /// Scans SLAM skipped because it was still busy: the machine did not keep up.
    scans_dropped: u64,
    frontier_ms: Option<crate::runtime::state::TimingDto>,
    reason: Option<String>,
}

/// The `--frontier-cost` choices.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum CostArg {
    PathDistance,
    StraightLine,
}

/// `botlab explore`'s arguments.
#[derive(clap::Args, Debug)]
pub struct ExploreCli {
    /// The world: `maze`, `convex`, `warehouse` or a `.world` file.
    #[arg(default_value = "maze")]
    world: String,
    /// Seed of the simulator's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulated time per wall second.
    #[arg(long, default_value_t = 10.0)]
    speed: f64,
    /// Give up after this much simulated time, s.
    #[arg(long = "time-limit", default_value_t = 600.0)]
    time_limit_s: f64,
    /// Print one JSON object instead of the line.
    #[arg(long)]
    json: bool,
    /// Print each transition, navigation change and contact as it happens (to stderr).
    #[arg(long)]
    trace: bool,
    /// How frontiers are weighed: `path-distance` (botlab's) or `straight-line` (explore_lite's,
    /// the baseline).
    #[arg(long = "frontier-cost", value_enum, default_value_t = CostArg::PathDistance)]
    frontier_cost: CostArg,
    /// Save the final map here: PNG if the name ends in `.png`, else the course's `.map`.
    #[arg(long = "save-map")]
    save_map: Option<PathBuf>,
}

/// Runs one exploration; `Ok(false)` unless it completed.
pub fn run(cli: ExploreCli) -> Result<bool> {
    let ExploreCli {
        world: world_spec,
        seed,
        speed,
        time_limit_s,
        json,
        trace,
        frontier_cost,
        save_map,
    } = cli;
    ensure!(
        speed.is_finite() && (0.1..=100.0).contains(&speed),
        "--speed must be between 0.1 and 100"
    );
    ensure!(
        time_limit_s.is_finite() && time_limit_s > 0.0,
        "--time-limit must be a positive number of seconds"
    );
    let world = read_world(&world_spec)?;
    let mut config = RobotConfig::default();
    config.sim.seed = seed;
    let config_cost = match frontier_cost {
        CostArg::PathDistance => FrontierCost::PathDistance,
        CostArg::StraightLine => FrontierCost::StraightLine,
    };
    config.runtime.exploration.frontiers.cost = config_cost;
    config.firmware.calibration = config.sim.calibrated_firmware().calibration;
    config.validate()?;
    let start = world.start;
    let link = SimLink::start(world, config.geometry(), config.sim, config.firmware, speed);
    let runtime = Runtime::start(Box::new(link), config.runtime.clone(), &config.firmware)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let status = rt.block_on(async {
        // SLAM's first scans, then go.
        tokio::time::sleep(Duration::from_secs_f64(1.0 / speed)).await;
        runtime
            .request(Request::ExplorationStart)
            .await
            .map_err(|e| anyhow::anyhow!(e.message))?;
        let mut tracer = Tracer::default();
        loop {
            tokio::time::sleep(Duration::from_millis(if trace { 10 } else { 100 })).await;
            let s = runtime.streams.status.borrow().clone();
            if trace {
                tracer.print_changes(&s, &runtime.streams.path.borrow());
            }
            let done = s.exploration.state.is_some_and(ExplorationState::is_final);
            if done || s.time_s > time_limit_s {
                runtime.shutdown().await;
                return anyhow::Ok(s);
            }
        }
    })?;
    let map = runtime.streams.map.borrow().grid.clone();
    let truth = status.truth.context("the simulator reports no truth")?;
    let e = &status.exploration;
    let report = Report {
        world: world_spec,
        seed,
        frontier_cost: config_cost,
        state: e.state.map_or("NONE", ExplorationState::name).into(),
        coverage: e.coverage.context("the simulator reports no coverage")?,
        sim_s: e.elapsed_s,
        path_m: status.truth_distance_m.unwrap_or(0.0),
        return_error_m: (truth.x - start.x).hypot(truth.y - start.y),
        slam_error_m: (truth.x - status.pose.x).hypot(truth.y - status.pose.y),
        contacts: status.contacts.unwrap_or(0),
        scans_dropped: status.slam.scans_dropped,
        frontier_ms: e.frontier_ms,
        reason: e.reason.clone(),
    };
    let completed = e.state == Some(ExplorationState::CompletedExploration);
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{} (seed {}): {} after {:.1} s simulated, coverage {:.3}, driven {:.2} m, home within {:.3} m (SLAM off by {:.3} m), {} contacts, {} scans dropped; frontier detection {}",
            report.world,
            seed,
            report.state,
            report.sim_s,
            report.coverage,
            report.path_m,
            report.return_error_m,
            report.slam_error_m,
            report.contacts,
            report.scans_dropped,
            report.frontier_ms.map_or("—".into(), |t| format!("mean {:.2} ms, max {:.2} ms", t.mean, t.max)),
        );
        if let Some(r) = &report.reason {
            println!("  last transition: {r}");
        }
    }
    // After the report, so a map that cannot be written does not lose the run's outcome.
    if let Some(path) = &save_map {
        let bytes = if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("png"))
        {
            map.to_png()?
        } else {
            map.to_map_string().into_bytes()
        };
        write_atomically(path, &bytes)?;
    }
    Ok(completed)
}

/// What `--trace` last printed, to print only changes.
#[derive(Default)]
struct Tracer {
    reason: Option<String>,
    navigation: NavStatus,
    contacts: u64,
    blacklisted: usize,
}

impl Tracer {
    fn print_changes(&mut self, s: &Status, path: &[PoseDto]) {
        let truth = s.truth.unwrap_or_default();
        let at = format!(
            "{:7.2} s  truth ({:.3}, {:.3}, {:+.2})  slam ({:.3}, {:.3}, {:+.2})",
            s.time_s, truth.x, truth.y, truth.theta, s.pose.x, s.pose.y, s.pose.theta
        );
        let e = &s.exploration;
        if e.reason != self.reason {
            self.reason.clone_from(&e.reason);
            eprintln!(
                "{at}  {}: {}",
                e.state.map_or("NONE", ExplorationState::name),
                e.reason.as_deref().unwrap_or("")
            );
        }
        // The goal and the state, not the distance left.
        let mut navigation = s.navigation.clone();
        if let NavStatus::Following { remaining_m, .. } = &mut navigation {
            *remaining_m = 0.0;
        }
        if navigation != self.navigation {
            let waypoints: Vec<String> = path
                .iter()
                .map(|p| format!("({:.2}, {:.2})", p.x, p.y))
                .collect();
            eprintln!(
                "{at}  navigation {} by {}",
                serde_json::to_string(&s.navigation).unwrap_or_default(),
                waypoints.join(" ")
            );
            self.navigation = navigation;
        }
        if let Some(b) = e
            .blacklist
            .get(self.blacklisted..)
            .and_then(|new| new.first())
        {
            eprintln!(
                "{at}  gave up on the frontier goal ({:.2}, {:.2})",
                b.x, b.y
            );
            self.blacklisted = e.blacklist.len();
        }
        let contacts = s.contacts.unwrap_or(0);
        if contacts > self.contacts {
            eprintln!("{at}  contact ({contacts} so far)");
            self.contacts = contacts;
        }
    }
}
