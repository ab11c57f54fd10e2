//! System test of `botlab detect-tags`: the real binary on the AprilRobotics library's three
//! test photos (its JSON's shape, the tags against the library's published corners, poses
//! with a camera file), and files that are not photos: a 50000 × 50000 PNG header, a cut-off
//! JPEG, a missing file — an error naming the file, never a panic, the other images reported.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const PHOTOS: [&str; 3] = [
    "33369213973_9d9bb4cc96_c",
    "34085369442_304b6bafd9_c",
    "34139872896_defdb2f8d9_c",
];

fn photo(name: &str, extension: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/data/apriltag")
        .join(format!("{name}.{extension}"))
}

/// The library's published tags: `id, (x y) × 4` per line.
fn published(name: &str) -> Vec<(u64, Vec<[f64; 2]>)> {
    let text = std::fs::read_to_string(photo(name, "txt")).expect("the corners");
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|line| {
            let n: Vec<f64> = line
                .split(|c: char| c == ',' || c == '(' || c == ')' || c.is_whitespace())
                .filter(|s| !s.is_empty())
                .map(|s| s.parse().expect("a number"))
                .collect();
            (
                n[0] as u64,
                (0..4).map(|k| [n[1 + 2 * k], n[2 + 2 * k]]).collect(),
            )
        })
        .collect()
}

/// A directory of its own for each test, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(test: &str) -> TempDir {
        let dir =
            std::env::temp_dir().join(format!("botlab-vision-cli-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        TempDir(dir)
    }

    fn file(&self, name: &str, contents: &[u8]) -> PathBuf {
        let path = self.0.join(name);
        std::fs::write(&path, contents).expect("write the file");
        path
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn detect_tags(args: &[&Path], options: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_botlab"))
        .arg("detect-tags")
        .args(args)
        .args(options)
        .output()
        .expect("botlab runs")
}

fn json(output: &Output) -> Vec<Value> {
    let text = String::from_utf8_lossy(&output.stdout);
    match serde_json::from_str(&text) {
        Ok(Value::Array(images)) => images,
        other => panic!("not a JSON array: {other:?}\n{text}"),
    }
}

fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn pair(v: &Value) -> [f64; 2] {
    match v.as_array().map(Vec::as_slice) {
        Some([x, y]) => [number(x), number(y)],
        _ => panic!("not [x, y]: {v}"),
    }
}

/// No panic message, no signal: the process ended by its own error path.
fn assert_no_panic(output: &Output) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        output.status.code().is_some(),
        "killed: {:?}",
        output.status
    );
}

#[test]
fn the_photos_give_the_published_tags_as_json() {
    let paths: Vec<PathBuf> = PHOTOS.iter().map(|n| photo(n, "jpg")).collect();
    let args: Vec<&Path> = paths.iter().map(PathBuf::as_path).collect();
    // The settings the library's test records its corners with.
    let output = detect_tags(&args, &["--json", "--decimation", "1", "--no-refine-edges"]);
    assert_no_panic(&output);
    assert!(output.status.success(), "{output:?}");
    let images = json(&output);
    assert_eq!(images.len(), PHOTOS.len());
    for (image, name) in images.iter().zip(PHOTOS) {
        assert!(image["image"]
            .as_str()
            .is_some_and(|s| s.ends_with(&format!("{name}.jpg"))));
        assert_eq!(
            (image["width"].as_u64(), image["height"].as_u64()),
            (Some(799), Some(533))
        );
        assert!(number(&image["ms"]) > 0.0);
        let detections = image["detections"].as_array().expect("detections");
        let expected = published(name);
        let mut ids: Vec<u64> = detections.iter().filter_map(|d| d["id"].as_u64()).collect();
        let mut expected_ids: Vec<u64> = expected.iter().map(|(id, _)| *id).collect();
        ids.sort_unstable();
        expected_ids.sort_unstable();
        assert_eq!(ids, expected_ids, "{name}");
        for d in detections {
            assert_eq!(d["family"], "tag36h11");
            assert!(d["hamming"].as_u64().is_some() && number(&d["decision_margin"]) > 0.0);
            pair(&d["center_px"]);
            assert!(d.get("pose").is_none(), "no camera, no pose: {d}");
            let corners: Vec<[f64; 2]> = d["corners_px"]
                .as_array()
                .expect("corners")
                .iter()
                .map(pair)
                .collect();
            assert_eq!(corners.len(), 4);
            // The published tag with these corners, in the same order, within a pixel.
            let matched = expected.iter().any(|(_, theirs)| {
                theirs
                    .iter()
                    .zip(&corners)
                    .all(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]) < 1.0)
            });
            assert!(matched, "{name}: {corners:?}");
        }
    }
}

