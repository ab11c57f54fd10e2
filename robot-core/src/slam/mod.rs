//! SLAM in the course's four modes: mapping-only (poses from ground truth), action-only
//! (poses from the action model alone), localization-only (on a given map), and full SLAM (the
//! first scan builds the map; then each scan is localized against the map and added to it).

pub mod latency;
pub mod loop_closure;
pub mod pose_graph;
pub mod prepare;

use crate::geometry::Pose2;
use crate::grid::OccupancyGrid;
use crate::localization::{
    EndpointModel, LikelihoodField, OdometryModel, OdometryModelConfig, Particle, ParticleFilter,
    ParticleFilterConfig, PreparedScan, SensorModel, SensorModelConfig, SensorModelKind,
};
use crate::mapping::{Mapper, MapperConfig};
use crate::scan::{pose_at, LidarScan, StampedPose};
pub use latency::{estimate_scan_latency, ScanLatency, ScanLatencyConfig, ScanLatencyError};
use loop_closure::{close_loops, LoopClosureConfig};
pub use prepare::{prepare, Preparation, PreparedLog};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The closed set of SLAM modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SlamMode {
    /// Build a map from ground-truth poses.
    MappingOnly,
    /// Poses from odometry through the action model, no sensor update; builds a map.
    ActionOnly,
    /// Localize on a fixed, given map.
    LocalizationOnly,
    /// Localize on the map built so far, then add the scan to it.
    #[default]
    Full,
}

impl SlamMode {
    /// The mode's name on the command line and in the API.
    pub fn name(self) -> &'static str {
        match self {
            SlamMode::MappingOnly => "mapping-only",
            SlamMode::ActionOnly => "action-only",
            SlamMode::LocalizationOnly => "localization-only",
            SlamMode::Full => "full",
        }
    }

    /// Whether this mode adds scans to the map.
    pub fn updates_map(self) -> bool {
        self != SlamMode::LocalizationOnly
    }
}

/// Parameters of SLAM: those of its parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlamConfig {
    /// The log-odds mapper.
    pub mapper: MapperConfig,
    /// The sensor model.
    pub sensor: SensorModelConfig,
    /// The action model.
    pub motion: OdometryModelConfig,
    /// The particle filter.
    pub filter: ParticleFilterConfig,
    /// Loop closure after a full-SLAM replay ([`replay`]).
    pub loop_closure: LoopClosureConfig,
    /// Whether [`replay`] closes loops in full mode.
    pub close_loops: bool,
    /// Refine each estimate by scan matching on the smoothed likelihood field within this
    /// window (metres, and a tenth of it in radians), shifting the particles with it; `None`
    /// keeps the filter's mean. On the benchmark's SICK logs it keeps the filter from lagging
    /// and jumping along corridors (at 0.05 m, Intel's relations error is 0.03–0.06 m over four
    /// seeds where the plain mean gives 0.08–2.1 m); on the MBot's Sweep logs and in the
    /// simulator the plain mean is a little better (drive-square 0.049 against 0.054 m).
    pub refine_window_m: Option<f64>,
    /// When the map explains a scan this badly at the filter's estimate (mean log-likelihood
    /// per beam in nats: 0 when every end point lies on an obstacle, ln z_rand ≈ −2.3 when
    /// none is near one), the map there disagrees with what the robot sees: it came back to a
    /// place mapped with drift, or the place changed. The estimate then follows the odometry
    /// instead of being held back by the wrong map (in full mode the scans it adds then make
    /// the map agree again). Not after a global start, whose cloud must be free to move to
    /// where the map fits. `None` always trusts the map.
    pub map_conflict_below_nats: Option<f64>,
}

impl Default for SlamConfig {
    fn default() -> Self {
        Self {
            mapper: MapperConfig::default(),
            sensor: SensorModelConfig::default(),
            motion: OdometryModelConfig::default(),
            filter: ParticleFilterConfig::default(),
            loop_closure: LoopClosureConfig::default(),
            close_loops: true,
            refine_window_m: None,
            map_conflict_below_nats: Some(-1.5),
        }
    }
}

