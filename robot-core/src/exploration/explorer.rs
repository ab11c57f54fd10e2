//! The exploration state machine of the seed report: INITIALIZING → EXPLORING_MAP →
//! RETURNING_HOME → COMPLETED_EXPLORATION, or FAILED_EXPLORATION when neither a frontier nor the
//! way home can be reached. It decides where to go; a navigator plans and drives there and
//! reports back.

use super::frontiers::{find_frontiers, Frontier, FrontierConfig};
use crate::geometry::{Point2, Pose2};
use crate::grid::OccupancyGrid;
use mbot_firmware::bounds::{check, OutOfRange};
use serde::{Deserialize, Serialize};

/// The states, with the LCM `exploration_status_t` codes. Serialised by [`Self::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExplorationState {
    /// Waiting for the first map.
    Initializing,
    /// Driving to frontiers.
    ExploringMap,
    /// No frontier left: going back to the start.
    ReturningHome,
    /// Home, the map complete.
    CompletedExploration,
    /// Stuck: no frontier and no way home.
    FailedExploration,
}

impl ExplorationState {
    /// The LCM `exploration_status_t.state` code.
    pub fn code(self) -> i8 {
        match self {
            ExplorationState::Initializing => 0,
            ExplorationState::ExploringMap => 1,
            ExplorationState::ReturningHome => 2,
            ExplorationState::CompletedExploration => 3,
            ExplorationState::FailedExploration => 4,
        }
    }

    /// The name the API and the course use: `COMPLETED_EXPLORATION`, …
    pub fn name(self) -> &'static str {
        match self {
            ExplorationState::Initializing => "INITIALIZING",
            ExplorationState::ExploringMap => "EXPLORING_MAP",
            ExplorationState::ReturningHome => "RETURNING_HOME",
            ExplorationState::CompletedExploration => "COMPLETED_EXPLORATION",
            ExplorationState::FailedExploration => "FAILED_EXPLORATION",
        }
    }

    /// The LCM `exploration_status_t.status` code: in progress 0, complete 1, failed 2.
    pub fn status_code(self) -> i8 {
        match self {
            ExplorationState::CompletedExploration => 1,
            ExplorationState::FailedExploration => 2,
            _ => 0,
        }
    }

    /// Whether the machine has stopped.
    pub fn is_final(self) -> bool {
        matches!(
            self,
            ExplorationState::CompletedExploration | ExplorationState::FailedExploration
        )
    }
}

impl Serialize for ExplorationState {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

/// Explorer settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExplorerConfig {
    /// Frontier detection.
    pub frontiers: FrontierConfig,
    /// Time to wait for SLAM's first maps before choosing a frontier, s.
    pub initializing_s: f64,
    /// Home is reached within this distance, m.
    pub home_tolerance_m: f64,
    /// A frontier whose approach gains less than `progress_min_m` in this long is blacklisted, s.
    pub progress_timeout_s: f64,
    /// See `progress_timeout_s`, m.
    pub progress_min_m: f64,
    /// Frontiers whose goal lies this close to a blacklisted one are skipped, m.
    pub blacklist_radius_m: f64,
    /// The chosen frontier counts as gone when no frontier's goal is this close to it, m.
    pub same_frontier_m: f64,
    /// Attempts at the way home before giving up.
    pub home_attempts: u32,
}

impl Default for ExplorerConfig {
    fn default() -> Self {
        ExplorerConfig {
            frontiers: FrontierConfig::default(),
            initializing_s: 1.0,
            home_tolerance_m: 0.05,
            progress_timeout_s: 15.0,
            progress_min_m: 0.1,
            blacklist_radius_m: 0.25,
            same_frontier_m: 0.3,
            home_attempts: 5,
        }
    }
}

/// What the navigator reports about the goal it was last given.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NavFeedback {
    /// No goal, or the goal was cancelled.
    Idle,
    /// On its way.
    Following,
    /// Arrived.
    Reached,
    /// No path, or the path was blocked.
    Failed,
    /// The map changed and put the goal itself too close to a wall.
    GoalLost,
}

/// What the explorer wants done.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ExplorerCommand {
    /// Carry on.
    Continue,
    /// Navigate to this point (with this heading, if any).
    GoTo(Point2, Option<f64>),
    /// Stop driving.
    Stop,
}

