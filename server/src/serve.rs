//! `botlab serve`: the whole robot — link, runtime, API and dashboard — until SIGINT/SIGTERM,
//! which stops the motors before anything else.

mod listener;

use crate::api::{self, AppState, Hosts};
use crate::config::RobotConfig;
use crate::files::{read_camera, read_world};
use crate::hw::camera::V4l2Camera;
use crate::hw::SerialLink;
use crate::runtime::camera::{Camera, RobotClock, SimCamera};
use crate::runtime::link::Link;
use crate::runtime::perception::{no_camera, PerceptionWorker};
use crate::runtime::Runtime;
use crate::sim_link::SimLink;
use anyhow::{bail, ensure, Context, Result};
use robot_core::camera::CameraIntrinsics;
use robot_core::sim::camera_view::CameraView;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// What `serve` was asked for.
pub struct ServeArgs {
    /// Where to listen.
    pub bind: SocketAddr,
    /// The API's token, if given.
    pub token: Option<String>,
    /// The simulation's speed-up over real time.
    pub speed: f64,
    /// The simulator's world: a built-in name or a `.world` file.
    pub world: String,
    /// The simulator's noise seed.
    pub seed: u64,
    /// Serve the dashboard from here instead of the embedded copy.
    pub web_dir: Option<PathBuf>,
    /// The robot's TOML configuration.
    pub config: Option<PathBuf>,
    /// The real robot's Pico and lidar ports; the simulator without them.
    pub robot: Option<(PathBuf, PathBuf)>,
    /// `sim`, `off` or a V4L2 device; `None`: the simulator's camera, or none on a real robot.
    pub camera: Option<String>,
    /// The camera's intrinsics (TOML); the simulated Pi camera's without one.
    pub camera_file: Option<PathBuf>,
}

/// Runs the server; returns when it was told to stop.
pub fn run(args: ServeArgs) -> Result<bool> {
    ensure!(
        args.speed.is_finite() && (0.1..=100.0).contains(&args.speed),
        "--speed must be between 0.1 and 100"
    );
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    runtime.block_on(serve(args))
}

/// The shortest token: shorter ones are guessed too easily.
const MIN_TOKEN_LEN: usize = 16;

/// Refuses a token that guards little (empty or short) or that a `?token=` query cannot carry
/// as it is (the server compares it without URL-decoding).
fn check_token(token: &str) -> Result<()> {
    if token.len() < MIN_TOKEN_LEN {
        bail!(
            "--token must be at least {MIN_TOKEN_LEN} characters (it has {}); leave it out on a \
             network address to have one generated",
            token.chars().count()
        );
    }
    if let Some(c) = token
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || "-._~".contains(*c)))
    {
        bail!("--token may hold only letters, digits and - . _ ~ (it has {c:?})");
    }
    Ok(())
}

fn random_token() -> String {
    use rand::Rng;
    let mut rng = rand::rng();
    (0..24)
        .map(|_| char::from(b"abcdefghijkmnpqrstuvwxyz23456789"[rng.random_range(0..32)]))
        .collect()
}

