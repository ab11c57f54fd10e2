//! The firmware's control tick and the simulator's speed. `cargo bench -p robot-core --bench sim`.
//!
//! - One `Firmware::tick` (odometry, watchdogs, the full wheel speed loop, telemetry), in ns on
//!   this machine; the RP2040 runs it at 220 Hz, a 4545 µs budget.
//! - The simulator in the built-in maze with the lidar on, driving, as a multiple of real time.

use mbot_firmware::protocol::{Imu, Message, Twist2D};
use mbot_firmware::Hardware;
use robot_core::eval::Summary;
use robot_core::robot::RobotGeometry;
use robot_core::sim::{SimConfig, Simulator, WorldFile};
use std::hint::black_box;
use std::time::Instant;

/// A board whose encoders turn at a steady rate, so every tick does the whole loop.
struct SteadyBoard {
    now_us: u64,
    counts: [i64; 2],
}

impl Hardware for SteadyBoard {
    fn now_us(&mut self) -> u64 {
        self.now_us
    }
    fn encoder_counts(&mut self) -> [i64; 2] {
        self.counts
    }
    fn imu(&mut self) -> Option<Imu> {
        Some(Imu {
            gyro: [0.0, 0.0, 0.2],
            ..Default::default()
        })
    }
    fn set_pwm(&mut self, duty: [f32; 2]) {
        black_box(duty);
    }
}

fn firmware_tick_ns() -> Summary {
    let mut fw = mbot_firmware::Firmware::new(SimConfig::default().calibrated_firmware());
    let mut board = SteadyBoard {
        now_us: 0,
        counts: [0; 2],
    };
    let mut per_batch = Vec::new();
    const BATCH: u64 = 10_000;
    for _ in 0..30 {
        let started = Instant::now();
        for _ in 0..BATCH {
            board.now_us += 4545;
            board.counts[0] += 12;
            board.counts[1] -= 11;
            if board.now_us % 100_000 < 4545 {
                fw.handle(&Message::Timesync { utime: 0 }, board.now_us);
                fw.handle(
                    &Message::VelCmd(Twist2D {
                        utime: 0,
                        vx: 0.3,
                        vy: 0.0,
                        wz: 0.2,
                    }),
                    board.now_us,
                );
            }
            black_box(fw.tick(&mut board));
        }
        per_batch.push(started.elapsed().as_secs_f64() * 1e9 / BATCH as f64);
    }
    Summary::of(&per_batch).expect("batches ran")
}

fn simulator_realtime_factor() -> Summary {
    let maze = WorldFile::parse(include_str!("../../static/worlds/maze.world")).expect("maze");
    let config = SimConfig::default();
    let mut factors = Vec::new();
    for run in 0..10 {
        let mut sim = Simulator::new(
            RobotGeometry::default(),
            SimConfig {
                seed: run,
                ..config
            },
            config.calibrated_firmware(),
            maze.world.clone(),
            maze.start,
        );
        let sim_seconds = 20.0;
        let ticks = (sim_seconds * config.tick_hz) as usize;
        let mut beams = 0usize;
        let started = Instant::now();
        for k in 0..ticks {
            if k % 11 == 0 {
                let now = sim.time_us();
                sim.send(&Message::Timesync { utime: now });
                // Turn on the spot: the lidar keeps sweeping walls, nothing collides.
                sim.send(&Message::VelCmd(Twist2D {
                    utime: now,
                    vx: 0.0,
                    vy: 0.0,
                    wz: 1.0,
                }));
            }
            if let Some(scan) = sim.step().scan {
                beams += scan.beams.len();
            }
        }
        let wall = started.elapsed().as_secs_f64();
        assert!(beams > 150 * 360, "the lidar ran: {beams} beams");
        factors.push(sim_seconds / wall);
    }
    Summary::of(&factors).expect("runs ran")
}

fn main() {
    let tick = firmware_tick_ns();
    println!(
        "firmware tick (host):  median {:.0} ns, mean {:.0} ns, max {:.0} ns per tick",
        tick.median, tick.mean, tick.max
    );
    let rt = simulator_realtime_factor();
    println!(
        "simulator, maze, lidar on (220 Hz firmware, 5 physics steps a tick, 2880 beams/s): median {:.0}× real time (min {:.0}×, max {:.0}×)",
        rt.median, rt.min, rt.max
    );
}
