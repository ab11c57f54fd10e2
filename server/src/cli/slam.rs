//! `botlab slam LOG`: replays a log through SLAM in one of the course's modes and measures the
//! poses against the log's ground truth (the BotLab report's Table VIII).

use crate::files::{read_bytes, read_map, read_text, write_atomically};
use anyhow::{bail, Context, Result};
use robot_core::eval::{
    map_agreement, trajectory_error, MapAgreement, TrajectoryError, TruthOffset,
};
use robot_core::geometry::Pose2;
use robot_core::grid::OccupancyGrid;
use robot_core::localization::SensorModelKind;
use robot_core::logs::{read_log, LcmChannels};
use robot_core::scan::{reframe, StampedPose};
use robot_core::slam::prepare::{
    Note, ScanLatencyChoice, TruthFrame, TruthOffsetChoice, TruthTiming,
};
use robot_core::slam::{self, Preparation, PreparedLog, SlamConfig, SlamMode, Start};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `botlab slam` and `botlab relations` both take.
#[derive(clap::Args, Debug)]
pub struct ReplayCli {
    /// Number of particles.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    pub particles: Option<u32>,
    /// SLAM parameters (TOML, the `[runtime.slam]` table's fields; missing ones default).
    #[arg(long)]
    pub slam_config: Option<PathBuf>,
    /// How long after they were measured the scans are stamped, relative to the odometry:
    /// "auto" estimates it from the log's turns, or give seconds (0 keeps the clocks).
    #[arg(long, default_value = "auto")]
    pub scan_latency: ScanLatencyChoice,
    /// Write the poses here (`time_us x y theta` lines).
    #[arg(long)]
    pub out_poses: Option<PathBuf>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

impl ReplayCli {
    /// SLAM's parameters: `--slam-config`'s (or `default` without one) with `--particles`,
    /// checked.
    pub fn slam_config(&self, default: SlamConfig) -> Result<SlamConfig> {
        let mut config = match &self.slam_config {
            Some(path) => load_slam_config(Some(path))?,
            None => default,
        };
        if let Some(n) = self.particles {
            config.filter.particles = n as usize;
        }
        config.validate()?;
        Ok(config)
    }

    /// Writes the poses to `--out-poses`, if given.
    pub fn write_poses(&self, poses: &[StampedPose]) -> Result<()> {
        match &self.out_poses {
            Some(path) => write_poses(path, poses),
            None => Ok(()),
        }
    }
}

/// SLAM modes on the command line.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Mode {
    Full,
    MappingOnly,
    LocalizationOnly,
    ActionOnly,
}

impl From<Mode> for SlamMode {
    fn from(m: Mode) -> Self {
        match m {
            Mode::Full => SlamMode::Full,
            Mode::MappingOnly => SlamMode::MappingOnly,
            Mode::LocalizationOnly => SlamMode::LocalizationOnly,
            Mode::ActionOnly => SlamMode::ActionOnly,
        }
    }
}

/// Sensor models on the command line.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Sensor {
    LikelihoodField,
    Endpoint,
}

impl From<Sensor> for SensorModelKind {
    fn from(s: Sensor) -> Self {
        match s {
            Sensor::LikelihoodField => SensorModelKind::LikelihoodField,
            Sensor::Endpoint => SensorModelKind::Endpoint,
        }
    }
}

/// `botlab slam`'s arguments.
#[derive(clap::Args, Debug)]
pub struct SlamCli {
    /// The log (LCM event log or CARMEN, optionally .gz).
    log: PathBuf,
    /// The SLAM mode.
    #[arg(long, value_enum, default_value_t = Mode::Full)]
    mode: Mode,
    /// The map to localize on (localization-only).
    #[arg(long)]
    map: Option<PathBuf>,
    /// The LCM channel of ground-truth poses ("none" for none).
    #[arg(long, default_value = "TRUE_POSE")]
    truth: String,
    /// The LCM channel of another estimator's poses, scored against the truth beside ours
    /// (the course logs' staff SLAM; "none" for none).
    #[arg(long, default_value = "SLAM_POSE")]
    baseline: String,
    /// The sensor model.
    #[arg(long, value_enum, default_value_t = Sensor::LikelihoodField)]
    sensor: Sensor,
    /// Write the map here (.map, and .png beside it).
    #[arg(long)]
    out_map: Option<PathBuf>,
    /// Localize globally on --map (particles over all free space) instead of starting at
    /// the truth.
    #[arg(long)]
    global: bool,
    /// Compare the built map with this one (occupied-cell precision, recall, F1).
    #[arg(long)]
    compare_map: Option<PathBuf>,
    /// How the ground truth's stamps are taken: re-timed on the odometry's clock, spread at
    /// a constant rate, or as logged.
    #[arg(long, value_enum, default_value_t = TimingArg::Odometry)]
    truth_timing: TimingArg,
    /// Where the truth's tracked point sits on the robot: "auto" fits the robot's centre of
    /// rotation from the truth's and the odometry's turns (the truth is used as logged when
    /// the robot never turns), "none" takes the truth as the centre, or give X,Y (metres,
    /// the centre in the truth's frame).
    #[arg(long, default_value = "auto")]
    truth_offset: TruthOffsetChoice,
    /// The frame the poses are measured in: the robot's start, or the truth's own.
    #[arg(long, value_enum, default_value_t = FrameArg::Start)]
    truth_frame: FrameArg,
    #[command(flatten)]
    replay: ReplayCli,
}

