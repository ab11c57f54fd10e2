//! `botlab`: the MBot's command line: replay, benchmark and test tools for the autonomy core,
//! and the robot tools (calibration, odometry, square, step response) on the simulated robot.

use botlab_server::{cli, serve};
use clap::{Parser, Subcommand};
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
    AstarTest(cli::astar_test::AstarTestCli),
    /// Replay a log through SLAM and measure it against the log's ground truth.
    Slam(cli::slam::SlamCli),
    /// Full SLAM over a CARMEN log, scored with the SLAM benchmark's relations.
    Relations(cli::relations::RelationsCli),
    /// The calibration sweep (21 duty steps each way per wheel), fitted and summarised over runs.
    Calibrate(cli::calibrate::CalibrateCli),
    /// The camera's intrinsics and distortion from photos of an AprilGrid board, written as a
    /// camera file; or the board to print (`--print-board`).
    CameraCalibrate(cli::camera_calibrate::CameraCalibrateCli),
    /// Drive 1 m straight and turn 180° on a slippery floor: odometry, gyrodometry and IMU
    /// heading against the true pose.
    OdometryTest(cli::odometry_test::OdometryTestCli),
    /// Drive the 1 m square with a motion controller on dead reckoning.
    Square(cli::square::SquareCli),
    /// A forward-speed step with feed-forward only, PID only and both: rise time, overshoot,
    /// settling time and steady-state error.
    StepResponse(cli::step_response::StepResponseCli),
    /// A whole frontier exploration on the simulated robot, headless: state, coverage, time,
    /// distance, return error.
    Explore(cli::explore::ExploreCli),
    /// The simulated MBot behind two pseudo-terminals that speak the Pico's and the RPLidar's
    /// byte protocols, for `serve --serial DIR/pico --lidar DIR/lidar`.
    Emulate(cli::emulate::EmulateCli),
    /// Many WebSocket clients on a `botlab serve` child: its CPU and memory, pose latency,
    /// map stream bytes per client.
    WsBench(cli::ws_bench::WsBenchCli),
    /// Load a running server (or a `botlab serve` child) with half-open requests, a WebSocket
    /// crowd, a request flood and oversized bodies and messages; the e-stop's latency and the
    /// server's memory throughout.
    LoadTest(cli::load_test::LoadTestCli),
    /// Perception on the simulator's rendered pixels: time per frame, crate-centre error over
    /// seeded views, false landmark reports over whole explorations.
    VisionBench(cli::vision_bench::VisionBenchCli),
    /// The serial link end to end: `serve --serial --lidar` on an `emulate` child; command
    /// latency to the Pico's tick, telemetry throughput at 220 Hz, the server's CPU.
    LinkBench(cli::link_bench::LinkBenchCli),
    /// Time particle filter updates on a real scan and map.
    PfBench(cli::pf_bench::PfBenchCli),
    /// The tag36h11 tags on PNG or JPEG photos, and with a camera file and the tags' size,
    /// their poses.
    DetectTags(cli::detect_tags::DetectTagsCli),
    /// Run a Moving AI scenario file and compare with its optimal lengths.
    Movingai(cli::movingai::MovingaiCli),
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

fn main() -> ExitCode {
    let args = Args::parse();
    // State changes on stderr; stdout stays for the address line and the tools' tables.
    // RUST_LOG picks what is shown (`RUST_LOG=debug`, `RUST_LOG=info,tower_http=debug` for
    // every request); state changes at info by default.
    let filter = tracing_subscriber::EnvFilter::builder()
        .with_default_directive(tracing::level_filters::LevelFilter::INFO.into())
        .from_env_lossy();
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    let outcome = match args.command.unwrap_or(Command::Serve(ServeCli::default())) {
        Command::Serve(cli) => serve::run(cli.into()),
        Command::AstarTest(cli) => cli::astar_test::run(cli),
        Command::Slam(cli) => cli::slam::run(cli),
        Command::Relations(cli) => cli::relations::run(cli),
        Command::Calibrate(cli) => cli::calibrate::run(cli),
        Command::CameraCalibrate(cli) => cli::camera_calibrate::run(cli),
        Command::OdometryTest(cli) => cli::odometry_test::run(cli),
        Command::Square(cli) => cli::square::run(cli),
        Command::StepResponse(cli) => cli::step_response::run(cli),
        Command::Explore(cli) => cli::explore::run(cli),
        Command::Emulate(cli) => cli::emulate::run(cli),
        Command::WsBench(cli) => cli::ws_bench::run(cli),
        Command::LoadTest(cli) => cli::load_test::run(cli),
        Command::VisionBench(cli) => cli::vision_bench::run(cli),
        Command::LinkBench(cli) => cli::link_bench::run(cli),
        Command::PfBench(cli) => cli::pf_bench::run(cli),
        Command::DetectTags(cli) => cli::detect_tags::run(cli),
        Command::Movingai(cli) => cli::movingai::run(cli),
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
