//! `botlab`: the MBot's command line. Benchmark and test tools for the autonomy core.

mod cli;
mod files;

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
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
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

fn main() -> ExitCode {
    let args = Args::parse();
    let outcome = match args.command {
        Command::AstarTest { dir, repeats, json } => cli::astar_test::run(&dir, repeats, json),
        Command::Movingai { map, scen, json } => cli::movingai::run(&map, &scen, json),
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
