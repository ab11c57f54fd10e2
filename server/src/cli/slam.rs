//! `botlab slam LOG`: replays a log through SLAM in one of the course's modes and measures the
//! poses against the log's ground truth (the BotLab report's Table VIII).

use crate::files::{read_bytes, read_map, read_text, write_atomically};
use anyhow::{bail, Context, Result};
use robot_core::eval::{
    fit_truth_offset, map_agreement, trajectory_error, MapAgreement, TrajectoryError,
};
use robot_core::geometry::{Point2, Pose2};
use robot_core::grid::OccupancyGrid;
use robot_core::localization::SensorModelKind;
use robot_core::logs::{read_log, LcmChannels, RobotLog};
use robot_core::scan::{pose_at, reframe, StampedPose};
use robot_core::slam::{self, ScanLatencyConfig, SlamConfig, SlamMode, Start};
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
    pub scan_latency: ScanLatencyArg,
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
    #[arg(long, value_enum, default_value_t = TruthTiming::Odometry)]
    truth_timing: TruthTiming,
    /// Where the truth's tracked point sits on the robot: "auto" fits the robot's centre of
    /// rotation from the truth's and the odometry's turns (the truth is used as logged when
    /// the robot never turns), "none" takes the truth as the centre, or give X,Y (metres,
    /// the centre in the truth's frame).
    #[arg(long, default_value = "auto")]
    truth_offset: TruthOffsetArg,
    /// The frame the poses are measured in: the robot's start, or the truth's own.
    #[arg(long, value_enum, default_value_t = TruthFrame::Start)]
    truth_frame: TruthFrame,
    #[command(flatten)]
    replay: ReplayCli,
}

/// The outcome of replaying a log, with its timing.
pub struct TimedReplay {
    /// What SLAM produced.
    pub replay: slam::Replay,
    /// Time spent in SLAM, seconds.
    pub wall_s: f64,
    /// Time the log's scans span, seconds.
    pub data_s: f64,
}

/// How the ground truth's stamps are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TruthTiming {
    /// Each run of the truth's motion timed by the same run of the odometry (falls back to
    /// the constant rate when the runs do not pair up).
    Odometry,
    /// Spread evenly between the first and the last stamp.
    ConstantRate,
    /// As logged.
    Stamps,
}

/// The frame the poses are measured in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TruthFrame {
    /// The truth's own frame: SLAM starts at the truth's pose, the baseline is moved there.
    Logged,
    /// The frame of the robot's start, where SLAM and the baseline start at the origin: the
    /// truth re-expressed to start there (the frame of a map the log's own SLAM built).
    Start,
}

impl TruthFrame {
    fn name(self) -> &'static str {
        match self {
            TruthFrame::Logged => "logged",
            TruthFrame::Start => "start",
        }
    }
}

/// How long after they were measured the scans are stamped, relative to the odometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScanLatencyArg {
    /// Estimated from the log: the odometry's turns against the scans' (`auto`).
    Auto,
    /// Given, seconds.
    Seconds(f64),
}

impl std::str::FromStr for ScanLatencyArg {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        if text == "auto" {
            return Ok(Self::Auto);
        }
        match text.parse::<f64>() {
            Ok(s) if s.is_finite() && s.abs() <= MAX_SCAN_LATENCY_S => Ok(Self::Seconds(s)),
            _ => Err(format!(
                "expected \"auto\" or seconds within ±{MAX_SCAN_LATENCY_S}, got {text:?}"
            )),
        }
    }
}

/// Where the ground truth's tracked point sits on the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TruthOffsetArg {
    /// At the centre of rotation: the truth as logged (`none`).
    None,
    /// Fitted from the truth's and the odometry's turns (`auto`).
    Auto,
    /// The centre of rotation at this point of the truth's frame (`X,Y`, metres).
    At(Point2),
}

impl std::str::FromStr for TruthOffsetArg {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        match text {
            "none" => return Ok(Self::None),
            "auto" => return Ok(Self::Auto),
            _ => {}
        }
        let parts: Vec<Option<f64>> = text
            .split(',')
            .map(|p| {
                p.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.abs() <= MAX_TRUTH_OFFSET_M)
            })
            .collect();
        match parts[..] {
            [Some(x), Some(y)] => Ok(Self::At(Point2::new(x, y))),
            _ => Err(format!(
                "expected \"none\", \"auto\" or X,Y in metres within ±1, got {text:?}"
            )),
        }
    }
}