/// How the ground truth's stamps are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum TimingArg {
    /// Each run of the truth's motion timed by the same run of the odometry (falls back to
    /// the constant rate when the runs do not pair up).
    Odometry,
    /// Spread evenly between the first and the last stamp.
    ConstantRate,
    /// As logged.
    Stamps,
}

impl From<TimingArg> for TruthTiming {
    fn from(t: TimingArg) -> Self {
        match t {
            TimingArg::Odometry => TruthTiming::Odometry,
            TimingArg::ConstantRate => TruthTiming::ConstantRate,
            TimingArg::Stamps => TruthTiming::Stamps,
        }
    }
}

/// The frame the poses are measured in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum FrameArg {
    /// The truth's own frame: SLAM starts at the truth's pose, the baseline is moved there.
    Logged,
    /// The frame of the robot's start, where SLAM and the baseline start at the origin: the
    /// truth re-expressed to start there (the frame of a map the log's own SLAM built).
    Start,
}

impl From<FrameArg> for TruthFrame {
    fn from(f: FrameArg) -> Self {
        match f {
            FrameArg::Logged => TruthFrame::Logged,
            FrameArg::Start => TruthFrame::Start,
        }
    }
}

/// A log read and prepared for replay.
pub struct LoadedLog {
    /// The log as SLAM replays it.
    pub prepared: PreparedLog,
    /// Time spent preparing it (the scan latency's estimate, mostly), seconds.
    pub prepare_wall_s: f64,
}

/// What a note of the preparation says, in the command's words.
fn describe(note: &Note) -> String {
    let fitted = |fit: &TruthOffset| {
        format!(
            "({:.4}, {:.4}) m in the truth's frame (fitted over {} turns; odometry scale {:.4})",
            fit.offset_m.x, fit.offset_m.y, fit.turns, fit.odometry_scale
        )
    };
    match note {
        Note::Log(warning) => warning.clone(),
        Note::LatencyEstimated(e) => format!(
            "scans stamped {:.0} ms after the odometry (from {} turning scan pairs: mean turn disagreement {:.2}° there, {:.2}° at 0 ms; --scan-latency 0 keeps the clocks)",
            e.latency_s * 1e3,
            e.pairs,
            e.residual_rad.to_degrees(),
            e.residual_at_zero_rad.to_degrees()
        ),
        Note::LatencyNotEstimated(e) => format!("scan latency not estimated, taken as 0: {e}"),
        Note::TruthNotPaired(e) => e.to_string(),
        Note::TruthRetimed {
            by_odometry,
            moved_us,
        } => format!(
            "ground truth re-timed {} (stamps moved by up to {:.3} s; --truth-timing stamps keeps them)",
            if *by_odometry {
                "on the odometry's clock"
            } else {
                "at its constant rate"
            },
            *moved_us as f64 * 1e-6
        ),
        Note::OffsetNotFitted => {
            "the truth's offset cannot be fitted (too few turns); the truth is used as logged"
                .into()
        }
        Note::OffsetImplausible(fit) => format!(
            "implausible centre of rotation {}; the truth is used as logged",
            fitted(fit)
        ),
        Note::OffsetFitted(fit) => {
            format!("the robot's centre of rotation is at {}", fitted(fit))
        }
    }
}