async fn serve(args: ServeArgs) -> Result<bool> {
    if let Some(token) = &args.token {
        check_token(token)?;
    }
    let file_config = match &args.config {
        Some(path) => RobotConfig::load(path)?,
        None => RobotConfig::default(),
    };
    // What runs: the file's settings with this run's seed; only gains changes are saved back.
    let mut config = file_config.clone();
    config.sim.seed = args.seed;
    if config.firmware.calibration == RobotConfig::default().firmware.calibration {
        // An uncalibrated simulated robot: give it the calibration its motors would have.
        config.firmware.calibration = config.sim.calibrated_firmware().calibration;
    }
    // What runs is checked as the file was, this run's seed and calibration with it: nothing
    // reaches the robot that its parts would refuse later.
    config
        .validate()
        .context("the configuration to run is invalid")?;

    let token = match (&args.token, args.bind.ip().is_loopback()) {
        (Some(t), _) => Some(t.clone()),
        (None, true) => None,
        (None, false) => Some(random_token()),
    };
    let listener =
        listener::bind(args.bind).with_context(|| format!("cannot listen on {}", args.bind))?;
    let addr = listener.local_addr()?;
    let simulated = args.robot.is_none();
    let world = if simulated {
        Some(read_world(&args.world)?)
    } else {
        None
    };
    let intrinsics = match &args.camera_file {
        Some(path) => read_camera(path)?,
        None => CameraIntrinsics::default(),
    };
    let camera_choice = args
        .camera
        .clone()
        .unwrap_or_else(|| if simulated { "sim" } else { "off" }.into());
    ensure!(
        camera_choice != "sim" || simulated,
        "--camera sim needs the simulator; give the real robot's camera device, e.g. --camera /dev/video0"
    );
    let link: Box<dyn Link> = match (args.robot, &world) {
        (Some((pico, lidar)), _) => Box::new(SerialLink::start(pico, lidar)),
        (None, Some(world)) => Box::new(SimLink::start(
            world.clone(),
            config.geometry(),
            config.sim,
            config.firmware,
            args.speed,
        )),
        (None, None) => bail!("no world for the simulator"),
    };
    let runtime = Runtime::start(link, config.runtime.clone(), &config.firmware)?;
    let pose = runtime.streams.pose.clone();
    let camera: Option<Box<dyn Camera>> = match (camera_choice.as_str(), &world) {
        ("off", _) => None,
        ("sim", Some(world)) => {
            let view = CameraView::new(world, intrinsics, config.camera.mount, config.camera.sim)
                .context("the simulated camera")?;
            Some(Box::new(SimCamera::new(view, args.seed, pose.clone())))
        }
        (device, _) => Some(Box::new(V4l2Camera::open(
            std::path::Path::new(device),
            intrinsics,
            RobotClock::new(pose.clone()),
        )?)),
    };
    let (_perception, perception) = match camera {
        Some(camera) => {
            let (worker, streams) = PerceptionWorker::start(
                camera,
                config.perception.clone(),
                config.camera.mount,
                pose,
            )?;
            (Some(worker), streams)
        }
        None => (None, no_camera()),
    };
    let state = Arc::new(AppState {
        runtime,
        token: token.clone(),
        hosts: if args.bind.ip().is_loopback() {
            Hosts::Loopback
        } else {
            Hosts::Any
        },
        web_dir: args.web_dir,
        config: Mutex::new(file_config),
        config_path: args.config,
        perception,
    });
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "listening on http://{addr}")?;
        if let Some(t) = &token {
            writeln!(out, "token: {t} (open http://{addr}/?token={t})")?;
        }
        out.flush()?;
    }
    until_stopped(listener, state, stop_signal()).await?;
    Ok(true)
}

/// Serves `state` on `listener` until `stop` resolves or the robot loop fails; a failure is
/// the error, after the motors were stopped and the connections closed.
async fn until_stopped(
    listener: tokio::net::TcpListener,
    state: Arc<AppState>,
    stop: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<()> {
    let shutdown_state = Arc::clone(&state);
    let (failure_tx, failure_rx) = tokio::sync::oneshot::channel();
    listener::serve(listener, api::router(Arc::clone(&state)), async move {
        tokio::select! {
            () = stop => tracing::info!("stopping: motors first, then the connections"),
            // A server whose robot loop is gone would answer as if all were well.
            why = shutdown_state.runtime.failed() => {
                let _ = failure_tx.send(why);
            }
        }
        // Motors first, then the connections.
        shutdown_state.runtime.shutdown().await;
    })
    .await;
    state.runtime.shutdown().await;
    if let Ok(why) = failure_rx.await {
        bail!("{why}");
    }
    Ok(())
}

async fn stop_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::test_link;
    use std::sync::atomic::Ordering;
    use std::time::Duration;

    fn app_state(runtime: Runtime) -> Arc<AppState> {
        Arc::new(AppState {
            runtime,
            token: None,
            hosts: Hosts::Loopback,
            web_dir: None,
            config: Mutex::new(RobotConfig::default()),
            config_path: None,
            perception: no_camera(),
        })
    }

    async fn loopback() -> tokio::net::TcpListener {
        tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("a loopback port")
    }

    #[tokio::test]
    async fn the_server_ends_with_an_error_when_the_robot_loop_fails() {
        let test_link::Harness {
            runtime,
            panic_armed,
            events: _link_open,
            ..
        } = test_link::start();
        let listener = loopback().await;
        let addr = listener.local_addr().expect("its address");
        let server = tokio::spawn(until_stopped(
            listener,
            app_state(runtime),
            std::future::pending(),
        ));
        assert!(tokio::net::TcpStream::connect(addr).await.is_ok());
        panic_armed.store(true, Ordering::SeqCst);
        let ended = tokio::time::timeout(Duration::from_secs(10), server)
            .await
            .expect("the server stops when its robot loop fails")
            .expect("the server task ran");
        let why = ended.expect_err("a failed loop is an error").to_string();
        assert!(why.contains("panicked"), "{why}");
        assert!(
            tokio::net::TcpStream::connect(addr).await.is_err(),
            "still listening"
        );
    }

    #[tokio::test]
    async fn the_server_stops_cleanly_when_asked() {
        let harness = test_link::start();
        let state = app_state(harness.runtime);
        let ended = tokio::time::timeout(
            Duration::from_secs(10),
            until_stopped(loopback().await, state, async {}),
        )
        .await
        .expect("the server stops when asked");
        assert!(ended.is_ok(), "{ended:?}");
    }
}