#[test]
fn with_a_camera_file_each_tag_has_a_pose() {
    let dir = TempDir::new("pose");
    let camera = dir.file(
        "camera.toml",
        b"width = 799\nheight = 533\nfx = 800.0\nfy = 800.0\ncx = 399.5\ncy = 266.5\n",
    );
    let image = photo(PHOTOS[2], "jpg");
    let options = [
        "--json",
        "--camera",
        camera.to_str().expect("a path"),
        "--tag-size-m",
        "0.1",
    ];
    let output = detect_tags(&[&image], &options);
    assert!(output.status.success(), "{output:?}");
    let images = json(&output);
    let detections = images[0]["detections"].as_array().expect("detections");
    assert!(!detections.is_empty());
    for d in detections {
        let pose = &d["pose"];
        let t: Vec<f64> = pose["t_m"]
            .as_array()
            .expect("t_m")
            .iter()
            .map(number)
            .collect();
        // The photo's crates stand about 2 m from the camera, in front of it.
        assert!(t.len() == 3 && t[2] > 1.0 && t[2] < 3.0, "{pose}");
        let r: Vec<Vec<f64>> = pose["R"]
            .as_array()
            .expect("R")
            .iter()
            .map(|row| row.as_array().expect("a row").iter().map(number).collect())
            .collect();
        // A rotation: rows of unit length, at right angles.
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
                assert!((dot - f64::from(u8::from(i == j))).abs() < 1e-9, "{pose}");
            }
        }
        assert!(number(&pose["reprojection_px"]) < 2.0, "{pose}");
    }
}

#[test]
fn a_camera_file_or_tag_size_alone_is_refused() {
    let image = photo(PHOTOS[0], "jpg");
    let output = detect_tags(&[&image], &["--tag-size-m", "0.1"]);
    assert_no_panic(&output);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("--camera and --tag-size-m go together"),
        "{stderr}"
    );
}

#[test]
fn a_huge_header_a_cut_file_and_a_missing_one_are_errors_the_rest_reported() {
    let dir = TempDir::new("bad");
    // A PNG that claims 50000 × 50000 px: its header, then its end, no pixels.
    let mut header = Vec::new();
    let mut encoder = png::Encoder::new(&mut header, 50_000, 50_000);
    encoder.set_color(png::ColorType::Rgba);
    drop(encoder.write_header().expect("a header"));
    let huge = dir.file("huge.png", &header);
    let jpeg = std::fs::read(photo(PHOTOS[1], "jpg")).expect("the photo");
    let cut = dir.file("cut.jpg", &jpeg[..jpeg.len() / 2]);
    let missing = dir.0.join("missing.png");
    let good = photo(PHOTOS[2], "jpg");
    let output = detect_tags(&[&huge, &cut, &missing, &good], &["--json"]);
    assert_no_panic(&output);
    assert_eq!(output.status.code(), Some(1), "{output:?}");
    let stderr = String::from_utf8_lossy(&output.stderr);
    for (path, why) in [
        (&huge, "PNG image is 50000 × 50000 px"),
        (&cut, "JPEG image is truncated"),
        (&missing, "cannot read the file"),
    ] {
        let line = format!("{}: {why}", path.display());
        assert!(stderr.contains(&line), "no {line:?} in\n{stderr}");
    }
    let images = json(&output);
    assert_eq!(images.len(), 1);
    assert!(images[0]["image"]
        .as_str()
        .is_some_and(|s| s.ends_with(".jpg")));
    assert!(!images[0]["detections"]
        .as_array()
        .expect("detections")
        .is_empty());
}
