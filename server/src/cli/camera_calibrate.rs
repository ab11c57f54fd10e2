//! `botlab camera-calibrate IMAGES... --board aprilgrid:... --out camera.toml`: the camera's
//! focal lengths, principal point and plumb-bob distortion from photos of an AprilGrid board,
//! as the course calibrates with a checkerboard, written as a camera file; or, with
//! `--print-board`, the board to print.

use crate::files::{read_image_bytes, write_atomically};
use anyhow::{ensure, Context, Result};
use image::GrayImage;
use rayon::prelude::*;
use robot_core::camera::MAX_SIDE_PX;
use robot_core::perception::calibration::{
    board_image, AprilGrid, Calibration, CalibrationConfig, CameraCalibrator, ViewOutcome,
};
use robot_core::perception::image_input::{load_image, to_grey};
use robot_core::perception::tags::{TagDetection, TagDetector, TagDetectorConfig};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// The course's bar for a good calibration: a mean reprojection error below this, px.
const GOOD_ERROR_PX: f64 = 0.5;

/// `botlab camera-calibrate`'s arguments.
#[derive(clap::Args, Debug)]
pub struct CameraCalibrateCli {
    /// Photos of the board (PNG or JPEG, all the same size): 10–20, the board tilted 20–45°
    /// left, right, up and down, and reaching into the image's corners in some.
    #[arg(required_unless_present = "print_board")]
    images: Vec<PathBuf>,
    /// The board, `aprilgrid:COLSxROWS:TAG_M:SPACING_M[:FIRST_ID]`: tags across and down, the
    /// black square's edge and the gap between squares as printed (m), the top-left tag's ID.
    #[arg(long)]
    board: AprilGrid,
    /// Where to write the camera file (TOML).
    #[arg(long, required_unless_present = "print_board")]
    out: Option<PathBuf>,
    /// Hold k3 at 0, as OpenCV users do for lenses with little distortion.
    #[arg(long)]
    fix_k3: bool,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Write the board to print to this PNG instead of calibrating (print it at 100%).
    #[arg(long, conflicts_with_all = ["images", "out", "fix_k3", "json"])]
    print_board: Option<PathBuf>,
    /// The printed board's resolution, dots per inch (with --print-board).
    #[arg(long, default_value_t = 300.0)]
    dpi: f64,
}

/// One photo in the report.
#[derive(Serialize)]
struct ImageReport {
    path: PathBuf,
    /// Tags the detector found, the board's or not.
    detected: usize,
    /// The board's tags clear of the image's edges.
    tags: usize,
    #[serde(flatten)]
    outcome: ViewOutcome,
}

#[derive(Serialize)]
struct Report<'a> {
    board: String,
    out: &'a Path,
    good: bool,
    #[serde(flatten)]
    calibration: &'a Calibration,
    images: Vec<ImageReport>,
}

/// Calibrates and writes the camera file (or prints the board); `Ok(false)` when the mean
/// reprojection error is 0.5 px or more (the file is written all the same).
pub fn run(cli: CameraCalibrateCli) -> Result<bool> {
    if let Some(path) = &cli.print_board {
        print_board(&cli.board, path, cli.dpi)?;
        return Ok(true);
    }
    let out = cli.out.as_deref().context("--out is required")?;
    let config = CalibrationConfig {
        fix_k3: cli.fix_k3,
        ..CalibrationConfig::default()
    };
    let calibrator = CameraCalibrator::new(cli.board, config)?;
    let (width, height, views) = detect_all(&cli.images)?;
    let calibration = match calibrator.calibrate(width, height, &views) {
        Ok(calibration) => calibration,
        Err(e) => {
            if !cli.json {
                print_detections(&cli.images, &views);
            }
            return Err(e).context("calibration failed");
        }
    };
    let good = calibration.mean_error_px < GOOD_ERROR_PX;
    let used = calibration
        .views
        .iter()
        .filter(|v| matches!(v.outcome, ViewOutcome::Used { .. }))
        .count();
    let header = format!(
        "# Camera calibration by botlab camera-calibrate, {} (UTC): {used} views of {}.\n\
         # Mean reprojection error {:.3} px (RMS {:.3}, max {:.3}).\n\
         # Pixel coordinates put the image's top-left corner at (0, 0): OpenCV's cx, cy are\n\
         # 0.5 px less.\n",
        utc_date(SystemTime::now()),
        cli.board,
        calibration.mean_error_px,
        calibration.rms_error_px,
        calibration.max_error_px,
    );
    let body = toml::to_string(&calibration.intrinsics).context("cannot encode the camera")?;
    write_atomically(out, format!("{header}{body}").as_bytes())?;

    let images: Vec<ImageReport> = cli
        .images
        .iter()
        .zip(&views)
        .zip(&calibration.views)
        .map(|((path, detections), view)| ImageReport {
            path: path.clone(),
            detected: detections.len(),
            tags: view.tags,
            outcome: view.outcome.clone(),
        })
        .collect();
    let report = Report {
        board: cli.board.to_string(),
        out,
        good,
        calibration: &calibration,
        images,
    };
    if cli.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_table(&report, used);
    }
    Ok(good)
}

