//! `botlab astar-test DIR`: the course's A* suite, judged as its `astar_test` judges it, with
//! the timing table of the BotLab report (Table IX).

use crate::files::{read_map, read_text};
use anyhow::{bail, Context, Result};
use robot_core::eval::Summary;
use robot_core::planning::course_suite::{self, COURSE_ROBOT_RADIUS_M};
use robot_core::planning::{Planner, PlannerConfig};
use robot_core::robot::RobotGeometry;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// `botlab astar-test`'s arguments.
#[derive(clap::Args, Debug)]
pub struct AstarTestCli {
    /// The suite directory.
    dir: PathBuf,
    /// Plan every case this many times for the timing table.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    repeats: u32,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

/// The results of one grid of the suite.
#[derive(Debug, Serialize)]
pub struct GridReport {
    /// The grid's name (`maze` for `maze.map`).
    pub name: String,
    /// Cases in its poses file.
    pub cases: usize,
    /// Cases judged as expected.
    pub passed: usize,
    /// Timing of the planning calls that returned a path, µs.
    pub success_us: Option<Summary>,
    /// Timing of the planning calls that returned an error, µs.
    pub fail_us: Option<Summary>,
    /// The smallest clearance along any returned path, metres (capped at 1 m).
    pub min_clearance_m: Option<f64>,
    /// Time to prepare the planner for the map (distances, costs, components), µs.
    pub setup_us: f64,
}

#[derive(Serialize)]
struct Report {
    grids: Vec<GridReport>,
}

/// The `NAME.map` / `NAME_poses.txt` pairs of a suite directory, sorted by name.
pub fn suite_grids(dir: &Path) -> Result<Vec<(String, PathBuf, PathBuf)>> {
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?;
    let mut grids = Vec::new();
    for entry in entries {
        let path = entry
            .with_context(|| format!("cannot read {}", dir.display()))?
            .path();
        let Some(name) = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix("_poses.txt"))
        else {
            continue;
        };
        let map = dir.join(format!("{name}.map"));
        if !map.is_file() {
            bail!("{} has no {}", path.display(), map.display());
        }
        grids.push((name.to_owned(), map, path));
    }
    if grids.is_empty() {
        bail!("{} holds no NAME_poses.txt files", dir.display());
    }
    grids.sort();
    Ok(grids)
}

/// Runs one grid of the suite `repeats` times.
pub fn run_grid(name: &str, map: &Path, poses: &Path, repeats: u32) -> Result<GridReport> {
    let grid = read_map(map)?;
    let text = read_text(poses)?;
    let cases = course_suite::parse_poses(&text)
        .with_context(|| format!("{}: invalid poses", poses.display()))?;
    let started = Instant::now();
    // The MBot plans; the course's rule (its own radius) judges.
    let mut planner = Planner::new(&grid, &RobotGeometry::default(), PlannerConfig::default())?;
    let setup_us = started.elapsed().as_secs_f64() * 1e6;
    let (mut success_us, mut fail_us) = (Vec::new(), Vec::new());
    let mut passed = 0;
    let mut min_clearance: Option<f64> = None;
    for case in &cases {
        let mut outcome = None;
        for _ in 0..repeats {
            let started = Instant::now();
            let result = planner.plan(case.start, case.goal);
            let micros = started.elapsed().as_secs_f64() * 1e6;
            if result.is_ok() {
                success_us.push(micros);
            } else {
                fail_us.push(micros);
            }
            outcome = Some(result);
        }
        let waypoints = match outcome {
            Some(Ok(path)) => path.waypoints,
            _ => Vec::new(),
        };
        let verdict = course_suite::judge(&grid, case.goal, &waypoints, COURSE_ROBOT_RADIUS_M);
        passed += usize::from(verdict.passes(case));
        if waypoints.len() > 1 {
            let clearance = course_suite::min_clearance_m(&grid, &waypoints, 1.0);
            min_clearance = Some(min_clearance.map_or(clearance, |c| c.min(clearance)));
        }
    }
    Ok(GridReport {
        name: name.to_owned(),
        cases: cases.len(),
        passed,
        success_us: Summary::of(&success_us),
        fail_us: Summary::of(&fail_us),
        min_clearance_m: min_clearance,
        setup_us,
    })
}

/// Runs the suite and prints the table (or JSON); `Ok(false)` when a case failed.
pub fn run(cli: AstarTestCli) -> Result<bool> {
    let AstarTestCli { dir, repeats, json } = cli;
    let mut grids = Vec::new();
    for (name, map, poses) in suite_grids(&dir)? {
        grids.push(run_grid(&name, &map, &poses, repeats)?);
    }
    let all_passed = grids.iter().all(|g| g.passed == g.cases);
    if json {
        println!("{}", serde_json::to_string(&Report { grids })?);
    } else {
        print_table(&grids, repeats);
    }
    Ok(all_passed)
}

fn print_table(grids: &[GridReport], repeats: u32) {
    println!("A* suite, {repeats} run(s) per case, times in µs");
    println!(
        "{:<8} {:>6}  {:<44}  {:<44}  {:>9} {:>9}",
        "grid",
        "passed",
        "successful: n min mean median max std",
        "failed: n min mean median max std",
        "clear m",
        "setup µs"
    );
    let cell = |s: &Option<Summary>| match s {
        Some(s) => format!(
            "{:>4} {:>7.1} {:>7.1} {:>7.1} {:>7.1} {:>7.1}",
            s.n, s.min, s.mean, s.median, s.max, s.std
        ),
        None => format!("{:>4} {:>7}", 0, "-"),
    };
    for g in grids {
        println!(
            "{:<8} {:>3}/{:<2}  {:<44}  {:<44}  {:>9} {:>9.0}",
            g.name,
            g.passed,
            g.cases,
            cell(&g.success_us),
            cell(&g.fail_us),
            g.min_clearance_m
                .map_or("-".to_owned(), |c| format!("{c:.4}")),
            g.setup_us
        );
    }
}
