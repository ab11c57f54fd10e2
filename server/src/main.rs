//! `botlab`: the MBot's command line: replay, benchmark and test tools for the autonomy core,
//! and the robot tools (calibration, odometry, square, step response) on the simulated robot.

use botlab_server::{cli, serve};
use clap::{Parser, Subcommand};
use robot_core::control::ControllerKind;
use robot_core::localization::SensorModelKind;
use robot_core::slam::SlamMode;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "botlab",
    version,
    about = "The MBot's software: autonomy, tools and benchmarks"
)]
struct Args {
    /// What to do; without one, `serve` with its defaults.
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Run the robot: the simulated MBot (default), SLAM, navigation, the REST/WebSocket API
    /// and the dashboard.
    Serve(ServeCli),
    /// Run the course's A* test suite (`NAME.map` + `NAME_poses.txt` pairs in DIR).
    AstarTest {
        /// The suite directory.
        dir: PathBuf,
        /// Plan every case this many times for the timing table.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100_000))]
        repeats: u32,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Replay a log through SLAM and measure it against the log's ground truth.
    Slam {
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
        /// Number of particles.
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
        particles: Option<u32>,
        /// The sensor model.
        #[arg(long, value_enum, default_value_t = Sensor::LikelihoodField)]
        sensor: Sensor,
        /// Write the map here (.map, and .png beside it).
        #[arg(long)]
        out_map: Option<PathBuf>,
        /// Write the poses here (`time_us x y theta` lines).
        #[arg(long)]
        out_poses: Option<PathBuf>,
        /// Localize globally on --map (particles over all free space) instead of starting at
        /// the truth.
        #[arg(long)]
        global: bool,
        /// Compare the built map with this one (occupied-cell precision, recall, F1).
        #[arg(long)]
        compare_map: Option<PathBuf>,
        /// How the ground truth's stamps are taken: re-timed on the odometry's clock, spread at
        /// a constant rate, or as logged.
        #[arg(long, value_enum, default_value_t = cli::slam::TruthTiming::Odometry)]
        truth_timing: cli::slam::TruthTiming,
        /// How long after they were measured the scans are stamped, relative to the odometry:
        /// "auto" estimates it from the log's turns, or give seconds (0 keeps the clocks).
        #[arg(long, default_value = "auto")]
        scan_latency: cli::slam::ScanLatencyArg,
        /// Where the truth's tracked point sits on the robot: "auto" fits the robot's centre of
        /// rotation from the truth's and the odometry's turns (the truth is used as logged when
        /// the robot never turns), "none" takes the truth as the centre, or give X,Y (metres,
        /// the centre in the truth's frame).
        #[arg(long, default_value = "auto")]
        truth_offset: cli::slam::TruthOffsetArg,
        /// The frame the poses are measured in: the robot's start, or the truth's own.
        #[arg(long, value_enum, default_value_t = cli::slam::TruthFrame::Start)]
        truth_frame: cli::slam::TruthFrame,
        /// SLAM parameters (TOML, the `[runtime.slam]` table's fields; missing ones default).
        #[arg(long)]
        slam_config: Option<PathBuf>,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Full SLAM over a CARMEN log, scored with the SLAM benchmark's relations.
    Relations {
        /// The CARMEN log (optionally .gz).
        log: PathBuf,
        /// The relations file.
        relations: PathBuf,
        /// Number of particles.
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
        particles: Option<u32>,
        /// SLAM parameters (TOML, the `[runtime.slam]` table's fields; missing ones default).
        /// Without one, estimates are refined by scan matching (`refine_window_m = 0.05`).
        #[arg(long)]
        slam_config: Option<PathBuf>,
        /// How long after they were measured the scans are stamped, relative to the odometry:
        /// "auto" estimates it from the log's turns, or give seconds (0 keeps the clocks).
        #[arg(long, default_value = "auto")]
        scan_latency: cli::slam::ScanLatencyArg,
        /// Write the poses here (`time_us x y theta` lines).
        #[arg(long)]
        out_poses: Option<PathBuf>,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// The calibration sweep (21 duty steps each way per wheel), fitted and summarised over runs.
    Calibrate {
        #[command(flatten)]
        robot: RobotArgs,
        /// Repeat the sweep this many times for the mean and variance.
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=100))]
        runs: u32,
    },
    /// The camera's intrinsics and distortion from photos of an AprilGrid board, written as a
    /// camera file; or the board to print (`--print-board`).
    CameraCalibrate(cli::camera_calibrate::CameraCalibrateCli),
    /// Drive 1 m straight and turn 180° on a slippery floor: odometry, gyrodometry and IMU
    /// heading against the true pose.
    OdometryTest {
        #[command(flatten)]
        robot: RobotArgs,
        /// The floor the simulated robot drives on.
        #[arg(long, value_enum, default_value_t = FloorKind::Slippery)]
        floor: FloorKind,
    },
    /// Drive the 1 m square with a motion controller on dead reckoning.
    Square {
        #[command(flatten)]
        robot: RobotArgs,
        /// The motion controller.
        #[arg(long, value_enum, default_value_t = Controller::PurePursuit)]
        controller: Controller,
        /// Times round the square.
        #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=100))]
        laps: u32,
        /// Top speed, m/s.
        #[arg(long, default_value_t = 0.5)]
        speed: f64,
        /// Write trajectory and velocity CSV and PNG files into this directory.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// A forward-speed step with feed-forward only, PID only and both: rise time, overshoot,
    /// settling time and steady-state error.
    StepResponse {
        #[command(flatten)]
        robot: RobotArgs,
        /// The step, m/s.
        #[arg(long, default_value_t = 0.5)]
        speed: f64,
    },
    /// A whole frontier exploration on the simulated robot, headless: state, coverage, time,
    /// distance, return error.
    Explore(cli::explore::ExploreCli),
    /// The simulated MBot behind two pseudo-terminals that speak the Pico's and the RPLidar's
    /// byte protocols, for `serve --serial DIR/pico --lidar DIR/lidar`.
    Emulate(cli::emulate::EmulateCli),
    /// Many WebSocket clients on a `botlab serve` child: its CPU and memory, pose latency,
    /// map stream bytes per client.
    WsBench {
        /// Number of clients.
        #[arg(long, default_value_t = 50)]
        clients: usize,
        /// How long to measure, s.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Load a running server (or a `botlab serve` child) with half-open requests, a WebSocket
    /// crowd, a request flood and oversized bodies and messages; the e-stop's latency and the
    /// server's memory throughout.
    LoadTest(cli::load_test::LoadTestCli),
    /// Perception on the simulator's rendered pixels: time per frame, crate-centre error over
    /// seeded views, false landmark reports over whole explorations.
    VisionBench(cli::vision_bench::VisionBenchCli),
    /// The serial link end to end: `serve --serial --lidar` on an `emulate` child; command
    /// latency to the Pico's tick, telemetry throughput at 220 Hz, the server's CPU.
    LinkBench {
        /// How long to measure, s.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Time particle filter updates on a real scan and map.
    PfBench {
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
    },
    /// The tag36h11 tags on PNG or JPEG photos, and with a camera file and the tags' size,
    /// their poses.
    DetectTags(cli::detect_tags::DetectTagsCli),
    /// Run a Moving AI scenario file and compare with its optimal lengths.
    Movingai {
        /// The `.map` grid.
        map: PathBuf,
        /// The `.scen` scenarios.
        scen: PathBuf,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
}

/// `botlab serve`'s options.
#[derive(clap::Args)]
struct ServeCli {
    /// Address to listen on; port 0 picks a free one. Any address but loopback needs a token.
    #[arg(long, default_value = "127.0.0.1:8080")]
    bind: std::net::SocketAddr,
    /// The token every API request must carry (generated when binding beyond loopback).
    #[arg(long)]
    token: Option<String>,
    /// Run the simulated robot this many times faster than real time.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// The simulator's world: `maze`, `convex`, `warehouse` or a `.world` file.
    #[arg(long, default_value = "maze")]
    world: String,
    /// Seed of the simulator's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Serve the dashboard from this directory instead of the copy inside the binary.
    #[arg(long)]
    web_dir: Option<PathBuf>,
    /// The robot's configuration file (TOML); changed gains are saved back to it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Drive the real robot: the Pico's serial port (`/dev/mbot_lcm` on the MBot's Pi).
    #[arg(long, requires = "lidar", conflicts_with_all = ["speed", "world", "seed"])]
    serial: Option<PathBuf>,
    /// The RPLidar's serial port (`/dev/rplidar` or `/dev/ttyUSB0`), with `--serial`.
    #[arg(long, requires = "serial")]
    lidar: Option<PathBuf>,
    /// The camera: `sim` (the simulator's, the default without --serial), `off` (the default
    /// with it), or a V4L2 device such as `/dev/video0`.
    #[arg(long)]
    camera: Option<String>,
    /// The camera's intrinsics (TOML, from `botlab camera-calibrate`); the simulated Pi
    /// camera's when not given.
    #[arg(long)]
    camera_file: Option<PathBuf>,
}

impl Default for ServeCli {
    fn default() -> Self {
        ServeCli {
            bind: std::net::SocketAddr::from(([127, 0, 0, 1], 8080)),
            token: None,
            speed: 1.0,
            world: "maze".into(),
            seed: 1,
            web_dir: None,
            config: None,
            serial: None,
            lidar: None,
            camera: None,
            camera_file: None,
        }
    }
}

impl From<ServeCli> for serve::ServeArgs {
    fn from(c: ServeCli) -> Self {
        serve::ServeArgs {
            bind: c.bind,
            token: c.token,
            speed: c.speed,
            world: c.world,
            seed: c.seed,
            web_dir: c.web_dir,
            config: c.config,
            robot: c.serial.zip(c.lidar),
            camera: c.camera,
            camera_file: c.camera_file,
        }
    }
}

/// Which robot the robot tools drive, and how they report.
#[derive(clap::Args)]
struct RobotArgs {
    /// Use the simulated robot (the real one comes with the serial link).
    #[arg(long)]
    sim: bool,
    /// Seed of the simulator's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
}

impl RobotArgs {
    fn require_sim(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.sim,
            "only the simulated robot is supported so far: pass --sim"
        );
        Ok(())
    }
}

/// Floors of the simulated robot.
#[derive(Clone, Copy, clap::ValueEnum)]
enum FloorKind {
    Carpet,
    Slippery,
}

/// Motion controllers on the command line.
#[derive(Clone, Copy, clap::ValueEnum)]
enum Controller {
    PurePursuit,
    Pid,
}

impl From<Controller> for ControllerKind {
    fn from(c: Controller) -> Self {
        match c {
            Controller::PurePursuit => ControllerKind::PurePursuit,
            Controller::Pid => ControllerKind::Pid,
        }
    }
}

/// Sensor models on the command line.
#[derive(Clone, Copy, clap::ValueEnum)]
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

/// SLAM modes on the command line.
#[derive(Clone, Copy, clap::ValueEnum)]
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

fn main() -> ExitCode {
    let args = Args::parse();
    // State changes on stderr; stdout stays for the address line and the tools' tables.
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    let outcome = match args.command.unwrap_or(Command::Serve(ServeCli::default())) {
        Command::Serve(cli) => serve::run(cli.into()),
        Command::Explore(cli) => cli::explore::run(cli),
        Command::CameraCalibrate(cli) => cli::camera_calibrate::run(cli),
        Command::Emulate(cli) => cli::emulate::run(cli),
        Command::WsBench {
            clients,
            seconds,
            json,
        } => cli::ws_bench::run(clients, seconds, json),
        Command::LoadTest(cli) => cli::load_test::run(cli),
        Command::VisionBench(cli) => cli::vision_bench::run(cli),
        Command::LinkBench { seconds, json } => cli::link_bench::run(seconds, json),
        Command::AstarTest { dir, repeats, json } => cli::astar_test::run(&dir, repeats, json),
        Command::Movingai { map, scen, json } => cli::movingai::run(&map, &scen, json),
        Command::DetectTags(cli) => cli::detect_tags::run(cli),
        Command::Slam {
            log,
            mode,
            map,
            truth,
            baseline,
            particles,
            sensor,
            out_map,
            out_poses,
            global,
            compare_map,
            truth_timing,
            scan_latency,
            truth_offset,
            truth_frame,
            slam_config,
            json,
        } => cli::slam::run(cli::slam::SlamArgs {
            log,
            mode: mode.into(),
            map,
            truth,
            baseline,
            particles: particles.map(|n| n as usize),
            sensor: sensor.into(),
            out_map,
            out_poses,
            global,
            compare_map,
            truth_timing,
            scan_latency,
            truth_offset,
            truth_frame,
            slam_config,
            json,
        }),
        Command::Relations {
            log,
            relations,
            particles,
            slam_config,
            scan_latency,
            out_poses,
            json,
        } => cli::relations::run(cli::relations::RelationsArgs {
            log,
            relations,
            particles: particles.map(|n| n as usize),
            slam_config,
            scan_latency,
            out_poses,
            json,
        }),
        Command::PfBench {
            particles,
            threads,
            log,
            map,
            json,
        } => {
            let counts: Vec<usize> = particles.iter().map(|&n| n as usize).collect();
            cli::pf_bench::run(&log, &map, &counts, threads as usize, json)
        }
        Command::Calibrate { robot, runs } => robot
            .require_sim()
            .and_then(|()| cli::calibrate::run(runs as usize, robot.seed, robot.json)),
        Command::OdometryTest { robot, floor } => robot.require_sim().and_then(|()| {
            cli::odometry_test::run(matches!(floor, FloorKind::Slippery), robot.seed, robot.json)
        }),
        Command::Square {
            robot,
            controller,
            laps,
            speed,
            out,
        } => robot.require_sim().and_then(|()| {
            cli::square::run(
                controller.into(),
                laps,
                speed,
                robot.seed,
                out.as_deref(),
                robot.json,
            )
        }),
        Command::StepResponse { robot, speed } => robot
            .require_sim()
            .and_then(|()| cli::step_response::run(speed, robot.seed, robot.json)),
    };
    match outcome {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("botlab: {e:#}");
            ExitCode::from(2)
        }
    }
}