/// The board as a PNG with its physical size in it, so that it prints at scale.
fn print_board(board: &AprilGrid, path: &Path, dpi: f64) -> Result<()> {
    mbot_firmware::bounds::check("dpi", dpi, 50.0, 2400.0)?;
    let px_per_m = dpi / 0.0254;
    let image = board_image(board, px_per_m)?;
    let mut png = Vec::new();
    let mut encoder = png::Encoder::new(&mut png, image.width(), image.height());
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_pixel_dims(Some(png::PixelDimensions {
        xppu: px_per_m.round() as u32,
        yppu: px_per_m.round() as u32,
        unit: png::Unit::Meter,
    }));
    let mut writer = encoder.write_header()?;
    writer.write_image_data(image.as_raw())?;
    writer.finish()?;
    write_atomically(path, &png)?;
    let (width_mm, height_mm) = (
        f64::from(image.width()) / px_per_m * 1e3,
        f64::from(image.height()) / px_per_m * 1e3,
    );
    println!(
        "{}: {board}, {} × {} px, {width_mm:.0} × {height_mm:.0} mm at {dpi} dpi; print it at \
         100% and measure a tag: its black square must be {:.1} mm",
        path.display(),
        image.width(),
        image.height(),
        board.tag_size_m * 1e3
    );
    Ok(())
}

/// Every photo's tags, and the photos' common size.
fn detect_all(paths: &[PathBuf]) -> Result<(u32, u32, Vec<Vec<TagDetection>>)> {
    let found: Vec<((u32, u32), Vec<TagDetection>)> = paths
        .par_iter()
        .map_init(
            || TagDetector::new(TagDetectorConfig::default()).map_err(|e| e.to_string()),
            |detector, path| {
                let image = load_grey(path)?;
                let detector = detector.as_mut().map_err(|e| anyhow::anyhow!("{e}"))?;
                let tags = detector
                    .detect(&image)
                    .with_context(|| format!("{}", path.display()))?;
                Ok((image.dimensions(), tags))
            },
        )
        .collect::<Result<_>>()?;
    let Some(&((width, height), _)) = found.first() else {
        anyhow::bail!("no images given");
    };
    for (path, ((w, h), _)) in paths.iter().zip(&found) {
        ensure!(
            (*w, *h) == (width, height),
            "{} is {w} × {h} px, the first image {width} × {height}: all must come from the \
             camera at one resolution",
            path.display()
        );
    }
    Ok((width, height, found.into_iter().map(|(_, t)| t).collect()))
}

/// A photo as grey levels (the detector's, BT.601); a header claiming more than a camera
/// delivers is refused before anything is allocated for it.
fn load_grey(path: &Path) -> Result<GrayImage> {
    let bytes =
        read_image_bytes(path).with_context(|| format!("cannot read {}", path.display()))?;
    let image = load_image(&bytes).with_context(|| {
        format!(
            "{}: not a PNG or JPEG image of at most {MAX_SIDE_PX} px a side",
            path.display()
        )
    })?;
    Ok(to_grey(&image))
}

/// The width of the table's image column: the longest path's.
fn path_width<'a>(paths: impl Iterator<Item = &'a PathBuf>) -> usize {
    paths
        .map(|p| p.display().to_string().chars().count())
        .fold("image".len(), usize::max)
}

