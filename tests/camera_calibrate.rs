//! System test of `botlab camera-calibrate`: photos of the board rendered with a known camera
//! are calibrated back to it and written as a camera file; too few views and photos of
//! different sizes are refused with exit code 2 and no file; the printed board is one the
//! detector reads.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use robot_core::camera::CameraIntrinsics;
use robot_core::perception::calibration::{render_view, AprilGrid};
use robot_core::perception::tags::{TagDetector, TagDetectorConfig};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BOARD: &str = "aprilgrid:6x6:0.04:0.012";

/// A directory of the test's own, emptied first.
fn temp_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "botlab-camera-calibrate-{}-{test}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// The board's centre `distance_m` ahead, tilted about the camera's x and y axes.
fn pose(tilt_deg: [f64; 2], roll_deg: f64, distance_m: f64) -> Isometry3<f64> {
    let board: AprilGrid = BOARD.parse().expect("a board");
    let (min, max) = board.extent_m();
    let centre = Vector3::new((min.x + max.x) / 2.0, (min.y + max.y) / 2.0, 0.0);
    let rotation = UnitQuaternion::from_euler_angles(
        tilt_deg[0].to_radians(),
        tilt_deg[1].to_radians(),
        roll_deg.to_radians(),
    );
    let at = Vector3::new(0.0, 0.0, distance_m);
    Isometry3::from_parts(Translation3::from(at - rotation * centre), rotation)
}

/// Renders the board at each tilt into `dir/view-N.png`.
fn photograph(dir: &Path, tilts: &[[f64; 2]]) -> Vec<PathBuf> {
    let board: AprilGrid = BOARD.parse().expect("a board");
    tilts
        .iter()
        .enumerate()
        .map(|(k, &tilt)| {
            let view = pose(tilt, 10.0 * k as f64, 0.55);
            let image = render_view(&board, &CameraIntrinsics::default(), &view, 2)
                .expect("a valid camera");
            let path = dir.join(format!("view-{k}.png"));
            image.save(&path).expect("write the photo");
            path
        })
        .collect()
}

fn botlab(args: &[&str], images: &[PathBuf]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_botlab"))
        .arg("camera-calibrate")
        .args(images)
        .args(args)
        .output()
        .expect("botlab runs")
}

const TILTS: [[f64; 2]; 8] = [
    [30.0, 0.0],
    [-30.0, 0.0],
    [0.0, 30.0],
    [0.0, -30.0],
    [20.0, 20.0],
    [-20.0, 20.0],
    [20.0, -20.0],
    [-20.0, -20.0],
];

#[test]
fn photos_of_the_board_calibrate_into_a_camera_file() {
    let dir = temp_dir("calibrate");
    let images = photograph(&dir, &TILTS);
    let out = dir.join("camera.toml");
    let out_arg = out.to_string_lossy().into_owned();
    let run = botlab(&["--board", BOARD, "--out", &out_arg, "--fix-k3"], &images);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("good (< 0.5 px)"), "{stdout}");
    assert!(stdout.contains("view-7.png"), "{stdout}");

    let text = std::fs::read_to_string(&out).expect("the camera file");
    assert!(
        text.starts_with("# Camera calibration by botlab camera-calibrate"),
        "{text}"
    );
    assert!(
        text.contains("8 views of aprilgrid:6x6:0.04:0.012:0"),
        "{text}"
    );
    let found: CameraIntrinsics = toml::from_str(&text).expect("a camera file");
    let truth = CameraIntrinsics::default();
    assert_eq!((found.width, found.height), (640, 480));
    assert!((found.fx / truth.fx - 1.0).abs() < 0.005, "{found:?}");
    assert!((found.fy / truth.fy - 1.0).abs() < 0.005, "{found:?}");
    assert!((found.cx - truth.cx).abs() < 2.0 && (found.cy - truth.cy).abs() < 2.0);
    assert_eq!(found.distortion.map(|d| d[4]), Some(0.0));

    let run = botlab(&["--board", BOARD, "--out", &out_arg, "--json"], &images);
    assert!(run.status.success());
    let report: serde_json::Value = serde_json::from_slice(&run.stdout).expect("one JSON object");
    assert_eq!(report["good"], true);
    assert_eq!(report["images"].as_array().map(Vec::len), Some(8));
    assert_eq!(report["images"][0]["status"], "used");
    assert!(report["mean_error_px"].as_f64().is_some_and(|e| e < 0.5));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn too_few_views_or_photos_of_different_sizes_are_refused_without_a_file() {
    let dir = temp_dir("refused");
    let images = photograph(&dir, &TILTS[..2]);
    let out = dir.join("camera.toml");
    let out_arg = out.to_string_lossy().into_owned();
    let run = botlab(&["--board", BOARD, "--out", &out_arg], &images);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("calibration failed: 2 of 2 views are usable"),
        "{stderr}"
    );
    assert!(!out.exists());

    let small = dir.join("small.png");
    image::GrayImage::new(320, 240)
        .save(&small)
        .expect("write the photo");
    let mut mixed = images.clone();
    mixed.push(small);
    let run = botlab(&["--board", BOARD, "--out", &out_arg], &mixed);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("small.png is 320 × 240 px"), "{stderr}");

    let run = botlab(&["--board", "aprilgrid:6x6", "--out", &out_arg], &images);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("aprilgrid:COLSxROWS"), "{stderr}");
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_printed_board_is_read_by_the_detector_at_its_size() {
    let dir = temp_dir("print");
    let path = dir.join("board.png");
    let path_arg = path.to_string_lossy().into_owned();
    let run = botlab(
        &["--board", BOARD, "--print-board", &path_arg, "--dpi", "150"],
        &[],
    );
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let board = image::open(&path).expect("a PNG").into_luma8();
    // 0.324 m at 150 dpi.
    assert_eq!(board.dimensions(), (1913, 1913));
    let mut detector = TagDetector::new(TagDetectorConfig::default()).expect("a detector");
    let mut ids: Vec<u32> = detector
        .detect(&board)
        .expect("detect")
        .iter()
        .map(|d| d.id)
        .collect();
    ids.sort_unstable();
    assert_eq!(ids, (0..36).collect::<Vec<u32>>());
    let _ = std::fs::remove_dir_all(&dir);
}