/// A state change and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Transition {
    /// Time of the change, s.
    pub time_s: f64,
    /// The state left.
    pub from: ExplorationState,
    /// The state entered.
    pub to: ExplorationState,
    /// Why.
    pub reason: String,
}

/// The explorer.
#[derive(Debug, Clone)]
pub struct Explorer {
    config: ExplorerConfig,
    state: ExplorationState,
    started_s: Option<f64>,
    home: Pose2,
    target: Option<Point2>,
    frontiers: Vec<Frontier>,
    blacklist: Vec<Point2>,
    transitions: Vec<Transition>,
    /// Best distance to the target so far and when it was reached.
    progress: Option<(f64, f64)>,
    home_attempts: u32,
    /// Detection times, ms.
    detection_ms: Vec<f64>,
}

impl Explorer {
    /// An explorer that starts from `home` (the first SLAM pose).
    pub fn new(config: ExplorerConfig, home: Pose2) -> Self {
        Explorer {
            config,
            state: ExplorationState::Initializing,
            started_s: None,
            home,
            target: None,
            frontiers: Vec::new(),
            blacklist: Vec::new(),
            transitions: Vec::new(),
            progress: None,
            home_attempts: 0,
            detection_ms: Vec::new(),
        }
    }

    /// The state.
    pub fn state(&self) -> ExplorationState {
        self.state
    }

    /// The reachable frontiers at the last detection, cheapest first.
    pub fn frontiers(&self) -> &[Frontier] {
        &self.frontiers
    }

    /// Frontier goals given up on.
    pub fn blacklist(&self) -> &[Point2] {
        &self.blacklist
    }

    /// Every state change so far.
    pub fn transitions(&self) -> &[Transition] {
        &self.transitions
    }

    /// Where exploration started and ends.
    pub fn home(&self) -> Pose2 {
        self.home
    }

    /// The frontier goal being driven to.
    pub fn target(&self) -> Option<Point2> {
        self.target
    }

    /// How long each frontier detection took, ms.
    pub fn detection_ms(&self) -> &[f64] {
        &self.detection_ms
    }

    /// Seconds since the start.
    pub fn elapsed_s(&self, now_s: f64) -> f64 {
        self.started_s.map_or(0.0, |t| now_s - t)
    }

    fn enter(&mut self, now_s: f64, to: ExplorationState, reason: impl Into<String>) {
        self.transitions.push(Transition {
            time_s: now_s,
            from: self.state,
            to,
            reason: reason.into(),
        });
        self.state = to;
    }

    fn detect(&mut self, map: &OccupancyGrid, pose: Pose2) {
        let started = std::time::Instant::now();
        let detection = find_frontiers(map, pose.position(), &self.config.frontiers);
        self.detection_ms
            .push(started.elapsed().as_secs_f64() * 1e3);
        let r = self.config.blacklist_radius_m;
        self.frontiers = detection
            .frontiers
            .into_iter()
            .filter(|f| !self.blacklist.iter().any(|b| b.distance_to(f.goal) < r))
            .collect();
    }

    fn give_up_on_target(&mut self) {
        if let Some(t) = self.target.take() {
            self.blacklist.push(t);
        }
        self.progress = None;
    }

    fn go_home(&mut self, now_s: f64, reason: &str) -> ExplorerCommand {
        self.target = None;
        self.progress = None;
        self.enter(now_s, ExplorationState::ReturningHome, reason);
        self.home_attempts = 1;
        ExplorerCommand::GoTo(self.home.position(), Some(self.home.theta))
    }