/// Reads a log (LCM `channels`, or CARMEN) and prepares it as `how` says (robot-core's
/// [`slam::prepare`], what the tests on real logs run), telling on stderr what the preparation
/// did; errors name the file.
pub fn load_log(path: &Path, channels: LcmChannels, how: &Preparation) -> Result<LoadedLog> {
    let bytes = read_bytes(path)?;
    let log = read_log(&bytes, &channels)
        .with_context(|| format!("{}: cannot read log", path.display()))?;
    let started = Instant::now();
    let prepared = slam::prepare(log, how).with_context(|| format!("{}", path.display()))?;
    let prepare_wall_s = started.elapsed().as_secs_f64();
    for note in &prepared.notes {
        eprintln!("{}: {}", path.display(), describe(note));
    }
    Ok(LoadedLog {
        prepared,
        prepare_wall_s,
    })
}

/// The SLAM parameters of a TOML file (every field optional), or the defaults without one.
pub fn load_slam_config(path: Option<&Path>) -> Result<SlamConfig> {
    let Some(path) = path else {
        return Ok(SlamConfig::default());
    };
    let config: SlamConfig = toml::from_str(&read_text(path)?)
        .with_context(|| format!("{}: invalid SLAM configuration", path.display()))?;
    config
        .validate()
        .with_context(|| format!("{}: invalid SLAM configuration", path.display()))?;
    Ok(config)
}

/// Writes one `time_us x y theta` line per pose, atomically.
pub fn write_poses(path: &Path, poses: &[StampedPose]) -> Result<()> {
    let mut text = String::from("# time_us x_m y_m theta_rad\n");
    for p in poses {
        let _ = writeln!(
            text,
            "{} {:.6} {:.6} {:.6}",
            p.time_us, p.pose.x, p.pose.y, p.pose.theta
        );
    }
    Ok(write_atomically(path, text.as_bytes())?)
}

/// An empty grid covering a trajectory plus the lidar's reach around it.
pub fn grid_around(
    trajectory: &[StampedPose],
    reach_m: f64,
    resolution_m: f64,
) -> Result<OccupancyGrid> {
    Ok(OccupancyGrid::around(
        trajectory.iter().map(|p| p.pose.position()),
        reach_m,
        resolution_m,
    )?)
}

/// How fast a replay ran against the time its log spans.
#[derive(Serialize)]
pub struct Speed {
    /// Wall time, the log's preparation included, seconds.
    pub wall_s: f64,
    /// Time the log's scans span, seconds.
    pub data_s: f64,
    /// `data_s / wall_s`.
    pub realtime_factor: f64,
}

/// The outcome of replaying a log, with its timing.
pub struct TimedReplay {
    /// What SLAM produced.
    pub replay: slam::Replay,
    /// How fast.
    pub speed: Speed,
}

/// Runs SLAM over every scan of the log (with loop closure in full mode), timed.
pub fn replay(
    loaded: &LoadedLog,
    mode: SlamMode,
    config: SlamConfig,
    map: OccupancyGrid,
    start: Start,
) -> TimedReplay {
    let started = Instant::now();
    let replay = loaded.prepared.replay(mode, config, map, start);
    let wall_s = started.elapsed().as_secs_f64() + loaded.prepare_wall_s;
    let scans = &loaded.prepared.log.scans;
    let first = scans.first().map_or(0, |s| s.time_span_us().0);
    let last = scans.last().map_or(0, |s| s.time_span_us().1);
    let data_s = last.saturating_sub(first) as f64 * 1e-6;
    TimedReplay {
        replay,
        speed: Speed {
            wall_s,
            data_s,
            realtime_factor: data_s / wall_s.max(1e-9),
        },
    }
}

/// The odometry's trajectory moved to start at `start`, where SLAM starts.
fn dead_reckoned(odometry: &[StampedPose], start: Pose2) -> Vec<StampedPose> {
    let mut moved = odometry.to_vec();
    if let Some(first) = odometry.first() {
        // In the frame whose origin is the first pose seen from `start`, it lies at `start`.
        reframe(&mut moved, first.pose.compose(start.inverse()));
    }
    moved
}

#[derive(Serialize)]
struct Xy {
    x: f64,
    y: f64,
}

#[derive(Serialize)]
struct Rms {
    x: f64,
    y: f64,
    pos: f64,
}

impl From<&TrajectoryError> for Rms {
    fn from(e: &TrajectoryError) -> Self {
        Self {
            x: e.rms_x_m,
            y: e.rms_y_m,
            pos: e.rms_pos_m,
        }
    }
}

/// The error of the log's own estimator, measured like ours.
#[derive(Serialize)]
struct BaselineError {
    channel: String,
    compared: usize,
    rms_m: Rms,
    rms_theta_rad: f64,
}