/// The largest offset of the truth's tracked point from the centre of rotation, metres.
const MAX_TRUTH_OFFSET_M: f64 = 1.0;
/// How far from 1 the odometry's scale may be fitted for the offset to be believed.
const MAX_ODOMETRY_SCALE_ERROR: f64 = 0.1;

/// The truth's steps the offset is fitted over, µs.
const TRUTH_OFFSET_STEP_US: i64 = 400_000;

/// Moves the truth onto the robot's centre of rotation as `offset` says; returns the offset
/// applied (`None`: the truth as logged).
pub fn move_truth(log: &mut RobotLog, offset: TruthOffsetArg, path: &Path) -> Option<Point2> {
    let offset_m = match offset {
        TruthOffsetArg::None => return None,
        TruthOffsetArg::At(p) => p,
        TruthOffsetArg::Auto => {
            // The report says there is no truth to compare with.
            if log.truth.is_empty() {
                return None;
            }
            let Some(fit) = fit_truth_offset(&log.truth, &log.odometry, TRUTH_OFFSET_STEP_US)
            else {
                eprintln!(
                    "{}: the truth's offset cannot be fitted (too few turns); the truth is used as logged",
                    path.display()
                );
                return None;
            };
            let fitted = format!(
                "({:.4}, {:.4}) m in the truth's frame (fitted over {} turns; odometry scale {:.4})",
                fit.offset_m.x, fit.offset_m.y, fit.turns, fit.odometry_scale
            );
            // A fit this far out, or one that needs the odometry this far off scale, is one
            // of a truth whose timing does not match the odometry's.
            if fit.offset_m.x.abs().max(fit.offset_m.y.abs()) > MAX_TRUTH_OFFSET_M
                || (fit.odometry_scale - 1.0).abs() > MAX_ODOMETRY_SCALE_ERROR
            {
                eprintln!(
                    "{}: implausible centre of rotation {fitted}; the truth is used as logged",
                    path.display()
                );
                return None;
            }
            eprintln!(
                "{}: the robot's centre of rotation is at {fitted}",
                path.display()
            );
            fit.offset_m
        }
    };
    log.move_truth(offset_m);
    Some(offset_m)
}

/// A given latency beyond this is taken for a mistake, seconds.
const MAX_SCAN_LATENCY_S: f64 = 2.0;

/// A log read for replay, its odometry on the scans' clock.
pub struct LoadedLog {
    /// The log.
    pub log: RobotLog,
    /// The scans' latency the odometry was delayed by, seconds.
    pub scan_latency_s: f64,
    /// Time spent estimating it, seconds.
    pub latency_wall_s: f64,
}

