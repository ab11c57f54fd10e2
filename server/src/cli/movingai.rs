//! `botlab movingai MAP SCEN`: optimal-length check and timing on a Moving AI benchmark.

use crate::files::read_text;
use anyhow::{bail, Context, Result};
use robot_core::eval::Summary;
use robot_core::planning::{movingai, Planner};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// `botlab movingai`'s arguments.
#[derive(clap::Args, Debug)]
pub struct MovingaiCli {
    /// The `.map` grid.
    map: PathBuf,
    /// The `.scen` scenarios.
    scen: PathBuf,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

/// Relative length error above which a scenario counts as a mismatch.
const TOLERANCE: f64 = 1e-4;

#[derive(Serialize)]
struct Report {
    map: String,
    scenarios: usize,
    /// Scenarios whose length is off by more than the tolerance, or that found no path.
    mismatches: usize,
    /// Scenarios that found no path.
    failures: usize,
    /// Over the scenarios that found a path.
    max_rel_error: f64,
    mean_us: f64,
    median_us: f64,
    max_us: f64,
}

/// Runs the scenarios and prints the summary; `Ok(false)` on a mismatch.
pub fn run(cli: MovingaiCli) -> Result<bool> {
    let MovingaiCli { map, scen, json } = cli;
    let grid = movingai::parse_map(&read_text(&map)?)
        .with_context(|| format!("{}: invalid Moving AI map", map.display()))?;
    let scenarios = movingai::parse_scenarios(&read_text(&scen)?, &grid)
        .with_context(|| format!("{}: invalid scenario file", scen.display()))?;
    if scenarios.is_empty() {
        bail!("{}: no scenarios", scen.display());
    }
    let mut planner = Planner::new(
        &grid,
        &movingai::benchmark_robot(),
        movingai::benchmark_config(),
    )?;
    let mut times_us = Vec::with_capacity(scenarios.len());
    let (mut mismatches, mut failures, mut max_rel_error) = (0, 0, 0.0f64);
    for (i, s) in scenarios.iter().enumerate() {
        let (start, goal) = (s.start_point(&grid), s.goal_point(&grid));
        let started = Instant::now();
        let result = planner.plan(start, goal);
        times_us.push(started.elapsed().as_secs_f64() * 1e6);
        match result {
            Ok(path) => {
                let rel_error =
                    (path.grid_length_m - s.optimal_length).abs() / s.optimal_length.max(1.0);
                mismatches += usize::from(rel_error > TOLERANCE);
                max_rel_error = max_rel_error.max(rel_error);
            }
            Err(e) => {
                eprintln!("scenario {} of {}: {e}", i + 1, scen.display());
                mismatches += 1;
                failures += 1;
            }
        }
    }
    let times = Summary::of(&times_us);
    let report = Report {
        map: map
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned()),
        scenarios: scenarios.len(),
        mismatches,
        failures,
        max_rel_error,
        mean_us: times.map_or(0.0, |t| t.mean),
        median_us: times.map_or(0.0, |t| t.median),
        max_us: times.map_or(0.0, |t| t.max),
    };
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{}: {} scenarios, {} mismatches, max relative error {:.2e}; µs per query mean {:.1} median {:.1} max {:.1}",
            report.map, report.scenarios, report.mismatches, report.max_rel_error, report.mean_us, report.median_us, report.max_us
        );
    }
    Ok(mismatches == 0)
}
