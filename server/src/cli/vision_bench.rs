//! `botlab vision-bench`: what perception costs and how well it places crates, measured on the
//! simulator's rendered pixels against its truth.
//!
//! 1. Time: rendering, tag detection and the whole frame (detection, poses, cones, landmarks)
//!    at the camera's resolution on one core.
//! 2. Crate centres: many seeded views of one crate from 0.3 to 1.5 m at oblique angles; the
//!    error of each tag's crate centre (the robot's pose known exactly: this is vision's error).
//! 3. False reports: whole simulated explorations of the warehouse world, the same runtime and
//!    perception thread `serve` runs (SLAM's pose, not the truth), and every confirmed
//!    landmark judged against the world as the course judges a printout.

use crate::config::RobotConfig;
use crate::files::read_world;
use crate::runtime::camera::SimCamera;
use crate::runtime::navigation::Goal;
use crate::runtime::perception::PerceptionWorker;
use crate::runtime::state::NavStatus;
use crate::runtime::{Request, Runtime};
use crate::sim_link::SimLink;
use anyhow::{ensure, Context, Result};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use robot_core::camera::{CameraIntrinsics, CameraMount};
use robot_core::eval::Summary;
use robot_core::exploration::ExplorationState;
use robot_core::geometry::{Point2, Pose2};
use robot_core::perception::image_input::rgb_to_grey;
use robot_core::perception::landmarks::{Landmark, LandmarkKind};
use robot_core::perception::pipeline::Perception;
use robot_core::perception::tags::{TagDetector, TagDetectorConfig};
use robot_core::perception::ConeColour;
use robot_core::sim::camera_view::{CameraView, CameraViewConfig};
use robot_core::sim::{CrateSpec, WorldFile};
use serde::Serialize;
use std::time::{Duration, Instant};

/// `botlab vision-bench`'s arguments.
#[derive(clap::Args, Debug)]
pub struct VisionBenchCli {
    /// Views of a crate for the centre error.
    #[arg(long, default_value_t = 300)]
    views: usize,
    /// Frames timed.
    #[arg(long, default_value_t = 60)]
    frames: usize,
    /// Whole simulated explorations for false reports (0 skips them).
    #[arg(long, default_value_t = 3)]
    runs: u64,
    /// Simulated time each exploration may take, s.
    #[arg(long = "run-time", default_value_t = 240.0)]
    run_time_s: f64,
    /// Simulated time per wall second in the explorations.
    #[arg(long, default_value_t = 2.0)]
    speed: f64,
    /// Seed of the views (the runs use seeds 1…N).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// One JSON object instead of the tables.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Timing {
    width: u32,
    height: u32,
    render_ms: Summary,
    detect_ms: Summary,
    frame_ms: Summary,
}

#[derive(Serialize)]
struct RangeBin {
    from_m: f64,
    to_m: f64,
    tags: usize,
    median_mm: f64,
    p95_mm: f64,
    max_mm: f64,
}

#[derive(Serialize)]
struct Accuracy {
    views: usize,
    /// Views on which at least one tag placed its crate.
    placed_views: usize,
    tags: usize,
    median_mm: f64,
    p95_mm: f64,
    max_mm: f64,
    bins: Vec<RangeBin>,
}

#[derive(Serialize)]
struct Run {
    seed: u64,
    sim_s: f64,
    exploration: String,
    frames: u64,
    confirmed: usize,
    tentative: usize,
    /// Confirmed landmarks where the world has no object, or one already reported: what
    /// costs points in the course.
    false_reports: usize,
    /// Confirmed at an object with an ID missing or a wrong colour.
    incomplete: usize,
    /// Objects of the world confirmed correctly.
    found: usize,
    objects: usize,
    /// Centre errors of the crates found, mm.
    crate_errors_mm: Vec<f64>,
}

#[derive(Serialize)]
struct Report {
    timing: Timing,
    accuracy: Accuracy,
    runs: Vec<Run>,
}

