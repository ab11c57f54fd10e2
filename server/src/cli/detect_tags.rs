//! `botlab detect-tags IMAGE...`: the tag36h11 tags on PNG or JPEG photos, as a table or JSON,
//! and with a camera file and the tags' size, each tag's pose in the camera frame.
//!
//! An image that cannot be read, decoded or matched to the camera is named on stderr and left
//! out; the others are still reported, and the exit status is then 1.

use crate::files::{read_camera, read_image_bytes};
use anyhow::{bail, ensure, Result};
use mbot_firmware::bounds::check;
use robot_core::camera::CameraIntrinsics;
use robot_core::perception::image_input::{load_image, to_grey};
use robot_core::perception::tag_pose::{estimate_pose, TagPose};
use robot_core::perception::tags::{TagDetection, TagDetector, TagDetectorConfig};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The families `--family` accepts: the detector reads tag36h11 only.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Family {
    /// 587 codes, 36 bits, at least 11 bits apart.
    #[value(name = "tag36h11")]
    #[serde(rename = "tag36h11")]
    Tag36h11,
}

/// `botlab detect-tags`' arguments.
#[derive(clap::Args, Debug)]
pub struct DetectTagsCli {
    /// PNG or JPEG images.
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// Print one JSON array, an object per image, instead of the table.
    #[arg(long)]
    json: bool,
    /// The camera file (TOML: width, height, fx, fy, cx, cy in px, optionally
    /// distortion = [k1, k2, p1, p2, k3]); with --tag-size-m, each tag's pose.
    #[arg(long)]
    camera: Option<PathBuf>,
    /// The tags' black square, edge, m; with --camera.
    #[arg(long)]
    tag_size_m: Option<f64>,
    /// The tag family.
    #[arg(long, value_enum, default_value = "tag36h11")]
    family: Family,
    /// Quads are looked for on an image this many times smaller (the library's default 2; its
    /// published test corners use 1).
    #[arg(long, default_value_t = TagDetectorConfig::default().decimation)]
    decimation: f64,
    /// Keep the quads' edges as fitted instead of snapping them to the image's gradients (as
    /// the library's published test corners do).
    #[arg(long)]
    no_refine_edges: bool,
}

/// One image's tags.
#[derive(Serialize)]
struct ImageReport {
    image: String,
    width: u32,
    height: u32,
    /// Detection alone, without reading and decoding the file.
    ms: f64,
    detections: Vec<DetectionReport>,
}

#[derive(Serialize)]
struct DetectionReport {
    family: Family,
    #[serde(flatten)]
    detection: TagDetection,
    /// Absent without a camera; null when the corners fit no pose.
    #[serde(skip_serializing_if = "Option::is_none")]
    pose: Option<Option<TagPose>>,
}

/// Detects and prints; `Ok(false)` when an image could not be reported.
pub fn run(cli: DetectTagsCli) -> Result<bool> {
    let camera = match (&cli.camera, cli.tag_size_m) {
        (Some(path), Some(size_m)) => {
            let camera = read_camera(path)?;
            check("tag_size_m", size_m, 0.001, 10.0)?;
            Some((camera, size_m))
        }
        (None, None) => None,
        _ => bail!("--camera and --tag-size-m go together: give both for poses, or neither"),
    };
    let config = TagDetectorConfig {
        decimation: cli.decimation,
        refine_edges: !cli.no_refine_edges,
        ..TagDetectorConfig::default()
    };
    let mut detector = TagDetector::new(config)?;
    let mut out = std::io::stdout().lock();
    let mut reports = Vec::with_capacity(cli.images.len());
    let mut all_read = true;
    for path in &cli.images {
        match detect_one(&mut detector, cli.family, path, camera.as_ref()) {
            Ok(report) => {
                if !cli.json {
                    print_table(&mut out, &report)?;
                }
                reports.push(report);
            }
            Err(e) => {
                eprintln!("botlab: {}: {e:#}", path.display());
                all_read = false;
            }
        }
    }
    if cli.json {
        serde_json::to_writer(&mut out, &reports)?;
        writeln!(out)?;
    }
    Ok(all_read)
}

