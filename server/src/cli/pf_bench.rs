//! `botlab pf-bench`: the time of one full particle filter update (action model, sensor model,
//! resampling) on a real scan and map, per particle count (the BotLab report's Table VII).

use super::slam::load_log;
use crate::files::read_map;
use anyhow::{bail, Context, Result};
use robot_core::eval::Summary;
use robot_core::localization::{LikelihoodField, OdometryModel, ParticleFilter, PreparedScan};
use robot_core::logs::LcmChannels;
use robot_core::scan::pose_at;
use robot_core::slam::prepare::{ScanLatencyChoice, TruthFrame, TruthOffsetChoice, TruthTiming};
use robot_core::slam::{Preparation, SlamConfig};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// `botlab pf-bench`'s arguments.
#[derive(clap::Args, Debug)]
pub struct PfBenchCli {
    /// Particle counts, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "100,500,1000,4000,5000,10000",
        value_parser = clap::value_parser!(u32).range(1..=1_000_000)
    )]
    particles: Vec<u32>,
    /// Worker threads for the sensor model.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=256))]
    threads: u32,
    /// The log to take the scan from.
    #[arg(
        long,
        default_value = "tests/data/lcm/sweep_drive_square_10mx10m_5cm.log"
    )]
    log: PathBuf,
    /// The map to score on.
    #[arg(
        long,
        default_value = "tests/data/lcm/sweep_drive_square_10mx10m_5cm.map"
    )]
    map: PathBuf,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

/// Updates timed per particle count.
const ITERATIONS: usize = 30;

#[derive(Serialize)]
struct Row {
    particles: usize,
    threads: usize,
    mean_ms: f64,
    median_ms: f64,
}

#[derive(Serialize)]
struct Report {
    beams: usize,
    results: Vec<Row>,
}

/// Runs the benchmark on the middle scan of `--log` against `--map`.
pub fn run(cli: PfBenchCli) -> Result<bool> {
    let (log_path, map_path, json) = (&cli.log, &cli.map, cli.json);
    let threads = cli.threads as usize;
    let how = Preparation {
        scan_latency: ScanLatencyChoice::Seconds(0.0),
        truth_timing: TruthTiming::Odometry,
        truth_offset: TruthOffsetChoice::None,
        truth_frame: TruthFrame::Logged,
    };
    let log = load_log(log_path, LcmChannels::default(), &how)?
        .prepared
        .log;
    let map = read_map(map_path)?;
    if log.scans.len() < 2 {
        bail!(
            "{}: pf-bench needs two scans, the log has {}",
            log_path.display(),
            log.scans.len()
        );
    }
    let index = log.scans.len() / 2;
    let (previous, scan) = (&log.scans[index - 1], &log.scans[index]);
    let (t0, t1) = (previous.time_span_us().1, scan.time_span_us().1);
    let (Some(from), Some(to)) = (pose_at(&log.odometry, t0), pose_at(&log.odometry, t1)) else {
        bail!("{}: no odometry around scan {index}", log_path.display());
    };
    let start = pose_at(&log.truth, t0).unwrap_or(from);
    let config = SlamConfig::default();
    let c = &config.sensor;
    let prepared = PreparedScan::new(
        scan,
        t1,
        |t| pose_at(&log.odometry, t),
        c.beam_stride,
        c.max_range_m,
    );
    let field = LikelihoodField::new(&map, config.sensor.clone());
    let motion = OdometryModel::new(config.motion.clone());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot start the worker threads")?;
    let mut results = Vec::new();
    for particles in cli.particles.iter().map(|&n| n as usize) {
        let mut filter = ParticleFilter::new(robot_core::localization::ParticleFilterConfig {
            particles,
            parallel: threads > 1,
            // Resample every update, as the report's timing did.
            resample_below_fraction: 1.1,
            ..config.filter.clone()
        });
        filter.initialize_at(start);
        let mut times_ms = Vec::with_capacity(ITERATIONS);
        pool.install(|| {
            for _ in 0..ITERATIONS {
                let started = Instant::now();
                std::hint::black_box(filter.update(from, to, &prepared, &motion, &field));
                times_ms.push(started.elapsed().as_secs_f64() * 1e3);
            }
        });
        let s = Summary::of(&times_ms).context("no timings")?;
        results.push(Row {
            particles,
            threads,
            mean_ms: s.mean,
            median_ms: s.median,
        });
    }
    let report = Report {
        beams: prepared.rays.len(),
        results,
    };
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("particle filter update, {} beams scored, {threads} thread(s), {ITERATIONS} updates each", report.beams);
        println!("{:>10} {:>10} {:>10}", "particles", "mean ms", "median ms");
        for r in &report.results {
            println!(
                "{:>10} {:>10.3} {:>10.3}",
                r.particles, r.mean_ms, r.median_ms
            );
        }
    }
    Ok(true)
}
