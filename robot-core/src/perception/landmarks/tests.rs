//! The landmark map's rules, each on simulated sightings.

use super::*;
use crate::geometry::{wrap_angle, Pose2};
use nalgebra::Matrix2;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

/// A crate of the simulated warehouse: the normal of its first tagged face, the second's a
/// quarter turn on.
struct SimCrate {
    centre: Point2,
    face_yaw_rad: f64,
    tags: [u32; 2],
    cone: ConeColour,
}

fn warehouse() -> (Vec<SimCrate>, Vec<(ConeColour, Point2)>) {
    let crates = vec![
        SimCrate {
            centre: Point2::new(1.0, 0.8),
            face_yaw_rad: -2.5,
            tags: [1, 2],
            cone: ConeColour::Red,
        },
        SimCrate {
            centre: Point2::new(2.2, -0.5),
            face_yaw_rad: 1.9,
            tags: [7, 8],
            cone: ConeColour::Green,
        },
        SimCrate {
            centre: Point2::new(3.0, 1.1),
            face_yaw_rad: 0.4,
            tags: [12, 13],
            cone: ConeColour::Red,
        },
    ];
    let cones = vec![
        (ConeColour::Blue, Point2::new(0.3, -1.2)),
        (ConeColour::Yellow, Point2::new(3.5, -0.9)),
    ];
    (crates, cones)
}

type Frames = Vec<(u64, f64, Vec<Sighting>)>;

/// The sightings of a robot that drives up to each crate (towards the corner between its
/// tagged faces) and each cone in turn, 10 frames a second, 40 frames per approach: a
/// camera of ±31°, 0.3…1.6 m, tags readable up to 65° off their face, each object found in
/// 30 % of the frames it is in view, positions with the default noise model's errors, the
/// crate's cone right in 85 % of them, wrong in 5 %.
fn drive_by(seed: u64) -> Frames {
    let (crates, cones) = warehouse();
    let noise = SightingNoiseConfig::default();
    let mut rng = StdRng::seed_from_u64(seed);
    let mut targets: Vec<(Point2, f64)> = crates
        .iter()
        .map(|c| (c.centre, c.face_yaw_rad + FRAC_PI_4))
        .collect();
    targets.extend(cones.iter().map(|&(_, p)| (p, p.y.atan2(p.x) + PI)));
    let mut frames = Vec::new();
    for (k, &(target, approach)) in targets.iter().enumerate() {
        let offset = rng.random_range(-0.3..0.3);
        for step in 0..40 {
            let frame = (k * 40 + step) as u64;
            let s = step as f64 / 39.0;
            let distance = 1.5 - 1.0 * s;
            let side = approach + offset * (1.0 - 2.0 * s);
            let robot = Point2::new(
                target.x + distance * side.cos(),
                target.y + distance * side.sin(),
            );
            let heading =
                (target.y - robot.y).atan2(target.x - robot.x) + 0.15 * (step as f64 * 0.5).sin();
            let pose = Pose2::new(robot.x, robot.y, heading);
            let mut seen = Vec::new();
            let look = |rng: &mut StdRng, at: Point2| {
                let (dx, dy) = (at.x - robot.x, at.y - robot.y);
                let (range, bearing) = (dx.hypot(dy), wrap_angle(dy.atan2(dx) - heading));
                let visible = (0.3..1.6).contains(&range) && bearing.abs() < 0.54;
                if !(visible && rng.random_bool(0.3)) {
                    return None;
                }
                let covariance = sighting_covariance(range, bearing, pose, &noise).ok()?;
                let along = noise.floor_std_m + noise.range_std_per_m2 * range * range;
                let across = noise.floor_std_m + noise.bearing_std_rad * range;
                let (a, b): (f64, f64) = (rng.sample(StandardNormal), rng.sample(StandardNormal));
                let (u, v) = (dx / range, dy / range);
                let error = (
                    a * along * u - b * across * v,
                    a * along * v + b * across * u,
                );
                Some((Point2::new(at.x + error.0, at.y + error.1), covariance))
            };
            for c in &crates {
                for (face, &tag_id) in c.tags.iter().enumerate() {
                    let normal = c.face_yaw_rad + face as f64 * FRAC_PI_2;
                    let to_robot = (robot.y - c.centre.y).atan2(robot.x - c.centre.x);
                    if wrap_angle(to_robot - normal).abs() > 65f64.to_radians() {
                        continue;
                    }
                    if let Some((centre, covariance)) = look(&mut rng, c.centre) {
                        let other = match c.cone {
                            ConeColour::Red => ConeColour::Green,
                            _ => ConeColour::Red,
                        };
                        let roll: f64 = rng.random();
                        let cone = (roll < 0.9).then_some(if roll < 0.85 { c.cone } else { other });
                        seen.push(Sighting::Crate {
                            tag_id,
                            centre,
                            covariance,
                            cone,
                        });
                    }
                }
            }
            for &(colour, at) in &cones {
                if let Some((position, covariance)) = look(&mut rng, at) {
                    seen.push(Sighting::Cone {
                        colour,
                        position,
                        covariance,
                    });
                }
            }
            frames.push((frame, frame as f64 * 0.1, seen));
        }
    }
    frames
}

