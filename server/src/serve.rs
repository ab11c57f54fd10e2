//! `botlab serve`: the whole robot — link, runtime, API and dashboard — until SIGINT/SIGTERM,
//! which stops the motors before anything else.

mod listener;

use crate::api::{self, AppState, Hosts};
use crate::config::RobotConfig;
use crate::files::read_world;
use crate::runtime::link::Link;
use crate::runtime::serial_link::SerialLink;
use crate::runtime::sim_link::SimLink;
use crate::runtime::Runtime;
use anyhow::{bail, ensure, Context, Result};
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

    let token = match (&args.token, args.bind.ip().is_loopback()) {
        (Some(t), _) => Some(t.clone()),
        (None, true) => None,
        (None, false) => Some(random_token()),
    };
    let listener =
        listener::bind(args.bind).with_context(|| format!("cannot listen on {}", args.bind))?;
    let addr = listener.local_addr()?;
    let link: Box<dyn Link> = match args.robot {
        Some((pico, lidar)) => Box::new(SerialLink::start(pico, lidar)),
        None => Box::new(SimLink::start(
            read_world(&args.world)?,
            config.sim,
            config.firmware,
            args.speed,
        )),
    };
    let runtime = Runtime::start(link, config.runtime.clone(), &config.firmware)?;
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
    });
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "listening on http://{addr}")?;
        if let Some(t) = &token {
            writeln!(out, "token: {t} (open http://{addr}/?token={t})")?;
        }
        out.flush()?;
    }
    let shutdown_state = Arc::clone(&state);
    listener::serve(listener, api::router(Arc::clone(&state)), async move {
        stop_signal().await;
        // Motors first, then the connections.
        shutdown_state.runtime.shutdown().await;
    })
    .await;
    state.runtime.shutdown().await;
    Ok(true)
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
