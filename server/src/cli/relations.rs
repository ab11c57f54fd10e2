//! `botlab relations LOG RELATIONS`: full SLAM over a CARMEN log, scored with the Freiburg
//! benchmark's relations metric.

use super::slam::{grid_around, load_log, replay, ReplayCli, Speed};
use crate::files::read_text;
use anyhow::{bail, Context, Result};
use robot_core::eval::{parse_relations, relations_error, Summary};
use robot_core::logs::LcmChannels;
use robot_core::slam::prepare::{TruthFrame, TruthOffsetChoice, TruthTiming};
use robot_core::slam::{Preparation, SlamConfig, SlamMode};
use serde::Serialize;
use std::path::PathBuf;

/// Without a SLAM config file, estimates are refined by scan matching within this window:
/// on the benchmark's SICK logs the filter's plain mean lags and jumps in corridors (see
/// `SlamConfig::refine_window_m`).
const BENCHMARK_REFINE_WINDOW_M: f64 = 0.05;

/// `botlab relations`'s arguments. Without `--slam-config`, estimates are refined by scan
/// matching (`refine_window_m = 0.05`).
#[derive(clap::Args, Debug)]
pub struct RelationsCli {
    /// The CARMEN log (optionally .gz).
    log: PathBuf,
    /// The relations file.
    relations: PathBuf,
    #[command(flatten)]
    replay: ReplayCli,
}

#[derive(Serialize)]
struct MeanStd {
    mean: f64,
    std: f64,
}

impl From<Summary> for MeanStd {
    fn from(s: Summary) -> Self {
        Self {
            mean: s.mean,
            std: s.std,
        }
    }
}

#[derive(Serialize)]
struct Report {
    relations: usize,
    unmatched: usize,
    loops_closed: usize,
    map_conflicts: usize,
    scan_latency_s: f64,
    trans_m: MeanStd,
    rot_deg: MeanStd,
    #[serde(flatten)]
    speed: Speed,
}

/// Runs `botlab relations`.
pub fn run(args: RelationsCli) -> Result<bool> {
    let (log_path, relations_path) = (&args.log, &args.relations);
    let relations = parse_relations(&read_text(relations_path)?)
        .with_context(|| format!("{}: invalid relations", relations_path.display()))?;
    if relations.is_empty() {
        bail!("{}: no relations", relations_path.display());
    }
    let loaded = load_log(
        log_path,
        LcmChannels {
            truth: None,
            baseline: None,
            ..LcmChannels::default()
        },
        &Preparation {
            scan_latency: args.replay.scan_latency,
            truth_timing: TruthTiming::Stamps,
            truth_offset: TruthOffsetChoice::None,
            truth_frame: TruthFrame::Start,
        },
    )?;
    let log = &loaded.prepared.log;
    let config = args.replay.slam_config(SlamConfig {
        refine_window_m: Some(BENCHMARK_REFINE_WINDOW_M),
        ..SlamConfig::default()
    })?;
    let map = grid_around(
        &log.odometry,
        f64::from(config.mapper.max_range_m) + 1.0,
        0.05,
    )?;
    let result = replay(
        &loaded,
        SlamMode::Full,
        config,
        map,
        loaded.prepared.start(),
    );
    args.replay.write_poses(&result.replay.estimates)?;
    let error = relations_error(&result.replay.estimates, &relations).with_context(|| {
        format!(
            "no relation of {} matches a scan of {}",
            relations_path.display(),
            log_path.display()
        )
    })?;
    let report = Report {
        relations: error.used,
        unmatched: error.unmatched,
        loops_closed: result.replay.closures,
        map_conflicts: result.replay.map_conflicts,
        scan_latency_s: loaded.prepared.scan_latency_s,
        trans_m: error.translation_m.into(),
        rot_deg: error.rotation_deg.into(),
        speed: result.speed,
    };
    if args.replay.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{} loops closed, {} scans against a disagreeing map; {} relations ({} unmatched): translation {:.4} ± {:.4} m, rotation {:.3} ± {:.3}°",
            report.loops_closed,
            report.map_conflicts,
            report.relations,
            report.unmatched,
            report.trans_m.mean,
            report.trans_m.std,
            report.rot_deg.mean,
            report.rot_deg.std
        );
        println!(
            "scans {:.0} ms behind the odometry; wall {:.1} s (the log's preparation included) for {:.1} s of data: {:.1}× real time",
            report.scan_latency_s * 1e3,
            report.speed.wall_s,
            report.speed.data_s,
            report.speed.realtime_factor
        );
    }
    Ok(true)
}