#[derive(Serialize)]
struct Report {
    mode: &'static str,
    scans: usize,
    skipped: usize,
    loops_closed: usize,
    map_conflicts: usize,
    rms_m: Option<Rms>,
    std_m: Option<Xy>,
    rms_theta_rad: Option<f64>,
    max_pos_m: Option<f64>,
    baseline: Option<BaselineError>,
    map_agreement: Option<MapAgreement>,
    scan_latency_s: f64,
    truth_offset_m: Option<Xy>,
    truth_frame: &'static str,
    #[serde(flatten)]
    speed: Speed,
}

/// Runs `botlab slam`.
pub fn run(args: SlamCli) -> Result<bool> {
    let mode = SlamMode::from(args.mode);
    let channel = |name: &str| (name != "none").then(|| name.to_owned());
    let channels = LcmChannels {
        truth: channel(&args.truth),
        baseline: channel(&args.baseline),
        ..LcmChannels::default()
    };
    if let Some(baseline) = &channels.baseline {
        for (role, name) in [
            ("lidar", Some(&channels.lidar)),
            ("odometry", Some(&channels.odometry)),
            ("truth", channels.truth.as_ref()),
        ] {
            if Some(baseline) == name {
                bail!("--baseline {baseline} is the {role} channel: name another estimator's poses, or none");
            }
        }
    }
    let truth_frame = TruthFrame::from(args.truth_frame);
    let how = Preparation {
        scan_latency: args.replay.scan_latency,
        truth_timing: args.truth_timing.into(),
        truth_offset: args.truth_offset,
        truth_frame,
    };
    let loaded = load_log(&args.log, channels, &how)?;
    let (log, initial) = (&loaded.prepared.log, loaded.prepared.start_pose);
    let mut config = args.replay.slam_config(SlamConfig::default())?;
    config.sensor.kind = args.sensor.into();
    if mode == SlamMode::MappingOnly && log.truth.is_empty() {
        match args.truth.as_str() {
            "none" => bail!("mapping-only needs ground truth: name its channel with --truth"),
            channel => bail!("mapping-only needs ground truth: the log has no {channel} channel"),
        }
    }
    let map = match (&args.map, mode) {
        (Some(path), _) => read_map(path)?,
        (None, SlamMode::LocalizationOnly) => bail!("localization-only needs --map FILE"),
        (None, mode) => {
            // Mapping-only maps at the truth's poses; the other modes must not take even the
            // grid's placement from the truth, so theirs covers the odometry from SLAM's start.
            let dead_reckoning;
            let trajectory = if mode == SlamMode::MappingOnly {
                &log.truth
            } else {
                dead_reckoning = dead_reckoned(&log.odometry, initial);
                &dead_reckoning
            };
            grid_around(trajectory, f64::from(config.mapper.max_range_m) + 1.0, 0.05)?
        }
    };
    if args.global && args.map.is_none() {
        bail!("--global needs --map FILE to localize on");
    }
    if args.global && !matches!(mode, SlamMode::LocalizationOnly | SlamMode::Full) {
        bail!("--global localizes: it needs --mode localization-only or full");
    }
    let start = if args.global {
        Start::Global
    } else {
        loaded.prepared.start()
    };
    let result = replay(&loaded, mode, config, map, start);
    let error = trajectory_error(&result.replay.estimates, &log.truth);
    let baseline = trajectory_error(&log.baseline, &log.truth).map(|e| BaselineError {
        channel: args.baseline.clone(),
        compared: e.compared,
        rms_m: Rms::from(&e),
        rms_theta_rad: e.rms_theta_rad,
    });
    // Agreement within one cell, after the best shift of up to two cells.
    let agreement = match &args.compare_map {
        Some(path) => map_agreement(&result.replay.map, &read_map(path)?, 0.05, 2),
        None => None,
    };
    if let Some(path) = &args.out_map {
        write_map(path, &result.replay.map)?;
    }
    args.replay.write_poses(&result.replay.estimates)?;
    let report = Report {
        mode: mode.name(),
        scans: result.replay.estimates.len(),
        skipped: result.replay.skipped,
        loops_closed: result.replay.closures,
        map_conflicts: result.replay.map_conflicts,
        rms_m: error.as_ref().map(Rms::from),
        std_m: error.map(|e| Xy {
            x: e.std_x_m,
            y: e.std_y_m,
        }),
        rms_theta_rad: error.map(|e| e.rms_theta_rad),
        max_pos_m: error.map(|e| e.max_pos_m),
        baseline,
        map_agreement: agreement,
        scan_latency_s: loaded.prepared.scan_latency_s,
        truth_offset_m: loaded
            .prepared
            .truth_offset_m
            .map(|p| Xy { x: p.x, y: p.y }),
        truth_frame: truth_frame.name(),
        speed: result.speed,
    };
    if args.replay.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_table(&report, error.as_ref());
    }
    Ok(true)
}