/// The same sightings with `share` of them moved 0.3…1 m in a random direction.
fn with_outliers(frames: &Frames, share: f64, seed: u64) -> Frames {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut corrupted = frames.clone();
    for (_, _, sightings) in &mut corrupted {
        for s in sightings.iter_mut() {
            if !rng.random_bool(share) {
                continue;
            }
            let (distance, angle) = (rng.random_range(0.3..1.0), rng.random_range(-PI..PI));
            let (Sighting::Crate { centre: p, .. } | Sighting::Cone { position: p, .. }) = s;
            *p = Point2::new(
                p.x + distance * f64::cos(angle),
                p.y + distance * f64::sin(angle),
            );
        }
    }
    corrupted
}

fn run(frames: &Frames) -> LandmarkMap {
    let mut map = LandmarkMap::new(LandmarkConfig::default()).expect("default config");
    for (frame, time_s, sightings) in frames {
        map.update(*frame, *time_s, sightings);
    }
    map
}

/// The landmark holding `tag`.
fn crate_of(map: &LandmarkMap, tag: u32) -> Landmark {
    let holding =
        |l: &Landmark| matches!(&l.kind, LandmarkKind::Crate { ids, .. } if ids.contains(&tag));
    let found: Vec<Landmark> = map.landmarks().into_iter().filter(holding).collect();
    assert_eq!(found.len(), 1, "tag {tag}: {found:?}");
    found[0].clone()
}