/// Reads a log (LCM `channels`, or CARMEN), naming the file in errors: the odometry delayed by
/// the scans' `latency`, then the ground truth re-timed by `timing` (`Odometry` puts it on the
/// odometry's clock, which is now the scans'; the others keep it on its own).
pub fn load_log(
    path: &Path,
    channels: LcmChannels,
    timing: TruthTiming,
    latency: ScanLatencyArg,
) -> Result<LoadedLog> {
    let bytes = read_bytes(path)?;
    let mut log = read_log(&bytes, &channels)
        .with_context(|| format!("{}: cannot read log", path.display()))?;
    let started = Instant::now();
    let scan_latency_s = match latency {
        ScanLatencyArg::Seconds(s) => s,
        ScanLatencyArg::Auto => {
            match slam::estimate_scan_latency(
                &log.scans,
                &log.odometry,
                &ScanLatencyConfig::default(),
            ) {
                Ok(e) => {
                    eprintln!(
                        "{}: scans stamped {:.0} ms after the odometry (from {} turning scan pairs: mean turn disagreement {:.2}° there, {:.2}° at 0 ms; --scan-latency 0 keeps the clocks)",
                        path.display(),
                        e.latency_s * 1e3,
                        e.pairs,
                        e.residual_rad.to_degrees(),
                        e.residual_at_zero_rad.to_degrees()
                    );
                    e.latency_s
                }
                Err(e) => {
                    eprintln!(
                        "{}: scan latency not estimated, taken as 0: {e}",
                        path.display()
                    );
                    0.0
                }
            }
        }
    };
    let latency_wall_s = started.elapsed().as_secs_f64();
    log.delay_odometry((scan_latency_s * 1e6).round() as i64);
    if log.truth.len() > 1 && timing != TruthTiming::Stamps {
        let (how, moved_us) = match timing {
            TruthTiming::Odometry => match log.retime_truth() {
                (moved_us, None) => ("on the odometry's clock", moved_us),
                (moved_us, Some(e)) => {
                    eprintln!("{}: {e}", path.display());
                    ("at its constant rate", moved_us)
                }
            },
            _ => ("at its constant rate", log.retime_truth_at_constant_rate()),
        };
        eprintln!(
            "{}: ground truth re-timed {how} (stamps moved by up to {:.3} s; --truth-timing stamps keeps them)",
            path.display(),
            moved_us as f64 * 1e-6
        );
    }
    for warning in &log.warnings {
        eprintln!("{}: {warning}", path.display());
    }
    if log.scans.is_empty() {
        bail!("{}: no lidar scans", path.display());
    }
    if log.odometry.is_empty() {
        bail!("{}: no odometry", path.display());
    }
    Ok(LoadedLog {
        log,
        scan_latency_s,
        latency_wall_s,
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

/// Runs SLAM over every scan of `log` (with loop closure in full mode), timed.
pub fn replay(
    log: &RobotLog,
    mode: SlamMode,
    config: SlamConfig,
    map: OccupancyGrid,
    start: Start,
) -> TimedReplay {
    let truth = (!log.truth.is_empty()).then_some(log.truth.as_slice());
    let started = Instant::now();
    let replay = slam::replay(&log.scans, &log.odometry, truth, mode, config, map, start);
    let wall_s = started.elapsed().as_secs_f64();
    let first = log.scans.first().map_or(0, |s| s.time_span_us().0);
    let last = log.scans.last().map_or(0, |s| s.time_span_us().1);
    TimedReplay {
        replay,
        wall_s,
        data_s: last.saturating_sub(first) as f64 * 1e-6,
    }
}

/// Where the robot starts: the ground truth at the first scan the odometry covers (the first
/// SLAM processes) if there is truth, else the odometry.
pub fn initial_pose(log: &RobotLog) -> Result<Pose2> {
    let t = log
        .first_scan_time_us()
        .context("no scan lies within the odometry's time span")?;
    log.truth_at_start()
        .or_else(|| pose_at(&log.odometry, t))
        .context("no pose at the first scan")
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

/// Puts the truth and the baseline in `frame` and returns where SLAM starts. The baseline is
/// taken to start at the origin, as the staff SLAM's `SLAM_POSE` does.
fn frame_poses(log: &mut RobotLog, frame: TruthFrame) -> Result<Pose2> {
    if log.truth.is_empty() {
        return initial_pose(log);
    }
    let origin = log.truth_at_start().context(
        "the truth does not cover the first scan SLAM processes (--truth none replays without it)",
    )?;
    match frame {
        TruthFrame::Start => {
            reframe(&mut log.truth, origin);
            Ok(Pose2::default())
        }
        TruthFrame::Logged => {
            reframe(&mut log.baseline, origin.inverse());
            Ok(origin)
        }
    }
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
    wall_s: f64,
    data_s: f64,
    realtime_factor: f64,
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
    let mut loaded = load_log(
        &args.log,
        channels,
        args.truth_timing,
        args.replay.scan_latency,
    )?;
    let truth_offset = move_truth(&mut loaded.log, args.truth_offset, &args.log);
    let initial = frame_poses(&mut loaded.log, args.truth_frame)
        .with_context(|| format!("{}", args.log.display()))?;
    let log = &loaded.log;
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
        Start::At(initial)
    };
    let result = replay(log, mode, config, map, start);
    let wall_s = result.wall_s + loaded.latency_wall_s;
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
        scan_latency_s: loaded.scan_latency_s,
        truth_offset_m: truth_offset.map(|p| Xy { x: p.x, y: p.y }),
        truth_frame: args.truth_frame.name(),
        wall_s,
        data_s: result.data_s,
        realtime_factor: result.data_s / wall_s.max(1e-9),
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
        "scans {:.0} ms behind the odometry; wall {:.2} s (the latency estimate included) for {:.1} s of data: {:.1}× real time",
        r.scan_latency_s * 1e3,
        r.wall_s,
        r.data_s,
        r.realtime_factor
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
    use robot_core::scan::{Beam, LidarScan};

    /// A robot at rest at `at` in the truth's frame, with odometry and a baseline at the
    /// origin, and one scan at 100 ms.
    fn resting_log(at: Pose2, truth_from_us: i64) -> RobotLog {
        let stamped = |time_us, pose| StampedPose { time_us, pose };
        RobotLog {
            scans: vec![LidarScan {
                time_us: 100_000,
                beams: vec![Beam {
                    range_m: 1.0,
                    angle_rad: 0.0,
                    time_us: 100_000,
                }],
                max_range_m: 10.0,
            }],
            odometry: vec![
                stamped(0, Pose2::default()),
                stamped(200_000, Pose2::default()),
            ],
            truth: vec![
                stamped(truth_from_us, at),
                stamped(truth_from_us + 200_000, at),
            ],
            baseline: vec![stamped(100_000, Pose2::default())],
            warnings: Vec::new(),
        }
    }

    #[test]
    fn the_start_frame_moves_the_truth_to_the_origin_and_the_logged_one_the_baseline_to_it() {
        let at = Pose2::new(1.0, 2.0, 0.5);
        let mut log = resting_log(at, 0);
        assert_eq!(
            frame_poses(&mut log, TruthFrame::Start).ok(),
            Some(Pose2::default())
        );
        let p = log.truth[0].pose;
        assert!(p.x.abs() + p.y.abs() + p.theta.abs() < 1e-12, "{p:?}");
        assert_eq!(log.baseline[0].pose, Pose2::default());

        let mut log = resting_log(at, 0);
        assert_eq!(frame_poses(&mut log, TruthFrame::Logged).ok(), Some(at));
        assert_eq!(log.truth[0].pose, at);
        let b = log.baseline[0].pose;
        assert!(
            (b.x - 1.0).abs() + (b.y - 2.0).abs() + (b.theta - 0.5).abs() < 1e-12,
            "{b:?}"
        );
    }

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
    fn a_truth_that_begins_long_after_the_start_gives_no_frame() {
        let mut log = resting_log(Pose2::new(1.0, 2.0, 0.5), 1_500_000);
        let err = frame_poses(&mut log, TruthFrame::Start).expect_err("no truth at the start");
        assert!(err.to_string().contains("--truth none"), "{err}");
        let mut log = resting_log(Pose2::new(1.0, 2.0, 0.5), 0);
        log.truth.clear();
        assert_eq!(
            frame_poses(&mut log, TruthFrame::Start).ok(),
            Some(Pose2::default())
        );
    }

    #[test]
    fn truth_offset_is_none_auto_or_a_point() {
        assert_eq!("none".parse(), Ok(TruthOffsetArg::None));
        assert_eq!("auto".parse(), Ok(TruthOffsetArg::Auto));
        assert_eq!(
            "0.02,-0.01".parse(),
            Ok(TruthOffsetArg::At(Point2::new(0.02, -0.01)))
        );
        for bad in ["", "0.02", "1,2,3", "x,0", "5,0", "NaN,0"] {
            assert!(bad.parse::<TruthOffsetArg>().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn scan_latency_is_auto_or_bounded_seconds() {
        assert_eq!("auto".parse(), Ok(ScanLatencyArg::Auto));
        assert_eq!("0.135".parse(), Ok(ScanLatencyArg::Seconds(0.135)));
        assert_eq!("-0.05".parse(), Ok(ScanLatencyArg::Seconds(-0.05)));
        for bad in ["", "fast", "NaN", "inf", "2.5", "-3"] {
            assert!(bad.parse::<ScanLatencyArg>().is_err(), "{bad:?}");
        }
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