/// A configuration SLAM cannot work with: which field, and why.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("SLAM config: {0}")]
pub struct SlamConfigError(&'static str);

impl SlamConfig {
    /// Checks every part: a config from a file must pass this before SLAM runs on it (zero
    /// or huge σ, windows and counts would give NaN weights or unbounded work).
    pub fn validate(&self) -> Result<(), SlamConfigError> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        let checks: [(bool, &'static str); 22] = [
            (
                self.mapper.k_hit >= 0 && self.mapper.k_miss >= 0,
                "mapper.k_hit and k_miss must be ≥ 0",
            ),
            (
                positive(f64::from(self.mapper.max_range_m)) && self.mapper.max_range_m <= 1000.0,
                "mapper.max_range_m must be in (0, 1000]",
            ),
            (
                non_negative(f64::from(self.mapper.min_range_m)),
                "mapper.min_range_m must be ≥ 0",
            ),
            (
                (1..=1000).contains(&self.sensor.beam_stride),
                "sensor.beam_stride must be in 1…1000",
            ),
            (
                positive(f64::from(self.sensor.max_range_m)),
                "sensor.max_range_m must be > 0",
            ),
            (
                positive(self.sensor.sigma_hit_m) && self.sensor.sigma_hit_m <= 1.0,
                "sensor.sigma_hit_m must be in (0, 1] m",
            ),
            (
                non_negative(self.sensor.z_hit) && positive(self.sensor.z_rand),
                "sensor.z_hit must be ≥ 0 and z_rand > 0",
            ),
            (
                positive(self.sensor.beam_weight),
                "sensor.beam_weight must be > 0",
            ),
            (
                non_negative(self.motion.k1) && non_negative(self.motion.k2),
                "motion.k1 and k2 must be ≥ 0",
            ),
            (
                non_negative(self.motion.min_translation_m),
                "motion.min_translation_m must be ≥ 0",
            ),
            (
                (1..=10_000_000).contains(&self.filter.particles),
                "filter.particles must be in 1…10,000,000",
            ),
            (
                non_negative(self.filter.resample_below_fraction),
                "filter.resample_below_fraction must be ≥ 0",
            ),
            (
                non_negative(self.filter.initial_sigma_xy_m)
                    && non_negative(self.filter.initial_sigma_theta_rad),
                "filter.initial_sigma_* must be ≥ 0",
            ),
            (
                (0.0..=1.0).contains(&self.filter.alpha_slow)
                    && (0.0..=1.0).contains(&self.filter.alpha_fast),
                "filter.alpha_slow and alpha_fast must be in [0, 1]",
            ),
            (
                positive(self.loop_closure.keyframe_distance_m)
                    && positive(self.loop_closure.keyframe_rotation_rad),
                "loop_closure.keyframe_* must be > 0",
            ),
            (
                non_negative(self.loop_closure.min_loop_travel_m)
                    && positive(self.loop_closure.search_radius_m),
                "loop_closure.min_loop_travel_m ≥ 0, search_radius_m > 0",
            ),
            (
                positive(self.loop_closure.window_xy_m) && self.loop_closure.window_xy_m <= 20.0,
                "loop_closure.window_xy_m must be in (0, 20] m",
            ),
            (
                positive(self.loop_closure.window_theta_rad)
                    && self.loop_closure.window_theta_rad <= std::f64::consts::PI,
                "loop_closure.window_theta_rad must be in (0, π]",
            ),
            (
                self.loop_closure.attempt_every >= 1 && self.loop_closure.submap_keyframes <= 1000,
                "loop_closure.attempt_every ≥ 1, submap_keyframes ≤ 1000",
            ),
            (
                self.loop_closure.closure_robust_scale.is_none_or(positive)
                    && positive(self.loop_closure.max_chi2_increase),
                "loop_closure.closure_robust_scale and max_chi2_increase must be > 0",
            ),
            (
                self.refine_window_m.is_none_or(|w| positive(w) && w <= 1.0),
                "refine_window_m must be in (0, 1] m",
            ),
            (
                self.map_conflict_below_nats
                    .is_none_or(|v| v < 0.0 && v > self.sensor.z_rand.ln()),
                "map_conflict_below_nats must be in (ln sensor.z_rand, 0)",
            ),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some(&(_, message)) => Err(SlamConfigError(message)),
            None => Ok(()),
        }
    }
}

/// Why a scan could not be processed. The scan is skipped; SLAM carries on with the next.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SlamError {
    /// No odometry covers the scan's time.
    #[error("no odometry at t = {0} µs")]
    NoOdometry(i64),
    /// The odometry at the scan's time is not a finite pose.
    #[error("odometry at t = {0} µs is not finite")]
    BadOdometry(i64),
    /// Mapping-only mode needs a ground-truth pose at the scan's time.
    #[error("no ground-truth pose at t = {0} µs")]
    NoTruth(i64),
}