/// Checks that exactly the warehouse's crates and cones are confirmed, with their tags and
/// colours; returns the crates' centre errors, m.
fn assert_confirms_the_warehouse(map: &LandmarkMap) -> Vec<f64> {
    let (crates, cones) = warehouse();
    let confirmed: Vec<Landmark> = map
        .landmarks()
        .into_iter()
        .filter(|l| l.confirmed)
        .collect();
    assert_eq!(
        confirmed.len(),
        crates.len() + cones.len(),
        "{confirmed:#?}"
    );
    for &(colour, at) in &cones {
        let cone = confirmed
            .iter()
            .find(|l| l.kind == LandmarkKind::Cone { colour })
            .expect("the cone is confirmed");
        assert!(cone.mean.distance_to(at) < 0.02, "{cone:?}");
    }
    crates
        .iter()
        .map(|c| {
            let l = crate_of(map, c.tags[0]);
            let kind = LandmarkKind::Crate {
                ids: c.tags.to_vec(),
                colour: Some(c.cone),
            };
            assert!(l.confirmed && l.kind == kind, "{l:?}");
            l.mean.distance_to(c.centre)
        })
        .collect()
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

fn isotropic(std_m: f64) -> Matrix2<f64> {
    Matrix2::identity() * std_m * std_m
}

fn tag_seen(tag_id: u32, x: f64, y: f64, std_m: f64, cone: Option<ConeColour>) -> Sighting {
    Sighting::Crate {
        tag_id,
        centre: Point2::new(x, y),
        covariance: isotropic(std_m),
        cone,
    }
}

fn crate_at(tag_id: u32, x: f64, y: f64) -> Sighting {
    tag_seen(tag_id, x, y, 0.01, None)
}

fn cone_at(colour: ConeColour, x: f64, y: f64) -> Sighting {
    Sighting::Cone {
        colour,
        position: Point2::new(x, y),
        covariance: isotropic(0.01),
    }
}

/// Each of `frames`, half a second apart, sees `sightings` twice.
fn feed(map: &mut LandmarkMap, frames: std::ops::Range<u64>, sightings: &[Sighting]) {
    for frame in frames {
        let twice: Vec<Sighting> = sightings.iter().chain(sightings).copied().collect();
        map.update(frame, frame as f64 * 0.5, &twice);
    }
}

fn default_map() -> LandmarkMap {
    LandmarkMap::new(LandmarkConfig::default()).expect("default config")
}

#[test]
fn crates_driven_past_are_confirmed_once_each_with_both_ids_and_their_colour() {
    let mut errors = Vec::new();
    let mut sightings = Vec::new();
    for seed in 0..20 {
        let map = run(&drive_by(seed));
        errors.extend(assert_confirms_the_warehouse(&map));
        sightings.extend(
            warehouse()
                .0
                .iter()
                .map(|c| crate_of(&map, c.tags[0]).sightings),
        );
    }
    let (median_error, worst) = (
        median(errors.clone()),
        errors.iter().cloned().fold(0.0, f64::max),
    );
    let median_sightings = median(sightings.iter().map(|&s| f64::from(s)).collect());
    assert!(
        (15.0..=40.0).contains(&median_sightings),
        "{median_sightings} sightings"
    );
    assert!(median_error < 0.004, "median centre error {median_error} m");
    assert!(worst < 0.015, "worst centre error {worst} m");
}

#[test]
fn ten_percent_gross_outliers_barely_move_the_means_and_confirm_nothing() {
    let mut shifts = Vec::new();
    for seed in 0..20 {
        let clean = drive_by(seed);
        let (clean_map, map) = (run(&clean), run(&with_outliers(&clean, 0.1, seed + 100)));
        assert_confirms_the_warehouse(&map);
        assert!(map.stats().outliers > 0);
        for c in &warehouse().0 {
            let moved = crate_of(&map, c.tags[0]).mean;
            shifts.push(moved.distance_to(crate_of(&clean_map, c.tags[0]).mean));
        }
    }
    let worst = shifts.iter().cloned().fold(0.0, f64::max);
    assert!(
        median(shifts) < 0.002 && worst < 0.006,
        "worst shift {worst} m"
    );
}

#[test]
fn a_tag_seen_in_only_two_frames_is_never_confirmed_and_is_then_forgotten() {
    let mut map = default_map();
    for frame in [0, 1] {
        map.update(frame, frame as f64 * 2.0, &[crate_at(42, 1.0, 1.0); 6]);
    }
    let l = &map.landmarks()[0];
    assert!(!l.confirmed && l.sightings == 12 && l.frames == 2, "{l:?}");
    map.update(2, 12.1, &[]);
    assert!(map.landmarks().is_empty());
    assert_eq!(map.stats().forgotten, 1);
    // Its id is not reused.
    assert_eq!(
        map.update(3, 12.2, &[crate_at(42, 1.0, 1.0)]),
        [Outcome::Created(1)]
    );
}

#[test]
fn sightings_of_one_tag_in_one_frame_count_as_one_frame() {
    let mut map = default_map();
    let outcomes = map.update(7, 0.0, &[crate_at(3, 1.0, 1.0); 10]);
    assert_eq!(outcomes[0], Outcome::Created(0));
    assert!(outcomes[1..].iter().all(|&o| o == Outcome::Fused(0)));
    let l = &map.landmarks()[0];
    assert!(!l.confirmed && l.sightings == 10 && l.frames == 1, "{l:?}");
    map.update(8, 0.3, &[crate_at(3, 1.0, 1.0)]);
    assert!(!map.landmarks()[0].confirmed);
    map.update(9, 0.6, &[crate_at(3, 1.0, 1.0)]);
    let l = &map.landmarks()[0];
    assert!(l.confirmed && l.frames == 3, "{l:?}");
}

#[test]
fn non_finite_or_malformed_sightings_are_refused_not_stored() {
    let mut map = default_map();
    let with = |covariance| Sighting::Crate {
        tag_id: 1,
        centre: Point2::new(1.0, 1.0),
        covariance,
        cone: None,
    };
    let bad = [
        crate_at(1, f64::NAN, 0.0),
        crate_at(1, 0.0, f64::INFINITY),
        crate_at(1, 1e6, 0.0),
        cone_at(ConeColour::Blue, f64::NAN, f64::NAN),
        with(Matrix2::new(f64::NAN, 0.0, 0.0, 1e-4)),
        with(Matrix2::new(f64::INFINITY, 0.0, 0.0, 1e-4)),
        with(-isotropic(0.01)),
        with(Matrix2::zeros()),
        with(Matrix2::new(1e-4, 5e-5, -5e-5, 1e-4)),
        // 1 m along, 0.1 mm across: 10⁴ apart.
        with(Matrix2::new(1.0, 0.0, 0.0, 1e-8)),
    ];
    let outcomes = map.update(0, 0.0, &bad);
    let position = Outcome::Refused(SightingError::Position);
    let covariance = Outcome::Refused(SightingError::Covariance);
    assert_eq!(outcomes[..4], [position; 4]);
    assert_eq!(outcomes[4..], [covariance; 6]);
    let late = map.update(1, f64::NAN, &[crate_at(1, 1.0, 1.0)]);
    assert_eq!(late, [Outcome::Refused(SightingError::Time)]);
    assert!(map.landmarks().is_empty());
    assert_eq!(map.stats().refused_invalid, 11);
}

#[test]
fn tag_ids_beyond_the_family_are_refused() {
    let mut map = default_map();
    let outcomes = map.update(
        0,
        0.0,
        &[
            crate_at(587, 1.0, 1.0),
            crate_at(u32::MAX, 1.0, 1.0),
            crate_at(586, 1.0, 1.0),
        ],
    );
    assert_eq!(
        outcomes,
        [
            Outcome::Refused(SightingError::TagId(587)),
            Outcome::Refused(SightingError::TagId(u32::MAX)),
            Outcome::Created(0),
        ]
    );
}

#[test]
fn a_full_map_refuses_new_landmarks_and_keeps_its_confirmed_ones() {
    let mut map = LandmarkMap::new(LandmarkConfig {
        max_landmarks: 3,
        ..LandmarkConfig::default()
    })
    .expect("valid config");
    feed(
        &mut map,
        0..3,
        &[crate_at(1, 0.0, 0.0), crate_at(2, 5.0, 0.0)],
    );
    let tentative = map.update(3, 1.5, &[cone_at(ConeColour::Blue, 2.0, 2.0)]);
    assert_eq!(tentative, [Outcome::Created(2)]);
    let more = map.update(
        4,
        2.0,
        &[cone_at(ConeColour::Blue, 3.0, 3.0), crate_at(9, -2.0, 0.0)],
    );
    assert_eq!(more, [Outcome::Refused(SightingError::Full(3)); 2]);
    assert_eq!(map.stats().refused_full, 2);
    // Long unseen, the tentative cone goes and frees its place; the crates stay.
    let later = map.update(5, 100.0, &[cone_at(ConeColour::Yellow, 1.0, 1.0)]);
    assert_eq!(later, [Outcome::Created(3)]);
    let kept: Vec<(u32, bool)> = map
        .landmarks()
        .iter()
        .map(|l| (l.id, l.confirmed))
        .collect();
    assert_eq!(kept, [(0, true), (1, true), (3, false)]);
}

#[test]
fn the_report_prints_confirmed_crates_in_centimetres_both_ids_on_one_line() {
    let mut map = default_map();
    let red = Some(ConeColour::Red);
    feed(
        &mut map,
        0..3,
        &[
            tag_seen(2, 0.144, 0.1, 0.01, red),
            tag_seen(1, 0.144, 0.1, 0.01, red),
        ],
    );
    map.update(3, 1.5, &[crate_at(5, 1.0, 1.0)]);
    assert_eq!(
        map.report_lines(),
        ["Pos: (14.4, 10.0), ID: 1 & 2, Color: Red"]
    );
    let line = report_line(Point2::new(-0.0004, -1.23456), &[7], None);
    assert_eq!(line, "Pos: (0.0, -123.5), ID: 7, Color: Unknown");
}

#[test]
fn confirmed_crates_closer_than_a_crate_are_merged_into_one() {
    let mut map = LandmarkMap::new(LandmarkConfig {
        gate_floor_m: 0.0,
        ..LandmarkConfig::default()
    })
    .expect("valid config");
    // 5 cm apart at 2 mm: too far to join, too close to be two crates.
    let (one, two) = (
        tag_seen(1, 1.0, 1.0, 0.002, None),
        tag_seen(2, 1.05, 1.0, 0.002, None),
    );
    feed(&mut map, 0..2, &[one, two]);
    assert_eq!(map.landmarks().len(), 2);
    feed(&mut map, 2..3, &[one, two]);
    let merged = map.landmarks();
    assert_eq!(merged.len(), 1, "{merged:?}");
    let l = &merged[0];
    assert_eq!((l.id, l.sightings, l.confirmed), (0, 12, true));
    assert_eq!(
        l.kind,
        LandmarkKind::Crate {
            ids: vec![1, 2],
            colour: None
        }
    );
    assert!((l.mean.x - 1.025).abs() < 1e-9, "{l:?}");
    assert_eq!(map.stats().merged, 1);
    assert_eq!(map.update(3, 1.5, &[two])[0], Outcome::Outlier(0));
}

#[test]
fn a_crate_first_seen_through_an_outlier_moves_to_where_its_tag_is_seen() {
    let mut map = default_map();
    assert_eq!(
        map.update(0, 0.0, &[crate_at(5, 2.0, 2.0)]),
        [Outcome::Created(0)]
    );
    let outcomes: Vec<Outcome> = (1..=6)
        .flat_map(|frame| map.update(frame, frame as f64 * 0.2, &[crate_at(5, 1.0, 1.0)]))
        .collect();
    let (outlier, fused) = (Outcome::Outlier(0), Outcome::Fused(0));
    assert_eq!(outcomes, [outlier, outlier, fused, fused, fused, fused]);
    let l = &map.landmarks()[0];
    assert!(l.mean.distance_to(Point2::new(1.0, 1.0)) < 1e-9, "{l:?}");
    assert!(l.confirmed && l.sightings == 6 && l.outliers == 1, "{l:?}");
}

#[test]
fn a_new_tag_joins_a_one_tag_crate_within_its_gate_never_a_two_tag_one() {
    let mut map = default_map();
    let outcomes = map.update(
        0,
        0.0,
        &[
            crate_at(1, 1.0, 1.0),
            crate_at(2, 1.01, 1.0),
            crate_at(3, 1.0, 1.01),
            crate_at(4, 3.0, 3.0),
        ],
    );
    use Outcome::{Created, Fused};
    assert_eq!(outcomes, [Created(0), Fused(0), Created(1), Created(2)]);
    let ids: Vec<LandmarkKind> = map.landmarks().into_iter().map(|l| l.kind).collect();
    let crate_of = |ids: Vec<u32>| LandmarkKind::Crate { ids, colour: None };
    assert_eq!(
        ids,
        [crate_of(vec![1, 2]), crate_of(vec![3]), crate_of(vec![4])]
    );
}

#[test]
fn cones_associate_by_colour_and_position() {
    let mut map = default_map();
    let outcomes = map.update(
        0,
        0.0,
        &[
            cone_at(ConeColour::Blue, 0.0, 0.0),
            cone_at(ConeColour::Yellow, 0.0, 0.0),
            cone_at(ConeColour::Blue, 2.0, 0.0),
            cone_at(ConeColour::Blue, 0.01, 0.0),
            crate_at(1, 2.0, 0.0),
        ],
    );
    use Outcome::{Created, Fused};
    assert_eq!(
        outcomes,
        [Created(0), Created(1), Created(2), Fused(0), Created(3)]
    );
}

#[test]
fn a_crates_colour_needs_a_clear_majority_of_frames() {
    let config = LandmarkConfig::default();
    assert_eq!(majority(&[5, 1, 0, 0], &config), Some(ConeColour::Red));
    assert_eq!(majority(&[0, 8, 0, 2], &config), Some(ConeColour::Green));
    assert_eq!(majority(&[3, 3, 0, 0], &config), None);
    assert_eq!(majority(&[0, 6, 0, 4], &config), None);
    assert_eq!(majority(&[2, 0, 0, 0], &config), None);
    assert_eq!(majority(&[u32::MAX; 4], &config), None);
    // Both faces in one frame are one vote.
    let mut map = default_map();
    let red = tag_seen(1, 1.0, 1.0, 0.01, Some(ConeColour::Red));
    feed(&mut map, 0..2, &[red, red]);
    let colour = |map: &LandmarkMap| match &map.landmarks()[0].kind {
        LandmarkKind::Crate { colour, .. } => *colour,
        LandmarkKind::Cone { .. } => None,
    };
    assert_eq!(colour(&map), None);
    feed(&mut map, 2..3, &[red]);
    assert_eq!(colour(&map), Some(ConeColour::Red));
}

#[test]
fn outliers_of_a_confirmed_crate_are_counted_not_fused() {
    let mut map = default_map();
    feed(&mut map, 0..3, &[crate_at(1, 1.0, 1.0)]);
    let before = map.landmarks()[0].clone();
    assert!(before.confirmed);
    for frame in 3..10 {
        assert_eq!(
            map.update(frame, 2.0, &[crate_at(1, 1.5, 1.0)]),
            [Outcome::Outlier(0)]
        );
    }
    let after = &map.landmarks()[0];
    assert_eq!(
        (after.mean, after.sightings, after.outliers),
        (before.mean, 6, 7)
    );
    assert!(after.confirmed && map.landmarks().len() == 1);
    assert_eq!(map.stats().outliers, 7);
}

#[test]
fn a_configuration_out_of_range_is_refused_naming_the_field() {
    let default = LandmarkConfig::default();
    assert_eq!(default.validate(), Ok(()));
    let e = LandmarkMap::new(LandmarkConfig {
        gate_chi2: 0.0,
        ..default
    })
    .expect_err("gate 0");
    assert_eq!(
        e.to_string(),
        "landmarks: gate_chi2 = 0 is outside its range 1…100"
    );
    let noise = SightingNoiseConfig {
        floor_std_m: -1.0,
        ..SightingNoiseConfig::default()
    };
    let e = LandmarkConfig { noise, ..default }
        .validate()
        .expect_err("negative std");
    assert!(e.to_string().starts_with("noise.floor_std_m = -1"), "{e}");
    let empty = LandmarkConfig {
        max_landmarks: 0,
        ..default
    };
    assert!(empty.validate().is_err());
}