    /// One step: the pose, the current map (and whether it changed since the last step), and
    /// the navigator's report on the last goal. Time in seconds of robot time.
    pub fn update(
        &mut self,
        now_s: f64,
        pose: Pose2,
        map: &OccupancyGrid,
        map_changed: bool,
        nav: NavFeedback,
    ) -> ExplorerCommand {
        let started = *self.started_s.get_or_insert(now_s);
        match self.state {
            ExplorationState::Initializing => {
                if now_s - started < self.config.initializing_s {
                    return ExplorerCommand::Continue;
                }
                self.enter(
                    now_s,
                    ExplorationState::ExploringMap,
                    "the first maps are in",
                );
                self.choose(now_s, pose, map)
            }
            ExplorationState::ExploringMap => {
                match nav {
                    NavFeedback::Failed => {
                        self.give_up_on_target();
                        return self.choose(now_s, pose, map);
                    }
                    NavFeedback::Reached | NavFeedback::Idle => {
                        // Arrived (or never left): the frontier there is mapped now, or it
                        // cannot be seen from its goal; either way do not come back to it.
                        self.give_up_on_target();
                        return self.choose(now_s, pose, map);
                    }
                    NavFeedback::Following | NavFeedback::GoalLost => {}
                }
                if let Some(target) = self.target {
                    let d = pose.position().distance_to(target);
                    match self.progress {
                        Some((best, _)) if d < best - self.config.progress_min_m => {
                            self.progress = Some((d, now_s))
                        }
                        Some((_, at)) if now_s - at > self.config.progress_timeout_s => {
                            self.give_up_on_target();
                            return self.choose(now_s, pose, map);
                        }
                        None => self.progress = Some((d, now_s)),
                        _ => {}
                    }
                }
                if nav == NavFeedback::GoalLost {
                    // The frontier may well be there still, its goal a little further from
                    // the wall: choose again, and count the progress on.
                    return self.choose(now_s, pose, map);
                }
                if map_changed {
                    self.detect(map, pose);
                    let still_there = self.target.is_some_and(|t| {
                        self.frontiers
                            .iter()
                            .any(|f| f.goal.distance_to(t) < self.config.same_frontier_m)
                    });
                    if !still_there {
                        // The map changed the chosen frontier: mapped, or out of reach now.
                        self.target = None;
                        self.progress = None;
                        return self.choose_detected(now_s);
                    }
                }
                ExplorerCommand::Continue
            }
            ExplorationState::ReturningHome => {
                if map_changed {
                    // What the robot sees on the way home may open a frontier after all.
                    self.detect(map, pose);
                    if let Some(f) = self.frontiers.first() {
                        let reason = format!(
                            "a frontier opened on the way home, {:.2} m away",
                            f.path_distance_m
                        );
                        self.enter(now_s, ExplorationState::ExploringMap, reason);
                        return self.choose_detected(now_s);
                    }
                }
                let to_home = pose.position().distance_to(self.home.position());
                match nav {
                    NavFeedback::Following => ExplorerCommand::Continue,
                    NavFeedback::Reached if to_home <= self.config.home_tolerance_m => {
                        self.enter(
                            now_s,
                            ExplorationState::CompletedExploration,
                            format!("home, {to_home:.3} m from the start"),
                        );
                        ExplorerCommand::Stop
                    }
                    _ if self.home_attempts >= self.config.home_attempts => {
                        self.enter(
                            now_s,
                            ExplorationState::FailedExploration,
                            format!(
                                "no frontier left and no way home after {} attempts",
                                self.home_attempts
                            ),
                        );
                        ExplorerCommand::Stop
                    }
                    _ => {
                        self.home_attempts += 1;
                        ExplorerCommand::GoTo(self.home.position(), Some(self.home.theta))
                    }
                }
            }
            ExplorationState::CompletedExploration | ExplorationState::FailedExploration => {
                ExplorerCommand::Stop
            }
        }
    }

    fn choose(&mut self, now_s: f64, pose: Pose2, map: &OccupancyGrid) -> ExplorerCommand {
        self.detect(map, pose);
        self.choose_detected(now_s)
    }

    fn choose_detected(&mut self, now_s: f64) -> ExplorerCommand {
        match self.frontiers.first() {
            Some(f) => {
                let same = self
                    .target
                    .is_some_and(|t| t.distance_to(f.goal) < self.config.same_frontier_m);
                if !same {
                    self.progress = None;
                }
                self.target = Some(f.goal);
                ExplorerCommand::GoTo(f.goal, None)
            }
            None => self.go_home(now_s, "no reachable frontier left"),
        }
    }
}