/// Runs the benchmark; true when the targets hold (median ≤ 1 cm, max ≤ 3 cm within 1.5 m, no
/// false report).
pub fn run(cli: VisionBenchCli) -> Result<bool> {
    ensure!(
        cli.views > 0 && cli.views <= 100_000,
        "--views must be 1…100000"
    );
    ensure!(
        cli.frames > 0 && cli.frames <= 10_000,
        "--frames must be 1…10000"
    );
    ensure!(cli.runs <= 100, "--runs must be at most 100");
    ensure!(
        cli.speed.is_finite() && (0.1..=20.0).contains(&cli.speed),
        "--speed must be 0.1…20"
    );
    ensure!(
        cli.run_time_s.is_finite() && (1.0..=3600.0).contains(&cli.run_time_s),
        "--run-time must be 1…3600 s"
    );
    let config = RobotConfig::default();
    let intrinsics = CameraIntrinsics::default();
    let mount = config.camera.mount;
    let timing = timing(&config, intrinsics, mount, cli.frames)?;
    if !cli.json {
        println!(
            "time per frame at {} × {} px, one core: render median {:.1} ms, tag detection {:.1} ms, whole frame {:.1} ms",
            timing.width, timing.height, timing.render_ms.median, timing.detect_ms.median, timing.frame_ms.median
        );
    }
    let accuracy = accuracy(&config, intrinsics, mount, cli.views, cli.seed)?;
    if !cli.json {
        println!(
            "crate centres, {} views, {} tags placed ({} views with one): median {:.1} mm, p95 {:.1} mm, max {:.1} mm (targets: median ≤ 10, max ≤ 30)",
            accuracy.views, accuracy.tags, accuracy.placed_views, accuracy.median_mm, accuracy.p95_mm, accuracy.max_mm
        );
        for b in &accuracy.bins {
            println!(
                "  {:.2}–{:.2} m: {:4} tags, median {:5.1} mm, p95 {:5.1} mm, max {:5.1} mm",
                b.from_m, b.to_m, b.tags, b.median_mm, b.p95_mm, b.max_mm
            );
        }
    }
    let mut runs = Vec::new();
    for seed in 1..=cli.runs {
        let run = exploration(&config, seed, cli.speed, cli.run_time_s)?;
        if !cli.json {
            println!(
                "run seed {}: {} after {:.0} s, {} frames; {} of {} objects confirmed right, {} incomplete, {} false reports, {} tentative; crate errors {:?} mm",
                run.seed, run.exploration, run.sim_s, run.frames, run.found, run.objects, run.incomplete, run.false_reports, run.tentative,
                run.crate_errors_mm.iter().map(|e| e.round()).collect::<Vec<_>>()
            );
        }
        runs.push(run);
    }
    let passed = accuracy.median_mm <= 10.0
        && accuracy.max_mm <= 30.0
        && runs.iter().all(|r| r.false_reports == 0);
    if cli.json {
        println!(
            "{}",
            serde_json::to_string(&Report {
                timing,
                accuracy,
                runs
            })?
        );
    }
    Ok(passed)
}