/// A cloud of particles within this RMS distance of their mean has settled on one pose,
/// metres (a tracking cloud spreads a few centimetres, a global one metres).
const SETTLED_SPREAD_M: f64 = 0.5;

/// The SLAM state: map, particles, and the last estimate.
#[derive(Debug, Clone)]
pub struct Slam {
    mode: SlamMode,
    config: SlamConfig,
    map: OccupancyGrid,
    field: Option<LikelihoodField>,
    filter: ParticleFilter,
    mapper: Mapper,
    motion: OdometryModel,
    initial_pose: Pose2,
    /// Whether the particles were spread over the map instead of around `initial_pose`.
    global: bool,
    /// The last estimate and the odometry pose at its time.
    last: Option<(StampedPose, Pose2)>,
    /// Scans the map disagreed with (see `SlamConfig::map_conflict_below_nats`).
    conflicts: usize,
}

impl Slam {
    /// SLAM on `map` (the given map in localization-only mode, else an empty grid of the area
    /// to map), starting at `initial_pose`.
    pub fn new(
        mode: SlamMode,
        config: SlamConfig,
        map: OccupancyGrid,
        initial_pose: Pose2,
    ) -> Self {
        let mut filter = ParticleFilter::new(config.filter.clone());
        filter.initialize_at(initial_pose);
        let field = (config.sensor.kind == SensorModelKind::LikelihoodField
            && matches!(mode, SlamMode::LocalizationOnly | SlamMode::Full))
        .then(|| LikelihoodField::new(&map, config.sensor.clone()));
        Self {
            mode,
            mapper: Mapper::new(config.mapper.clone()),
            motion: OdometryModel::new(config.motion.clone()),
            config,
            map,
            field,
            filter,
            initial_pose,
            global: false,
            last: None,
            conflicts: 0,
        }
    }

    /// The mode.
    pub fn mode(&self) -> SlamMode {
        self.mode
    }

    /// The map.
    pub fn map(&self) -> &OccupancyGrid {
        &self.map
    }

    /// The particles.
    pub fn particles(&self) -> &[Particle] {
        self.filter.particles()
    }

    /// Scans so far whose estimate followed the odometry because the map disagreed with them.
    pub fn map_conflicts(&self) -> usize {
        self.conflicts
    }

    /// The effective sample size of the particles.
    pub fn n_eff(&self) -> f64 {
        self.filter.n_eff()
    }

    /// Starts global localization over the free space of the current map.
    pub fn localize_globally(&mut self) {
        self.filter.initialize_global(&self.map);
        self.global = true;
    }