/// One image, read, decoded, checked against the camera and searched.
fn detect_one(
    detector: &mut TagDetector,
    family: Family,
    path: &Path,
    camera: Option<&(CameraIntrinsics, f64)>,
) -> Result<ImageReport> {
    let image = load_image(&read_image_bytes(path)?)?;
    let (width, height) = (image.width(), image.height());
    if let Some((c, _)) = camera {
        ensure!(
            (c.width, c.height) == (width, height),
            "the image is {width} × {height} px, the camera file's {} × {} px",
            c.width,
            c.height
        );
    }
    let grey = to_grey(&image);
    let started = Instant::now();
    let found = detector.detect(&grey)?;
    let ms = started.elapsed().as_secs_f64() * 1e3;
    let detections = found
        .into_iter()
        .map(|detection| DetectionReport {
            family,
            pose: camera.map(|(c, size_m)| estimate_pose(&detection, c, *size_m)),
            detection,
        })
        .collect();
    Ok(ImageReport {
        image: path.display().to_string(),
        width,
        height,
        ms,
        detections,
    })
}

fn print_table(out: &mut impl Write, report: &ImageReport) -> std::io::Result<()> {
    writeln!(
        out,
        "{}: {} × {} px, {} tags, {:.1} ms",
        report.image,
        report.width,
        report.height,
        report.detections.len(),
        report.ms
    )?;
    for d in &report.detections {
        let t = &d.detection;
        let [x, y] = t.center_px;
        write!(
            out,
            "  id {:3}  hamming {}  margin {:6.1}  centre ({x:7.2}, {y:7.2}) px",
            t.id, t.hamming, t.decision_margin
        )?;
        match &d.pose {
            Some(Some(p)) => {
                let [tx, ty, tz] = [p.translation_m.x, p.translation_m.y, p.translation_m.z];
                write!(
                    out,
                    "  t ({tx:.3}, {ty:.3}, {tz:.3}) m  reprojection {:.2} px",
                    p.reprojection_px
                )?;
            }
            Some(None) => write!(out, "  no pose")?,
            None => {}
        }
        writeln!(out)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::files::parse_camera;
    use robot_core::perception::tag_pose::solve_tag_pose;

    const PI_CAMERA: &str = "width = 640\nheight = 480\nfx = 505.0\nfy = 503.0\n\
                             cx = 318.0\ncy = 242.0\n\
                             distortion = [0.16, -0.42, 0.001, -0.002, 0.25]\n";

    #[test]
    fn a_camera_file_reads_with_its_distortion() {
        let camera = parse_camera(PI_CAMERA).expect("a camera");
        assert_eq!((camera.width, camera.fx), (640, 505.0));
        assert_eq!(camera.distortion, Some([0.16, -0.42, 0.001, -0.002, 0.25]));
        let plain = PI_CAMERA.lines().take(6).collect::<Vec<_>>().join("\n");
        assert_eq!(parse_camera(&plain).expect("a camera").distortion, None);
    }

    #[test]
    fn a_camera_file_out_of_range_or_unknown_is_refused_naming_the_field() {
        let zero_fx = PI_CAMERA.replace("fx = 505.0", "fx = 0.0");
        let e = parse_camera(&zero_fx).expect_err("fx = 0");
        assert!(
            format!("{e:#}").contains("fx = 0 is outside its range"),
            "{e:#}"
        );
        let typo = PI_CAMERA.replace("fy =", "fyy =");
        let e = parse_camera(&typo).expect_err("unknown field");
        assert!(format!("{e:#}").contains("fyy"), "{e:#}");
        let short = PI_CAMERA.replace("0.25]", "]");
        assert!(parse_camera(&short).is_err());
    }

    #[test]
    fn a_pose_prints_with_its_rotation_row_by_row() {
        let camera = parse_camera(PI_CAMERA).expect("a camera");
        // A tag turned away on its right and tilted: its rotation is not symmetric.
        let corners = [
            [300.0, 262.0],
            [342.0, 256.0],
            [340.0, 214.0],
            [301.0, 222.0],
        ];
        let pose = solve_tag_pose(&corners, &camera, 0.08).expect("a pose");
        let m = pose.rotation.matrix();
        assert!((m[(0, 1)] - m[(1, 0)]).abs() > 1e-3, "{m}");
        let json = serde_json::to_value(pose).expect("serialises");
        for i in 0..3 {
            assert_eq!(json["t_m"][i], pose.translation_m[i], "{json}");
            for j in 0..3 {
                assert_eq!(json["R"][i][j], m[(i, j)], "row {i}, column {j}: {json}");
            }
        }
        assert_eq!(json["reprojection_px"], pose.reprojection_px);
    }
}