fn timing(
    config: &RobotConfig,
    intrinsics: CameraIntrinsics,
    mount: CameraMount,
    frames: usize,
) -> Result<Timing> {
    let world = read_world("warehouse")?;
    let view_config = CameraViewConfig {
        threads: 1,
        ..config.camera.sim
    };
    let view = CameraView::new(&world, intrinsics, mount, view_config)?;
    let mut detector = TagDetector::new(TagDetectorConfig::default())?;
    let mut perception = Perception::new(config.perception.clone(), intrinsics, mount)?;
    let mut rng = StdRng::seed_from_u64(7);
    let (mut render, mut detect, mut whole) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..frames {
        // A turn on the spot at the start: crates come and go through the view.
        let pose = Pose2::new(
            world.start.x,
            world.start.y,
            world.start.theta + i as f64 * 0.1 - 0.6,
        );
        let started = Instant::now();
        let image = view.render(pose, &mut rng);
        render.push(ms(started));
        let grey = rgb_to_grey(&image);
        let started = Instant::now();
        detector.detect(&grey)?;
        detect.push(ms(started));
        let started = Instant::now();
        perception.process(i as u64, i as f64 * 0.1, &image, pose);
        whole.push(ms(started));
    }
    Ok(Timing {
        width: intrinsics.width,
        height: intrinsics.height,
        render_ms: Summary::of(&render).context("no frames")?,
        detect_ms: Summary::of(&detect).context("no frames")?,
        frame_ms: Summary::of(&whole).context("no frames")?,
    })
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// Ranges the accuracy is binned by, m (camera to tag).
const BINS: [f64; 4] = [0.3, 0.75, 1.1, 1.5];

fn accuracy(
    config: &RobotConfig,
    intrinsics: CameraIntrinsics,
    mount: CameraMount,
    views: usize,
    seed: u64,
) -> Result<Accuracy> {
    let mut rng = StdRng::seed_from_u64(seed);
    let size = config.perception.crate_size_m;
    let tag = config.perception.tag_size_m;
    // One crate at the origin, its front (+x) and left (+y) faces tagged; the robot moves.
    let text = format!(
        "start 0 0 0\nwall -5 -5 5 -5\nwall 5 -5 5 5\nwall 5 5 -5 5\nwall -5 5 -5 -5\n\
         crate 0 0 0 {size} {tag} 0 1 red\n"
    );
    let world = WorldFile::parse(&text)?;
    let view_config = CameraViewConfig {
        threads: 1,
        ..config.camera.sim
    };
    let view = CameraView::new(&world, intrinsics, mount, view_config)?;
    let centre = Point2::new(0.0, 0.0);
    let mut perception = Perception::new(config.perception.clone(), intrinsics, mount)?;
    let mut errors: Vec<(f64, f64)> = Vec::new();
    let mut placed_views = 0;
    for v in 0..views {
        let range = rng.random_range(BINS[0]..BINS[3]);
        // Seen from up to 50° off the front face's normal, the crate anywhere across the view.
        let look = rng.random_range(-50f64..50.0).to_radians();
        let reach = range + size / 2.0 + mount.position_m[0];
        let bearing = rng.random_range(-20f64..20.0).to_radians();
        let robot = Pose2::new(
            reach * look.cos(),
            reach * look.sin(),
            look + std::f64::consts::PI + bearing,
        );
        let image = view.render(robot, &mut rng);
        // Only each frame's placements are measured here, not the landmarks they build.
        let found = perception.process(v as u64, 0.0, &image, robot);
        let mut placed = false;
        for t in &found.tags {
            let (Some([x, y]), Some(pose)) = (t.crate_centre, &t.pose) else {
                continue;
            };
            let error_mm = Point2::new(x, y).distance_to(centre) * 1e3;
            errors.push((pose.translation_m.norm(), error_mm));
            placed = true;
        }
        placed_views += usize::from(placed);
    }
    let stats = |e: &[f64]| -> (f64, f64, f64) {
        let mut e = e.to_vec();
        e.sort_by(f64::total_cmp);
        let q = |p: f64| {
            e.get(((e.len() as f64 - 1.0) * p).round() as usize)
                .copied()
                .unwrap_or(f64::NAN)
        };
        (q(0.5), q(0.95), e.last().copied().unwrap_or(f64::NAN))
    };
    let all: Vec<f64> = errors.iter().map(|e| e.1).collect();
    let (median_mm, p95_mm, max_mm) = stats(&all);
    let bins = BINS
        .windows(2)
        .map(|w| {
            let e: Vec<f64> = errors
                .iter()
                .filter(|(r, _)| (w[0]..w[1]).contains(r))
                .map(|e| e.1)
                .collect();
            let (median_mm, p95_mm, max_mm) = stats(&e);
            RangeBin {
                from_m: w[0],
                to_m: w[1],
                tags: e.len(),
                median_mm,
                p95_mm,
                max_mm,
            }
        })
        .collect();
    Ok(Accuracy {
        views,
        placed_views,
        tags: errors.len(),
        median_mm,
        p95_mm,
        max_mm,
        bins,
    })
}

/// The longest a tour's leg may take, s of robot time.
const TOUR_LEG_S: f64 = 30.0;

/// Where to look from: 0.6 m in front of each tagged face of every crate and of every cone,
/// facing it.
fn tour(world: &WorldFile, crate_size_m: f64) -> Vec<Goal> {
    let standoff = 0.6;
    let facing = |target: Point2, direction: f64, reach: f64| Goal {
        position: Point2::new(
            target.x + reach * direction.cos(),
            target.y + reach * direction.sin(),
        ),
        theta: Some(direction + std::f64::consts::PI),
    };
    let faces = world.crates.iter().flat_map(|c| {
        [0.0, std::f64::consts::FRAC_PI_2].map(|side| {
            facing(
                c.centre,
                c.heading_rad + side,
                crate_size_m / 2.0 + standoff,
            )
        })
    });
    let cones = world.cones.iter().map(|c| {
        let towards_start = (world.start.y - c.position.y).atan2(world.start.x - c.position.x);
        facing(c.position, towards_start, standoff)
    });
    faces.chain(cones).collect()
}

/// How close a confirmed landmark must be to its object to count as it: the course's outer
/// scoring ring.
const MATCH_M: f64 = 0.15;

fn exploration(config: &RobotConfig, seed: u64, speed: f64, run_time_s: f64) -> Result<Run> {
    let world = read_world("warehouse")?;
    let mut config = config.clone();
    config.sim.seed = seed;
    config.firmware.calibration = config.sim.calibrated_firmware().calibration;
    let intrinsics = CameraIntrinsics::default();
    let view = CameraView::new(&world, intrinsics, config.camera.mount, config.camera.sim)?;
    let link = SimLink::start(
        world.clone(),
        config.geometry(),
        config.sim,
        config.firmware,
        speed,
    );
    let runtime = Runtime::start(Box::new(link), config.runtime.clone(), &config.firmware)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let (status, landmarks) = rt.block_on(async {
        let camera = SimCamera::new(view, seed, runtime.streams.pose.clone());
        let (_worker, streams) = PerceptionWorker::start(
            Box::new(camera),
            config.perception.clone(),
            config.camera.mount,
            runtime.streams.pose.clone(),
        )?;
        tokio::time::sleep(Duration::from_secs_f64(1.0 / speed)).await;
        runtime
            .request(Request::ExplorationStart)
            .await
            .map_err(|e| anyhow::anyhow!(e.message))?;
        let time_s = || runtime.streams.status.borrow().time_s;
        loop {
            tokio::time::sleep(Duration::from_millis(200)).await;
            let s = runtime.streams.status.borrow().clone();
            if s.exploration.state.is_some_and(ExplorationState::is_final) || s.time_s > run_time_s
            {
                break;
            }
        }
        // The warehouse is small: exploring it sees little from close by. Then a tour past
        // every tagged face and drop-off, as a robot looking for them would drive.
        for goal in tour(&world, config.perception.crate_size_m) {
            if time_s() > run_time_s {
                break;
            }
            if runtime.request(|r| Request::Goal(goal, r)).await.is_err() {
                continue;
            }
            let started = time_s();
            loop {
                tokio::time::sleep(Duration::from_millis(100)).await;
                let s = runtime.streams.status.borrow().clone();
                let driving = matches!(s.navigation, NavStatus::Following { .. });
                if !driving || s.time_s > started + TOUR_LEG_S || s.time_s > run_time_s {
                    break;
                }
            }
            // A look from there before the next leg.
            tokio::time::sleep(Duration::from_secs_f64(1.0 / speed)).await;
        }
        let s = runtime.streams.status.borrow().clone();
        runtime.shutdown().await;
        let landmarks = streams.landmarks.borrow().clone();
        anyhow::Ok((s, landmarks))
    })?;
    let confirmed: Vec<&Landmark> = landmarks.landmarks.iter().filter(|l| l.confirmed).collect();
    let j = judge(&world, &confirmed);
    Ok(Run {
        seed,
        sim_s: status.time_s,
        exploration: status
            .exploration
            .state
            .map_or("NONE", ExplorationState::name)
            .into(),
        frames: landmarks.frames,
        confirmed: confirmed.len(),
        tentative: landmarks.landmarks.len() - confirmed.len(),
        false_reports: j.false_reports,
        incomplete: j.incomplete,
        found: j.found,
        objects: world.crates.len() + world.cones.len(),
        crate_errors_mm: j.crate_errors_mm,
    })
}

/// How confirmed landmarks compare with the world's objects.
#[derive(Debug, Default, PartialEq)]
struct Judgement {
    /// Objects confirmed with the right IDs and colour within [`MATCH_M`].
    found: usize,
    /// At an object, but with an ID missing or a wrong colour: no points, no penalty.
    incomplete: usize,
    /// Where there is no object, or an object reported twice: a false detection.
    false_reports: usize,
    /// Centre errors of the crates found, mm.
    crate_errors_mm: Vec<f64>,
}

/// Judges confirmed landmarks as the course judges a printout: each object once.
fn judge(world: &WorldFile, confirmed: &[&Landmark]) -> Judgement {
    let crates = world.crates.len();
    let mut used = vec![false; crates + world.cones.len()];
    let mut j = Judgement::default();
    for l in confirmed {
        // The nearest unused object of the landmark's kind within reach, and whether it is
        // exactly what the landmark says.
        let nearest = match &l.kind {
            LandmarkKind::Crate { ids, colour } => world
                .crates
                .iter()
                .enumerate()
                .filter(|(i, c)| !used[*i] && c.centre.distance_to(l.mean) <= MATCH_M)
                .min_by(|a, b| {
                    a.1.centre
                        .distance_to(l.mean)
                        .total_cmp(&b.1.centre.distance_to(l.mean))
                })
                .map(|(i, c)| {
                    (
                        i,
                        crate_matches(c, ids, *colour),
                        Some(c.centre.distance_to(l.mean)),
                    )
                }),
            LandmarkKind::Cone { colour } => world
                .cones
                .iter()
                .enumerate()
                .filter(|(i, c)| !used[crates + i] && c.position.distance_to(l.mean) <= MATCH_M)
                .min_by(|a, b| {
                    a.1.position
                        .distance_to(l.mean)
                        .total_cmp(&b.1.position.distance_to(l.mean))
                })
                .map(|(i, c)| (crates + i, c.colour == *colour, None)),
        };
        match nearest {
            Some((i, true, error)) => {
                used[i] = true;
                j.found += 1;
                j.crate_errors_mm.extend(error.map(|e| e * 1e3));
            }
            Some((i, false, _)) => {
                used[i] = true;
                j.incomplete += 1;
            }
            None => j.false_reports += 1,
        }
    }
    j
}

fn crate_matches(c: &CrateSpec, ids: &[u32], colour: Option<ConeColour>) -> bool {
    let mut want = c.tag_ids.to_vec();
    want.sort_unstable();
    ids == want.as_slice() && colour == Some(c.cone)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn landmark(kind: LandmarkKind, x: f64, y: f64) -> Landmark {
        Landmark {
            id: 0,
            kind,
            mean: Point2::new(x, y),
            std_m: 0.01,
            covariance_m2: [[1e-4, 0.0], [0.0, 1e-4]],
            sightings: 10,
            frames: 10,
            outliers: 0,
            first_seen_s: 0.0,
            last_seen_s: 1.0,
            confirmed: true,
        }
    }

    #[test]
    fn the_judge_counts_what_the_course_counts() {
        let world = read_world("warehouse").expect("built in");
        let c = &world.crates[0];
        let right = LandmarkKind::Crate {
            ids: c.tag_ids.to_vec(),
            colour: Some(c.cone),
        };
        let one_id = LandmarkKind::Crate {
            ids: vec![c.tag_ids[0]],
            colour: Some(c.cone),
        };
        let exact = landmark(right.clone(), c.centre.x + 0.01, c.centre.y);
        let twice = landmark(right.clone(), c.centre.x, c.centre.y);
        let nowhere = landmark(right, c.centre.x + 1.0, c.centre.y + 1.0);
        let j = judge(&world, &[&exact, &twice, &nowhere]);
        assert_eq!((j.found, j.incomplete, j.false_reports), (1, 0, 2));
        assert!((j.crate_errors_mm[0] - 10.0).abs() < 1e-6);
        let partial = landmark(one_id, c.centre.x, c.centre.y);
        let j = judge(&world, &[&partial]);
        assert_eq!((j.found, j.incomplete, j.false_reports), (0, 1, 0));
    }
}