    /// Processes one scan. `odometry` is the time-sorted odometry trajectory (it must cover the
    /// scan), `truth` the ground truth (needed in mapping-only mode). Returns the pose estimate
    /// at the scan's last beam.
    pub fn process(
        &mut self,
        scan: &LidarScan,
        odometry: &[StampedPose],
        truth: Option<&[StampedPose]>,
    ) -> Result<StampedPose, SlamError> {
        let time_us = scan.time_span_us().1;
        let odom = pose_at(odometry, time_us).ok_or(SlamError::NoOdometry(time_us))?;
        if !(odom.position().is_finite() && odom.theta.is_finite()) {
            return Err(SlamError::BadOdometry(time_us));
        }
        let truth_now = truth.and_then(|t| pose_at(t, time_us));
        if self.mode == SlamMode::MappingOnly && truth_now.is_none() {
            return Err(SlamError::NoTruth(time_us));
        }
        let localizing = matches!(self.mode, SlamMode::LocalizationOnly | SlamMode::Full);
        let pose = match (self.last, self.mode) {
            (_, SlamMode::MappingOnly) => truth_now.unwrap_or(self.initial_pose),
            // A global start weighs the very first scan; a known one just takes the pose.
            (None, _) if !(localizing && self.global) => self.initial_pose,
            (Some((_, last_odom)), SlamMode::ActionOnly) => {
                self.filter.predict(last_odom, odom, &self.motion)
            }
            (last, _) => {
                let last_odom = last.map_or(odom, |(_, o)| o);
                let c = &self.config.sensor;
                let prepared = PreparedScan::new(
                    scan,
                    time_us,
                    |t| pose_at(odometry, t),
                    c.beam_stride,
                    c.max_range_m,
                );
                // The field is kept exactly when it is the configured model (and the mode
                // localizes); the endpoint model reads the map as it is now.
                let sensor = match &self.field {
                    Some(field) => ScanModel::LikelihoodField(field),
                    None => ScanModel::Endpoint(EndpointModel::new(&self.map, c)),
                };
                let mean = self
                    .filter
                    .update(last_odom, odom, &prepared, &self.motion, &sensor);
                // Only the likelihood field says how well the map explains a scan, and only a
                // cloud settled around a known start has an estimate the map can disagree
                // with.
                let corrected = self.field.as_ref().and_then(|field| {
                    let conflict = last
                        .zip(self.config.map_conflict_below_nats)
                        .filter(|_| !self.global)
                        .and_then(|((previous, _), below)| {
                            (field.mean_beam_log_likelihood(mean, &prepared) < below
                                && self.filter.spread_m() < SETTLED_SPREAD_M)
                                .then(|| previous.pose.compose(last_odom.between(odom)))
                        });
                    match (conflict, self.config.refine_window_m) {
                        (Some(predicted), _) => {
                            self.conflicts += 1;
                            Some(predicted)
                        }
                        (None, Some(w)) => Some(field.refine(mean, &prepared, w, w / 10.0)),
                        (None, None) => None,
                    }
                });
                match corrected {
                    Some(pose) => {
                        self.filter.shift(mean, pose);
                        pose
                    }
                    None => mean,
                }
            }
        };
        let estimate = StampedPose { time_us, pose };
        if self.mode.updates_map() {
            let from = self.last.map_or(estimate, |(e, _)| e);
            self.mapper.update(&mut self.map, scan, &from, &estimate);
            if let Some(field) = &mut self.field {
                // The cells the mapper touched, plus the 4σ the field spreads each obstacle.
                let reach = f64::from(self.config.mapper.max_range_m)
                    + from.pose.position().distance_to(pose.position())
                    + 4.0 * self.config.sensor.sigma_hit_m
                    + self.map.resolution_m();
                field.refresh(&self.map, pose.position(), reach);
            }
        }
        self.last = Some((estimate, odom));
        Ok(estimate)
    }
}

/// The sensor model the particles are weighed with, as `SensorModelConfig::kind` chose it:
/// one model behind [`SensorModel`] for the filter, whichever it is.
enum ScanModel<'a> {
    /// The likelihood field SLAM keeps up to date with its map.
    LikelihoodField(&'a LikelihoodField),
    /// The course's endpoint model on the map as it is.
    Endpoint(EndpointModel<'a>),
}

impl SensorModel for ScanModel<'_> {
    fn log_likelihood(&self, pose: Pose2, scan: &PreparedScan) -> f64 {
        match self {
            ScanModel::LikelihoodField(field) => field.log_likelihood(pose, scan),
            ScanModel::Endpoint(endpoint) => endpoint.log_likelihood(pose, scan),
        }
    }
}

/// Where a replay starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start {
    /// At a known pose.
    At(Pose2),
    /// Anywhere in the map's free space (global localization).
    Global,
}

/// The outcome of [`replay`].
#[derive(Debug, Clone)]
pub struct Replay {
    /// One pose per processed scan, at its last beam.
    pub estimates: Vec<StampedPose>,
    /// Scans that could not be processed (no odometry or truth at their time).
    pub skipped: usize,
    /// The final map: the filter's, or in full mode with loop closure one rebuilt from the
    /// corrected poses.
    pub map: OccupancyGrid,
    /// Loops closed (0 without loop closure).
    pub closures: usize,
    /// Scans whose estimate followed the odometry because the map disagreed with them.
    pub map_conflicts: usize,
}