fn print_table(r: &Report, error: Option<&TrajectoryError>) {
    println!(
        "mode {}: {} scans ({} skipped, {} against a disagreeing map), {} loops closed",
        r.mode, r.scans, r.skipped, r.map_conflicts, r.loops_closed
    );
    match error {
        Some(e) => {
            println!("error vs truth over {} poses:", e.compared);
            println!(
                "  RMS x {:.4} m   y {:.4} m   position {:.4} m   (max {:.4} m)",
                e.rms_x_m, e.rms_y_m, e.rms_pos_m, e.max_pos_m
            );
            println!("  std x {:.4} m   y {:.4} m", e.std_x_m, e.std_y_m);
            println!(
                "  RMS heading {:.4} rad ({:.2}°)",
                e.rms_theta_rad,
                e.rms_theta_rad.to_degrees()
            );
        }
        None => println!("no ground truth to compare with"),
    }
    if let Some(b) = &r.baseline {
        println!(
            "the log's own {} vs truth over {} poses: RMS position {:.4} m, heading {:.4} rad ({:.2}°)",
            b.channel,
            b.compared,
            b.rms_m.pos,
            b.rms_theta_rad,
            b.rms_theta_rad.to_degrees()
        );
    }
    if let Some(a) = &r.map_agreement {
        println!(
            "map agreement (occupied cells within 5 cm): precision {:.3} recall {:.3} F1 {:.3} at shift ({:.2}, {:.2}) m",
            a.precision, a.recall, a.f1, a.shift_m.0, a.shift_m.1
        );
    }
    println!(
        "scans {:.0} ms behind the odometry; wall {:.2} s (the log's preparation included) for {:.1} s of data: {:.1}× real time",
        r.scan_latency_s * 1e3,
        r.speed.wall_s,
        r.speed.data_s,
        r.speed.realtime_factor
    );
}

/// Writes a map as `.map` and a PNG beside it.
pub fn write_map(path: &Path, map: &OccupancyGrid) -> Result<()> {
    write_atomically(path, map.to_map_string().as_bytes())?;
    Ok(write_atomically(
        &path.with_extension("png"),
        &map.to_png()?,
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_covers_the_odometry_moved_to_slam_s_start() {
        let odometry = [
            StampedPose {
                time_us: 0,
                pose: Pose2::new(5.0, 0.0, 0.0),
            },
            StampedPose {
                time_us: 1,
                pose: Pose2::new(6.0, 0.0, 0.0),
            },
        ];
        let start = Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let moved = dead_reckoned(&odometry, start);
        assert_eq!(moved[0].pose, start);
        let p = moved[1].pose;
        assert!(p.x.abs() < 1e-12 && (p.y - 1.0).abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn a_slam_config_file_sets_its_fields_and_bad_ones_are_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("botlab-slam-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let write = |name: &str, text: &str| {
            let path = dir.join(name);
            std::fs::write(&path, text).expect("written");
            path
        };
        assert_eq!(
            load_slam_config(None).expect("defaults"),
            SlamConfig::default()
        );
        let good = write("good.toml", "close_loops = false\n[motion]\nk2 = 0.01\n");
        let config = load_slam_config(Some(&good)).expect("valid");
        assert!(!config.close_loops);
        assert_eq!(config.motion.k2, 0.01);
        assert_eq!(config.sensor, SlamConfig::default().sensor);
        for (name, text) in [
            ("unknown.toml", "[motion]\nk3 = 1.0\n"),
            ("invalid.toml", "[sensor]\nsigma_hit_m = 0.0\n"),
            ("broken.toml", "[motion\n"),
        ] {
            let err = format!(
                "{:#}",
                load_slam_config(Some(&write(name, text))).expect_err("refused")
            );
            assert!(err.contains(name), "{err}");
        }
        let missing = format!(
            "{:#}",
            load_slam_config(Some(&dir.join("none.toml"))).expect_err("refused")
        );
        assert!(missing.contains("none.toml"), "{missing}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