impl ExplorerConfig {
    /// Times 0…60 s (initialising) and 1…600 s (progress), distances 0.01…1 m (home), 0.01…5 m
    /// (progress), 0…5 m (blacklist, same frontier), 1…100 attempts home.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        self.frontiers
            .validate()
            .map_err(|e| e.within("frontiers"))?;
        check("initializing_s", self.initializing_s, 0.0, 60.0)?;
        check("home_tolerance_m", self.home_tolerance_m, 0.01, 1.0)?;
        check("progress_timeout_s", self.progress_timeout_s, 1.0, 600.0)?;
        check("progress_min_m", self.progress_min_m, 0.01, 5.0)?;
        check("blacklist_radius_m", self.blacklist_radius_m, 0.0, 5.0)?;
        check("same_frontier_m", self.same_frontier_m, 0.0, 5.0)?;
        check("home_attempts", f64::from(self.home_attempts), 1.0, 100.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::exploration::frontiers::tests::grid;

    const ROOM: [&str; 6] = [
        "##########",
        "#........?",
        "#........?",
        "#........?",
        "#........#",
        "##########",
    ];
    const CLOSED: [&str; 6] = [
        "##########",
        "#........#",
        "#........#",
        "#........#",
        "#........#",
        "##########",
    ];

    fn home() -> Pose2 {
        Pose2::new(0.25, 0.25, 0.0)
    }

    #[test]
    fn it_waits_for_the_map_then_drives_to_the_frontier() {
        let map = grid(&ROOM, 0.1);
        let mut e = Explorer::new(ExplorerConfig::default(), home());
        assert_eq!(
            e.update(0.0, home(), &map, true, NavFeedback::Idle),
            ExplorerCommand::Continue
        );
        assert_eq!(e.state(), ExplorationState::Initializing);
        let ExplorerCommand::GoTo(goal, None) =
            e.update(1.0, home(), &map, true, NavFeedback::Idle)
        else {
            panic!("a goal")
        };
        assert_eq!(e.state(), ExplorationState::ExploringMap);
        assert!(goal.x > 0.7, "towards the open side: {goal:?}");
        assert_eq!(
            e.update(1.1, home(), &map, false, NavFeedback::Following),
            ExplorerCommand::Continue
        );
    }

    #[test]
    fn with_no_frontier_left_it_returns_home_and_completes() {
        let map = grid(&CLOSED, 0.1);
        let mut e = Explorer::new(ExplorerConfig::default(), home());
        e.update(0.0, home(), &map, true, NavFeedback::Idle);
        let away = Pose2::new(0.7, 0.3, 1.0);
        assert_eq!(
            e.update(1.0, away, &map, true, NavFeedback::Idle),
            ExplorerCommand::GoTo(home().position(), Some(0.0))
        );
        assert_eq!(e.state(), ExplorationState::ReturningHome);
        assert_eq!(
            e.update(2.0, away, &map, false, NavFeedback::Following),
            ExplorerCommand::Continue
        );
        let there = Pose2::new(0.27, 0.26, 0.0);
        assert_eq!(
            e.update(5.0, there, &map, false, NavFeedback::Reached),
            ExplorerCommand::Stop
        );
        assert_eq!(e.state(), ExplorationState::CompletedExploration);
        let reasons: Vec<_> = e
            .transitions()
            .iter()
            .map(|t| (t.to, t.reason.clone()))
            .collect();
        assert_eq!(reasons[1].0, ExplorationState::ReturningHome);
        assert!(reasons[1].1.contains("no reachable frontier"));
        assert_eq!(ExplorationState::CompletedExploration.code(), 3);
    }

    #[test]
    fn a_frontier_seen_on_the_way_home_is_explored_first() {
        let mut e = Explorer::new(ExplorerConfig::default(), home());
        e.update(0.0, home(), &grid(&CLOSED, 0.1), true, NavFeedback::Idle);
        let away = Pose2::new(0.7, 0.3, 1.0);
        e.update(1.0, away, &grid(&CLOSED, 0.1), true, NavFeedback::Idle);
        assert_eq!(e.state(), ExplorationState::ReturningHome);
        // The map as it was does not call it back; a wall that turns out to be open does.
        assert_eq!(
            e.update(1.5, away, &grid(&CLOSED, 0.1), true, NavFeedback::Following),
            ExplorerCommand::Continue
        );
        let ExplorerCommand::GoTo(goal, None) =
            e.update(2.0, away, &grid(&ROOM, 0.1), true, NavFeedback::Following)
        else {
            panic!("a frontier goal")
        };
        assert!(goal.x > 0.7, "{goal:?}");
        assert_eq!(e.state(), ExplorationState::ExploringMap);
        let last = e.transitions().last().expect("a transition");
        assert!(last.reason.contains("on the way home"), "{}", last.reason);
    }

    #[test]
    fn arriving_short_of_home_tries_again_then_fails() {
        let map = grid(&CLOSED, 0.1);
        let config = ExplorerConfig {
            home_attempts: 2,
            ..Default::default()
        };
        let mut e = Explorer::new(config, home());
        e.update(0.0, home(), &map, true, NavFeedback::Idle);
        let away = Pose2::new(0.7, 0.3, 1.0);
        e.update(1.0, away, &map, true, NavFeedback::Idle);
        assert!(matches!(
            e.update(2.0, away, &map, false, NavFeedback::Failed),
            ExplorerCommand::GoTo(..)
        ));
        assert_eq!(
            e.update(3.0, away, &map, false, NavFeedback::Failed),
            ExplorerCommand::Stop
        );
        assert_eq!(e.state(), ExplorationState::FailedExploration);
        assert_eq!(ExplorationState::FailedExploration.status_code(), 2);
    }

    #[test]
    fn a_frontier_that_cannot_be_reached_is_blacklisted_and_not_chosen_again() {
        let map = grid(&ROOM, 0.1);
        let mut e = Explorer::new(ExplorerConfig::default(), home());
        e.update(0.0, home(), &map, true, NavFeedback::Idle);
        let ExplorerCommand::GoTo(first, _) = e.update(1.0, home(), &map, true, NavFeedback::Idle)
        else {
            panic!("a goal")
        };
        // The navigator says no: blacklisted; the only frontier is gone, so home.
        let next = e.update(2.0, home(), &map, false, NavFeedback::Failed);
        assert_eq!(e.blacklist(), &[first]);
        assert_eq!(next, ExplorerCommand::GoTo(home().position(), Some(0.0)));
    }

    #[test]
    fn no_progress_towards_a_frontier_for_the_timeout_blacklists_it() {
        let map = grid(&ROOM, 0.1);
        let mut e = Explorer::new(ExplorerConfig::default(), home());
        e.update(0.0, home(), &map, true, NavFeedback::Idle);
        e.update(1.0, home(), &map, true, NavFeedback::Idle);
        for k in 0..20 {
            e.update(
                2.0 + f64::from(k),
                home(),
                &map,
                false,
                NavFeedback::Following,
            );
        }
        assert_eq!(e.blacklist().len(), 1);
        assert_eq!(e.state(), ExplorationState::ReturningHome);
    }

    #[test]
    fn a_goal_the_map_moved_into_a_wall_is_chosen_again_not_blacklisted() {
        let map = grid(&ROOM, 0.1);
        let mut e = Explorer::new(ExplorerConfig::default(), home());
        e.update(0.0, home(), &map, true, NavFeedback::Idle);
        let first = e.update(1.0, home(), &map, true, NavFeedback::Idle);
        assert_eq!(
            e.update(2.0, home(), &map, true, NavFeedback::GoalLost),
            first
        );
        assert!(e.blacklist().is_empty());
        // Lost again and again without getting closer: the progress timeout still ends it.
        for k in 0..20 {
            e.update(
                3.0 + f64::from(k),
                home(),
                &map,
                true,
                NavFeedback::GoalLost,
            );
        }
        assert_eq!(e.blacklist().len(), 1);
        assert_eq!(e.state(), ExplorationState::ReturningHome);
    }

    #[test]
    fn a_mapped_frontier_makes_it_choose_again() {
        let open = grid(&ROOM, 0.1);
        let closed = grid(&CLOSED, 0.1);
        let mut e = Explorer::new(ExplorerConfig::default(), home());
        e.update(0.0, home(), &open, true, NavFeedback::Idle);
        e.update(1.0, home(), &open, true, NavFeedback::Idle);
        assert!(e.target().is_some());
        // The map closes the opening while the robot is on its way.
        let cmd = e.update(
            2.0,
            Pose2::new(0.5, 0.3, 0.0),
            &closed,
            true,
            NavFeedback::Following,
        );
        assert_eq!(cmd, ExplorerCommand::GoTo(home().position(), Some(0.0)));
        assert!(e.blacklist().is_empty(), "mapped, not given up on");
    }
}