/// What each photo showed, when calibration failed.
fn print_detections(paths: &[PathBuf], views: &[Vec<TagDetection>]) {
    let w = path_width(paths.iter());
    println!("{:<w$} {:>5}", "image", "tags");
    for (path, detections) in paths.iter().zip(views) {
        println!("{:<w$} {:>5}", path.display(), detections.len());
    }
}

fn print_table(report: &Report, used: usize) {
    let c = report.calibration;
    let w = path_width(report.images.iter().map(|i| &i.path));
    println!(
        "{:<w$} {:>5} {:>5} {:>8} {:>8}",
        "image", "found", "used", "mean px", "max px"
    );
    for image in &report.images {
        let verdict = match &image.outcome {
            ViewOutcome::Used {
                mean_error_px,
                max_error_px,
                ..
            } => format!("{mean_error_px:>8.3} {max_error_px:>8.3}"),
            ViewOutcome::TooFewTags => "  left out: too few of the board's tags".into(),
            ViewOutcome::Degenerate => "  left out: the board seen edge-on".into(),
        };
        println!(
            "{:<w$} {:>5} {:>5} {verdict}",
            image.path.display(),
            image.detected,
            image.tags
        );
    }
    let i = &c.intrinsics;
    let s = &c.std_dev;
    println!(
        "{} × {} px: fx {:.2} ± {:.2}, fy {:.2} ± {:.2}, cx {:.2} ± {:.2}, cy {:.2} ± {:.2} px",
        i.width, i.height, i.fx, s[0], i.fy, s[1], i.cx, s[2], i.cy, s[3]
    );
    if let Some([k1, k2, p1, p2, k3]) = i.distortion {
        println!("distortion: k1 {k1:.5}, k2 {k2:.5}, p1 {p1:.6}, p2 {p2:.6}, k3 {k3:.5}");
    }
    let verdict = if report.good {
        format!("good (< {GOOD_ERROR_PX} px)")
    } else {
        format!("POOR (≥ {GOOD_ERROR_PX} px): retake blurred or badly lit photos")
    };
    println!(
        "mean reprojection error {:.3} px over {used} views (RMS {:.3}, max {:.3}): {verdict}",
        c.mean_error_px, c.rms_error_px, c.max_error_px
    );
    println!("written to {}", report.out.display());
}

/// The UTC date of `time`, `YYYY-MM-DD`.
fn utc_date(time: SystemTime) -> String {
    let mut days = time
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() / 86_400);
    let leap = |y: u64| (y % 4 == 0 && y % 100 != 0) || y % 400 == 0;
    let mut year = 1970;
    while days >= if leap(year) { 366 } else { 365 } {
        days -= if leap(year) { 366 } else { 365 };
        year += 1;
    }
    let february = if leap(year) { 29 } else { 28 };
    let lengths = [31, february, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31];
    let mut month = 1;
    for length in lengths {
        if days < length {
            break;
        }
        days -= length;
        month += 1;
    }
    format!("{year:04}-{month:02}-{:02}", days + 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn dates_are_utc_calendar_days() {
        let at = |s: u64| utc_date(UNIX_EPOCH + Duration::from_secs(s));
        assert_eq!(at(0), "1970-01-01");
        assert_eq!(at(951_782_400), "2000-02-29");
        assert_eq!(at(1_735_689_599), "2024-12-31");
        assert_eq!(at(4_107_542_400), "2100-03-01");
    }

    #[test]
    fn an_image_larger_than_a_camera_is_refused_from_its_header() {
        let dir = std::env::temp_dir().join(format!("botlab-camera-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        // A PNG header claiming 100 000 × 100 000 px, and no pixels.
        let path = dir.join("huge.png");
        let mut png = Vec::new();
        let mut encoder = png::Encoder::new(&mut png, 100_000, 100_000);
        encoder.set_color(png::ColorType::Grayscale);
        drop(encoder.write_header().expect("a header"));
        std::fs::write(&path, &png).expect("write");
        let err = format!("{:#}", load_grey(&path).expect_err("too large"));
        assert!(err.contains("at most 8192 px"), "{err}");
        let err = format!(
            "{:#}",
            load_grey(&dir.join("missing.png")).expect_err("missing")
        );
        assert!(err.contains("cannot read"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
