//! The `botlab` subcommands.

pub mod astar_test;
pub mod calibrate;
pub mod camera_calibrate;
pub mod detect_tags;
pub mod emulate;
pub mod explore;
pub mod link_bench;
pub mod load_test;
pub mod movingai;
pub mod odometry_test;
pub mod pf_bench;
pub mod relations;
mod sim_robot;
pub mod slam;
pub mod square;
pub mod step_response;
pub mod vision_bench;
pub mod ws_bench;

/// How long a benchmark on a child server measures, and how it reports.
#[derive(clap::Args, Debug)]
pub struct MeasureCli {
    /// How long to measure, s.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Which robot the robot tools drive, and how they report.
#[derive(clap::Args, Debug)]
pub struct RobotCli {
    /// Use the simulated robot (the robot tools drive no real one yet).
    #[arg(long)]
    pub sim: bool,
    /// Seed of the simulator's noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

impl RobotCli {
    /// Refuses anything but the simulated robot, which is all the robot tools drive so far.
    pub fn require_sim(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.sim,
            "only the simulated robot is supported so far: pass --sim"
        );
        Ok(())
    }
}

/// A child process, killed and reaped when dropped: a benchmark's server or emulator.
pub struct ChildGuard(pub std::process::Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `botlab serve` on a free loopback port; the child, its address and its process id.
pub fn start_server() -> anyhow::Result<(ChildGuard, String, u32)> {
    use anyhow::Context;
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    let exe = std::env::current_exe().context("cannot find the botlab binary")?;
    let mut child = Command::new(exe)
        .args(["serve", "--bind", "127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("cannot start botlab serve")?;
    let stdout = child.stdout.take().context("no stdout")?;
    let pid = child.id();
    let guard = ChildGuard(child);
    let mut first = String::new();
    BufReader::new(stdout).read_line(&mut first)?;
    let Some(addr) = first.trim().strip_prefix("listening on http://") else {
        anyhow::bail!("unexpected first line from the server: {first:?}");
    };
    Ok((guard, addr.to_string(), pid))
}

/// CPU seconds (user + system) of a process, from /proc.
pub fn cpu_seconds(pid: u32) -> anyhow::Result<f64> {
    use anyhow::Context;
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat
        .rsplit_once(')')
        .map(|(_, r)| r)
        .context("unexpected /proc stat")?;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let field = |k: usize| {
        fields
            .get(k)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    // USER_HZ is 100 on Linux.
    Ok((field(11) + field(12)) / 100.0)
}

/// One HTTP/1.1 request to a benchmark's server; the whole response, headers and all.
pub async fn http_request(
    addr: &str,
    method: &str,
    path: &str,
    body: &str,
) -> anyhow::Result<String> {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut stream = tokio::net::TcpStream::connect(addr).await?;
    let request = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(request.as_bytes()).await?;
    let mut response = String::new();
    stream.read_to_string(&mut response).await?;
    Ok(response)
}