/// Replays a whole log through SLAM; in full mode then closes loops over the trajectory (when
/// `config.close_loops`) and rebuilds the map from the corrected poses.
pub fn replay(
    scans: &[LidarScan],
    odometry: &[StampedPose],
    truth: Option<&[StampedPose]>,
    mode: SlamMode,
    config: SlamConfig,
    map: OccupancyGrid,
    start: Start,
) -> Replay {
    let initial_pose = match start {
        Start::At(pose) => pose,
        Start::Global => Pose2::default(),
    };
    // Loop closure rebuilds the map: from the one given, not from nothing.
    let prior = (mode == SlamMode::Full && config.close_loops).then(|| map.clone());
    let mut slam = Slam::new(mode, config.clone(), map, initial_pose);
    if start == Start::Global {
        slam.localize_globally();
    }
    let mut processed = Vec::with_capacity(scans.len());
    for scan in scans {
        if let Ok(estimate) = slam.process(scan, odometry, truth) {
            processed.push((scan, estimate));
        }
    }
    let skipped = scans.len() - processed.len();
    let Some(mut map) = prior else {
        return Replay {
            estimates: processed.iter().map(|p| p.1).collect(),
            skipped,
            closures: 0,
            map_conflicts: slam.conflicts,
            map: slam.map,
        };
    };
    let closed = close_loops(&processed, odometry, &config.loop_closure);
    let mapper = Mapper::new(config.mapper);
    let mut from: Option<StampedPose> = None;
    for ((scan, _), pose) in processed.iter().zip(&closed.poses) {
        mapper.update(&mut map, scan, &from.unwrap_or(*pose), pose);
        from = Some(*pose);
    }
    Replay {
        estimates: closed.poses,
        skipped,
        map,
        closures: closed.closures,
        map_conflicts: slam.conflicts,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Point2;
    use crate::grid::Cell;
    use crate::test_support::{fill_block, walled_room};

    /// A 6 m × 4 m room with a pillar, at 5 cm.
    fn world() -> OccupancyGrid {
        let mut g = walled_room(120, 80, Point2::new(-3.0, -2.0));
        fill_block(&mut g, 70, 76, 50, 60);
        g
    }

    fn scan(world: &OccupancyGrid, pose: Pose2, time_us: i64) -> LidarScan {
        crate::test_support::synthetic_scan(world, pose, 180, time_us)
    }

    /// A drive around the room with odometry that drifts (5 % long, slight curl).
    fn drive() -> (Vec<StampedPose>, Vec<StampedPose>) {
        let (mut truth, mut odom) = (Pose2::new(-2.0, -1.0, 0.0), Pose2::new(-2.0, -1.0, 0.0));
        let (mut t, mut o) = (Vec::new(), Vec::new());
        for k in 0..80 {
            let step = if k % 20 < 15 {
                Pose2::new(0.05, 0.0, 0.0)
            } else {
                Pose2::new(0.02, 0.0, 0.1)
            };
            t.push(StampedPose {
                time_us: k * 100_000,
                pose: truth,
            });
            o.push(StampedPose {
                time_us: k * 100_000,
                pose: odom,
            });
            truth = truth.compose(step);
            odom = odom.compose(Pose2::new(step.x * 1.05, 0.0, step.theta + 0.004));
        }
        (t, o)
    }

    fn run(mode: SlamMode, map: OccupancyGrid) -> (Vec<f64>, Slam) {
        run_with(mode, SlamConfig::default(), map)
    }

    fn run_with(mode: SlamMode, config: SlamConfig, map: OccupancyGrid) -> (Vec<f64>, Slam) {
        let world = world();
        let (truth, odom) = drive();
        let mut slam = Slam::new(mode, config, map, truth[0].pose);
        let errors = truth
            .iter()
            .map(|t| {
                let estimate = slam
                    .process(&scan(&world, t.pose, t.time_us), &odom, Some(&truth))
                    .expect("covered");
                estimate.pose.position().distance_to(t.pose.position())
            })
            .collect();
        (errors, slam)
    }

    fn empty_map() -> OccupancyGrid {
        OccupancyGrid::new(120, 80, 0.05, Point2::new(-3.0, -2.0)).expect("grid")
    }

    #[test]
    fn full_slam_beats_drifting_odometry() {
        let (errors, slam) = run(SlamMode::Full, empty_map());
        let worst = errors.iter().cloned().fold(0.0, f64::max);
        assert!(worst < 0.05, "full SLAM error up to {worst} m");
        // The map found the pillar.
        assert!(
            slam.map().get(Cell::new(72, 49)).is_some_and(|v| v > 0)
                || slam.map().get(Cell::new(69, 55)).is_some_and(|v| v > 0)
        );
        let (action, _) = run(SlamMode::ActionOnly, empty_map());
        assert!(
            action.last() > Some(&0.1),
            "odometry should drift: {:?}",
            action.last()
        );
    }

    #[test]
    fn localization_only_tracks_on_the_true_map() {
        let (errors, slam) = run(SlamMode::LocalizationOnly, world());
        let worst = errors.iter().cloned().fold(0.0, f64::max);
        assert!(worst < 0.05, "localization error up to {worst} m");
        assert_eq!(
            slam.map(),
            &world(),
            "localization-only must not change the map"
        );
    }

    #[test]
    fn the_endpoint_model_localizes_on_the_true_map_too() {
        let mut config = SlamConfig::default();
        config.sensor.kind = SensorModelKind::Endpoint;
        let (errors, slam) = run_with(SlamMode::LocalizationOnly, config, world());
        let worst = errors.iter().cloned().fold(0.0, f64::max);
        assert!(worst < 0.05, "localization error up to {worst} m");
        let (action, _) = run(SlamMode::ActionOnly, empty_map());
        let last = errors.last().copied().unwrap_or(f64::INFINITY);
        assert!(
            action.last().is_some_and(|&a| last < a),
            "{last} m, odometry alone {action:?}"
        );
        assert_eq!(slam.map(), &world(), "the map is left alone");
    }

    #[test]
    fn on_a_map_that_explains_no_beam_the_estimate_follows_the_odometry() {
        // A stale map: the room 1 m off, so no beam ends within 4σ of one of its walls near
        // the robot; the odometry is exact.
        let world = world();
        let stale = walled_room(120, 80, Point2::new(-2.0, -1.0));
        let track: Vec<StampedPose> = (0..20)
            .map(|k| StampedPose {
                time_us: k * 100_000,
                pose: Pose2::new(-2.0 + 0.03 * k as f64, -1.5, 0.02 * k as f64),
            })
            .collect();
        let run = |map_conflict_below_nats| {
            let config = SlamConfig {
                map_conflict_below_nats,
                ..SlamConfig::default()
            };
            let mut slam = Slam::new(
                SlamMode::LocalizationOnly,
                config,
                stale.clone(),
                track[0].pose,
            );
            let worst = track
                .iter()
                .map(|t| {
                    let estimate = slam
                        .process(&scan(&world, t.pose, t.time_us), &track, None)
                        .expect("covered");
                    estimate.pose.position().distance_to(t.pose.position())
                })
                .fold(0.0, f64::max);
            (worst, slam.map_conflicts())
        };
        let (followed, conflicts) = run(Some(-1.5));
        assert_eq!(conflicts, track.len() - 1);
        assert!(followed < 1e-9, "worst error {followed} m");
        let (wandered, none) = run(None);
        assert_eq!(none, 0);
        assert!(wandered > 1e-4, "{wandered}");
        // A global start must be free to move to where the map fits.
        let mut global = Slam::new(
            SlamMode::LocalizationOnly,
            SlamConfig::default(),
            stale.clone(),
            track[0].pose,
        );
        global.localize_globally();
        for t in &track {
            let _ = global.process(&scan(&world, t.pose, t.time_us), &track, None);
        }
        assert_eq!(global.map_conflicts(), 0);
    }

    #[test]
    fn default_config_validates_and_broken_ones_do_not() {
        assert_eq!(SlamConfig::default().validate(), Ok(()));
        let mut c = SlamConfig::default();
        c.sensor.sigma_hit_m = 0.0;
        assert!(c.validate().is_err());
        let mut c = SlamConfig::default();
        c.loop_closure.window_xy_m = 1e9;
        assert!(c.validate().is_err());
        let mut c = SlamConfig::default();
        c.filter.particles = 0;
        assert!(c.validate().is_err());
        let mut c = SlamConfig::default();
        c.loop_closure.closure_robust_scale = Some(0.0);
        assert!(c.validate().is_err());
        for below in [0.0, f64::NAN, 1.0, -2.4] {
            let c = SlamConfig {
                map_conflict_below_nats: Some(below),
                ..SlamConfig::default()
            };
            assert!(c.validate().is_err(), "{below}");
        }
        for window in [0.0, f64::NAN, 2.0] {
            let c = SlamConfig {
                refine_window_m: Some(window),
                ..SlamConfig::default()
            };
            assert!(c.validate().is_err(), "{window}");
        }
    }

    #[test]
    fn mapping_only_uses_the_truth_and_needs_it() {
        let (errors, _) = run(SlamMode::MappingOnly, empty_map());
        assert!(errors.iter().all(|&e| e < 1e-9));
        let mut slam = Slam::new(
            SlamMode::MappingOnly,
            SlamConfig::default(),
            empty_map(),
            Pose2::default(),
        );
        let (_, odom) = drive();
        let s = scan(&world(), Pose2::default(), 0);
        assert_eq!(slam.process(&s, &odom, None), Err(SlamError::NoTruth(0)));
        let late = scan(&world(), Pose2::default(), 1_000_000_000);
        assert_eq!(
            slam.process(&late, &odom, None),
            Err(SlamError::NoOdometry(1_000_000_000))
        );
    }
}
