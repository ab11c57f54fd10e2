//! Cones by colour: pixels thresholded in HSV per colour, grouped into 8-connected blobs, and
//! the blobs that look like a cone (narrower on top, about half their box filled) kept; then
//! where a cone's base pixel lies on the floor (or on a crate's top).
//!
//! The course's `mbot_vision` finds cones with a YOLO model; on the simulator's renders and
//! the warehouse's plain backgrounds, colour is enough and needs no training data.

use image::RgbImage;
use mbot_firmware::bounds::{check, OutOfRange};
use nalgebra::{Isometry3, Point2 as Pixel, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::ConeColour;
use crate::camera::{CameraIntrinsics, CameraMount};
use crate::geometry::{Point2, Pose2};

/// The pixels of one colour: a hue band, and enough saturation and colour to be paint rather
/// than a grey surface or a dark one's noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColourRange {
    /// The band's start, degrees; the band runs up from here, past 360 if `hue_to_deg` is
    /// smaller.
    pub hue_from_deg: f64,
    /// The band's end, degrees.
    pub hue_to_deg: f64,
    /// Least saturation, (max − min) / max of the channels, 0…1.
    pub saturation_min: f64,
    /// Least chroma, (max − min) of the channels over 255: dark pixels' noise is saturated
    /// but has little chroma.
    pub chroma_min: f64,
}

impl ColourRange {
    /// Hues 0…360, saturation and chroma 0…1.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("hue_from_deg", self.hue_from_deg, 0.0, 360.0)?;
        check("hue_to_deg", self.hue_to_deg, 0.0, 360.0)?;
        check("saturation_min", self.saturation_min, 0.0, 1.0)?;
        check("chroma_min", self.chroma_min, 0.0, 1.0)
    }

    fn contains(&self, hue_deg: f32, saturation: f32, chroma: f32) -> bool {
        let (from, to) = (self.hue_from_deg as f32, self.hue_to_deg as f32);
        let in_band = if from <= to {
            (from..=to).contains(&hue_deg)
        } else {
            hue_deg >= from || hue_deg <= to
        };
        in_band && saturation >= self.saturation_min as f32 && chroma >= self.chroma_min as f32
    }
}

/// The detector's settings: a colour range per cone colour, and what a cone's blob looks like.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConeDetectorConfig {
    /// Red cones' pixels.
    pub red: ColourRange,
    /// Green cones' pixels.
    pub green: ColourRange,
    /// Blue cones' pixels.
    pub blue: ColourRange,
    /// Yellow cones' pixels.
    pub yellow: ColourRange,
    /// Blobs smaller than this are noise or too far to place, px.
    pub min_area_px: u32,
    /// At most this many detections, the most confident first.
    pub max_blobs: u32,
    /// A cone's blob fills about half its box (a triangle on a flat ellipse): blobs filling
    /// less are ragged, more are boxes.
    pub fill_min: f64,
    /// See `fill_min`.
    pub fill_max: f64,
    /// A cone is narrower on top: the mean width of the blob's top third over its bottom
    /// third's may be at most this.
    pub taper_max: f64,
    /// Detections less sure than this are dropped, 0…1.
    pub confidence_min: f64,
}

impl Default for ConeDetectorConfig {
    /// Tuned on the simulator's renders at exposures 0.6…1.5 with the Pi camera's noise.
    fn default() -> Self {
        ConeDetectorConfig {
            red: ColourRange {
                hue_from_deg: 340.0,
                hue_to_deg: 15.0,
                saturation_min: 0.6,
                chroma_min: 0.1,
            },
            green: ColourRange {
                hue_from_deg: 90.0,
                hue_to_deg: 165.0,
                saturation_min: 0.5,
                chroma_min: 0.08,
            },
            blue: ColourRange {
                hue_from_deg: 200.0,
                hue_to_deg: 250.0,
                saturation_min: 0.5,
                chroma_min: 0.08,
            },
            yellow: ColourRange {
                hue_from_deg: 40.0,
                hue_to_deg: 70.0,
                saturation_min: 0.6,
                chroma_min: 0.1,
            },
            min_area_px: 40,
            max_blobs: 16,
            fill_min: 0.3,
            fill_max: 0.85,
            taper_max: 0.85,
            confidence_min: 0.1,
        }
    }
}

impl ConeDetectorConfig {
    /// Each colour range in its bounds; blobs of 1…10⁶ px, 1…1024 of them; fill and taper
    /// fractions 0…1 with the fill's bounds in order; confidence 0…1.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        self.red.validate().map_err(|e| e.within("red"))?;
        self.green.validate().map_err(|e| e.within("green"))?;
        self.blue.validate().map_err(|e| e.within("blue"))?;
        self.yellow.validate().map_err(|e| e.within("yellow"))?;
        check("min_area_px", f64::from(self.min_area_px), 1.0, 1e6)?;
        check("max_blobs", f64::from(self.max_blobs), 1.0, 1024.0)?;
        check("fill_min", self.fill_min, 0.0, 1.0)?;
        check("fill_max", self.fill_max, self.fill_min, 1.0)?;
        check("taper_max", self.taper_max, 0.0, 1.0)?;
        check("confidence_min", self.confidence_min, 0.0, 1.0)
    }

    /// The colour ranges in the order of [`TESTED`].
    fn ranges(&self) -> [ColourRange; 4] {
        [self.red, self.yellow, self.green, self.blue]
    }
}

/// The order a pixel is tested against the colours: the first range it is in wins.
const TESTED: [ConeColour; 4] = [
    ConeColour::Red,
    ConeColour::Yellow,
    ConeColour::Green,
    ConeColour::Blue,
];

/// One cone found in an image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConeDetection {
    /// Its colour.
    pub colour: ConeColour,
    /// The blob's box, px: `[x0, y0, x1, y1]`, the first column and row in it and the first
    /// ones past it.
    pub bbox_px: [u32; 4],
    /// The bottom centre of the blob, px (OpenCV's convention: pixel centres at whole
    /// numbers), the bottom edge placed to a fraction of a pixel from the colour's fall-off.
    /// For a cone on the floor it is the point of its base nearest the camera; a blob cut by
    /// the image's bottom has its base on that edge.
    pub base_px: [f64; 2],
    /// The blob's pixels.
    pub area_px: u32,
    /// 0…1: larger, cone-shaped blobs score higher.
    pub confidence: f64,
}

/// Finds cones by colour.
#[derive(Debug, Clone)]
pub struct ConeDetector {
    config: ConeDetectorConfig,
}

/// A blob of one colour: its pixels' count and box.
#[derive(Debug, Clone, Copy)]
struct Blob {
    colour: ConeColour,
    area: u32,
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
}

impl ConeDetector {
    /// A detector with `config`; refused when a setting is outside its range.
    pub fn new(config: ConeDetectorConfig) -> Result<Self, OutOfRange> {
        config.validate()?;
        Ok(ConeDetector { config })
    }

    /// Its settings.
    pub fn config(&self) -> &ConeDetectorConfig {
        &self.config
    }

    /// Every cone in `image`, the most confident first. The work is linear in the pixels.
    pub fn detect(&self, image: &RgbImage) -> Vec<ConeDetection> {
        let classes = self.classify(image);
        let (labels, blobs) = blobs(&classes, image.width(), image.height());
        let mut found: Vec<ConeDetection> = blobs
            .iter()
            .enumerate()
            .filter(|(_, b)| b.area >= self.config.min_area_px)
            .filter_map(|(i, b)| self.judge(image, &labels, i as u32 + 1, b))
            .collect();
        found.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
        found.truncate(self.config.max_blobs as usize);
        found
    }

    /// Each pixel's colour class: 0 for none, else 1 + the colour's index in [`TESTED`].
    fn classify(&self, image: &RgbImage) -> Vec<u8> {
        let ranges = self.config.ranges();
        // Most pixels are grey: below every range's chroma, no hue is worth computing.
        let least = ranges.iter().map(|r| r.chroma_min).fold(1.0, f64::min);
        let grey_below = (least * 255.0).floor() as u8;
        image
            .pixels()
            .map(|p| {
                let [r, g, b] = p.0;
                if r.max(g).max(b) - r.min(g).min(b) < grey_below {
                    return 0;
                }
                let (hue, saturation, chroma) = hsv(p.0);
                ranges
                    .iter()
                    .position(|r| r.contains(hue, saturation, chroma))
                    .map_or(0, |i| i as u8 + 1)
            })
            .collect()
    }

    /// The detection a blob makes, if it looks like a cone.
    fn judge(&self, image: &RgbImage, labels: &[u32], id: u32, b: &Blob) -> Option<ConeDetection> {
        let w = image.width() as usize;
        let (bw, bh) = (b.x1 - b.x0, b.y1 - b.y0);
        let widths: Vec<u32> = (b.y0..b.y1)
            .map(|y| {
                let row = &labels[y as usize * w..][b.x0 as usize..b.x1 as usize];
                row.iter().filter(|&&l| l == id).count() as u32
            })
            .collect();
        let third = (bh as usize / 3).max(1);
        let mean = |ws: &[u32]| f64::from(ws.iter().sum::<u32>()) / ws.len() as f64;
        let taper = mean(&widths[..third]) / mean(&widths[widths.len() - third..]).max(1.0);
        let fill = f64::from(b.area) / (f64::from(bw) * f64::from(bh));
        let c = &self.config;
        if !(c.fill_min..=c.fill_max).contains(&fill) || taper > c.taper_max {
            return None;
        }
        let area_score = f64::from(b.area) / f64::from(b.area + c.min_area_px);
        let fill_score = 1.0 - ((fill - 0.55).abs() / 0.45).min(1.0);
        let confidence = (area_score * fill_score * (1.0 - taper)).clamp(0.0, 1.0);
        if confidence < c.confidence_min {
            return None;
        }
        Some(ConeDetection {
            colour: b.colour,
            bbox_px: [b.x0, b.y0, b.x1, b.y1],
            base_px: base(image, labels, id, b),
            area_px: b.area,
            confidence,
        })
    }
}

/// Hue (degrees), saturation and chroma (0…1) of an RGB pixel; a grey's hue is 0.
fn hsv([r, g, b]: [u8; 3]) -> (f32, f32, f32) {
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    if max == min {
        return (0.0, 0.0, 0.0);
    }
    let chroma = f32::from(max - min);
    let (fr, fg, fb) = (f32::from(r), f32::from(g), f32::from(b));
    let sector = if max == r {
        (fg - fb) / chroma
    } else if max == g {
        (fb - fr) / chroma + 2.0
    } else {
        (fr - fg) / chroma + 4.0
    };
    let hue = (60.0 * sector).rem_euclid(360.0);
    (hue, chroma / f32::from(max), chroma / 255.0)
}

/// 8-connected blobs of equal non-zero class: each pixel's blob (0 for none, else 1 + the
/// blob's index) and the blobs. Every pixel is visited once.
fn blobs(classes: &[u8], width: u32, height: u32) -> (Vec<u32>, Vec<Blob>) {
    let (w, h) = (width as usize, height as usize);
    let mut labels = vec![0u32; classes.len()];
    let mut found = Vec::new();
    let mut stack = Vec::new();
    for start in 0..classes.len() {
        let class = classes[start];
        if class == 0 || labels[start] != 0 {
            continue;
        }
        let id = found.len() as u32 + 1;
        let (x, y) = ((start % w) as u32, (start / w) as u32);
        let mut blob = Blob {
            colour: TESTED[class as usize - 1],
            area: 0,
            x0: x,
            y0: y,
            x1: x + 1,
            y1: y + 1,
        };
        labels[start] = id;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            blob.area += 1;
            blob.x0 = blob.x0.min(x as u32);
            blob.x1 = blob.x1.max(x as u32 + 1);
            blob.y0 = blob.y0.min(y as u32);
            blob.y1 = blob.y1.max(y as u32 + 1);
            for ny in y.saturating_sub(1)..(y + 2).min(h) {
                for nx in x.saturating_sub(1)..(x + 2).min(w) {
                    let j = ny * w + nx;
                    if classes[j] == class && labels[j] == 0 {
                        labels[j] = id;
                        stack.push(j);
                    }
                }
            }
        }
        found.push(blob);
    }
    (labels, found)
}

/// The blob's bottom centre: the middle of its box across, and down where the colour's chroma
/// falls halfway from the blob's to what lies below it, in the columns around the middle.
fn base(image: &RgbImage, labels: &[u32], id: u32, b: &Blob) -> [f64; 2] {
    let (w, h) = (image.width(), image.height());
    let middle = f64::from(b.x0 + b.x1 - 1) / 2.0;
    let half_span = ((b.x1 - b.x0) / 10).max(1);
    let centre = middle.round() as u32;
    let chroma = |u: u32, v: u32| f64::from(hsv(image.get_pixel(u, v).0).2);
    let mut edges = Vec::new();
    for u in centre.saturating_sub(half_span)..(centre + half_span + 1).min(b.x1) {
        let Some(bottom) = (b.y0..b.y1)
            .rev()
            .find(|&v| labels[v as usize * w as usize + u as usize] == id)
        else {
            continue;
        };
        if bottom + 1 >= h {
            // Cut by the image's edge.
            edges.push(f64::from(bottom) + 0.5);
            continue;
        }
        let inside = chroma(u, bottom.saturating_sub(2).max(b.y0));
        let outside = chroma(u, (bottom + 2).min(h - 1));
        let half = (inside + outside) / 2.0;
        let crossing = (bottom.saturating_sub(1)..(bottom + 2).min(h - 1)).find_map(|v| {
            let (a, c) = (chroma(u, v), chroma(u, v + 1));
            ((a - half) * (c - half) <= 0.0 && a != c).then(|| f64::from(v) + (a - half) / (a - c))
        });
        edges.push(crossing.unwrap_or(f64::from(bottom) + 0.5));
    }
    let bottom = if edges.is_empty() {
        f64::from(b.y1) - 0.5
    } else {
        edges.iter().sum::<f64>() / edges.len() as f64
    };
    [middle, bottom]
}

/// The camera's optical centre and the ray through `pixel`, map frame.
fn map_ray(
    intrinsics: &CameraIntrinsics,
    mount: &CameraMount,
    robot_pose: Pose2,
    pixel: [f64; 2],
) -> (Point3<f64>, Vector3<f64>) {
    let robot = Isometry3::from_parts(
        Translation3::new(robot_pose.x, robot_pose.y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), robot_pose.theta),
    );
    let camera_to_map = robot * mount.camera_to_robot();
    let ray = intrinsics.ray(&Pixel::new(pixel[0], pixel[1]));
    (
        Point3::from(camera_to_map.translation.vector),
        camera_to_map.rotation * ray.into_inner(),
    )
}

/// Where the ray of `base_px` meets the horizontal plane `height_above_floor_m` up (0 for the
/// floor, a crate's size for its top), map frame; `None` if it never does in front of the
/// camera.
pub fn floor_position(
    intrinsics: &CameraIntrinsics,
    mount: &CameraMount,
    robot_pose: Pose2,
    base_px: [f64; 2],
    height_above_floor_m: f64,
) -> Option<Point2> {
    let (origin, ray) = map_ray(intrinsics, mount, robot_pose, base_px);
    let t = (height_above_floor_m - origin.z) / ray.z;
    (t.is_finite() && t > 0.0).then(|| Point2::new(origin.x + t * ray.x, origin.y + t * ray.y))
}

/// The centre of a cone's base from its detection's `base_px`: the base's nearest point to
/// the camera is what the blob's bottom shows, so the centre is `base_radius_m` further along
/// the line of sight.
pub fn cone_centre(
    intrinsics: &CameraIntrinsics,
    mount: &CameraMount,
    robot_pose: Pose2,
    base_px: [f64; 2],
    height_above_floor_m: f64,
    base_radius_m: f64,
) -> Option<Point2> {
    let near = floor_position(intrinsics, mount, robot_pose, base_px, height_above_floor_m)?;
    let (origin, _) = map_ray(intrinsics, mount, robot_pose, base_px);
    let (dx, dy) = (near.x - origin.x, near.y - origin.y);
    let length = dx.hypot(dy);
    if length < 1e-9 {
        return Some(near);
    }
    let scale = base_radius_m / length;
    Some(Point2::new(near.x + dx * scale, near.y + dy * scale))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::camera_view::{CameraView, CameraViewConfig};
    use crate::sim::{ConeSpec, CrateSpec, World, WorldFile};
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    /// A Pi camera module v2 at 640 × 480, with the distortion of a typical calibration: the
    /// simulated camera's.
    fn pi_camera() -> CameraIntrinsics {
        CameraIntrinsics::default()
    }

    const WAREHOUSE: &str = include_str!("../../../static/worlds/warehouse.world");

    /// A 5 × 4 m room with the robot at its origin, and `items` (world file lines).
    fn room(items: &str) -> WorldFile {
        let walls = "start 0 0 0\nwall -1 -2 4 -2\nwall 4 -2 4 2\nwall 4 2 -1 2\nwall -1 2 -1 -2\n";
        WorldFile::parse(&format!("{walls}{items}")).expect("a valid world")
    }

    /// The default camera in `world` at each exposure and noise (grey levels).
    fn cameras(world: &WorldFile, conditions: &[(f64, f64)]) -> Vec<CameraView> {
        conditions
            .iter()
            .map(|&(exposure, noise_sigma_levels)| {
                let config = CameraViewConfig {
                    exposure,
                    noise_sigma_levels,
                    ..CameraViewConfig::default()
                };
                CameraView::new(world, pi_camera(), CameraMount::default(), config)
                    .expect("a valid camera")
            })
            .collect()
    }

    /// Dark and noisy, as the Pi camera indoors, and bright.
    const CONDITIONS: [(f64, f64); 3] = [(0.6, 6.0), (1.0, 3.0), (1.5, 4.5)];

    fn detector() -> ConeDetector {
        ConeDetector::new(ConeDetectorConfig::default()).expect("valid defaults")
    }

    /// A cone of the world: colour, base centre (map frame, m), height above the floor of its
    /// base, its height and its base radius.
    type Truth = (ConeColour, Point3<f64>, f64, f64);

    fn truths(world: &WorldFile) -> Vec<Truth> {
        let on_crates = world.crates.iter().map(|c| {
            let base = Point3::new(c.centre.x, c.centre.y, c.size_m);
            (
                c.cone,
                base,
                CrateSpec::CONE_HEIGHT_M,
                CrateSpec::CONE_BASE_RADIUS_M,
            )
        });
        let drop_offs = world.cones.iter().map(|c| {
            let base = Point3::new(c.position.x, c.position.y, 0.0);
            (c.colour, base, ConeSpec::HEIGHT_M, ConeSpec::BASE_RADIUS_M)
        });
        on_crates.chain(drop_offs).collect()
    }

    /// The pixel of a map point seen from `pose`, if in front of the camera.
    fn pixel(pose: Pose2, point: &Point3<f64>) -> Option<Pixel<f64>> {
        let (eye, _) = map_ray(&pi_camera(), &CameraMount::default(), pose, [0.0, 0.0]);
        let robot = Isometry3::from_parts(
            Translation3::new(pose.x, pose.y, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pose.theta),
        );
        let map_to_camera = (robot * CameraMount::default().camera_to_robot()).inverse();
        debug_assert!((map_to_camera * eye).coords.norm() < 1e-9);
        pi_camera().project(&(map_to_camera * point))
    }

    /// The camera's optical centre on the floor plan.
    fn eye(pose: Pose2) -> Point2 {
        let (eye, _) = map_ray(&pi_camera(), &CameraMount::default(), pose, [0.0, 0.0]);
        Point2::new(eye.x, eye.y)
    }

    /// Pixels of a cone's apex, the base's nearest point and its two sides.
    fn outline(pose: Pose2, cone: &Truth) -> Vec<Pixel<f64>> {
        let (_, base, height, radius) = *cone;
        let eye = eye(pose);
        let towards = Vector3::new(base.x - eye.x, base.y - eye.y, 0.0).normalize();
        let side = Vector3::new(-towards.y, towards.x, 0.0);
        [
            base + Vector3::z() * height,
            base - towards * radius,
            base + side * radius,
            base - side * radius,
        ]
        .iter()
        .filter_map(|p| pixel(pose, p))
        .collect()
    }

    /// Whether a cone is wholly in the image, and nothing solid lies on the floor between the
    /// camera and it (its own crate aside).
    fn in_plain_view(world: &WorldFile, pose: Pose2, cone: &Truth) -> bool {
        let pixels = outline(pose, cone);
        let camera = pi_camera();
        let inside = pixels.len() == 4
            && pixels.iter().all(|p| {
                (3.0..f64::from(camera.width) - 3.0).contains(&p.x)
                    && (3.0..f64::from(camera.height) - 3.0).contains(&p.y)
            });
        let World::Walls(walls) = &world.world else {
            return false;
        };
        let own: Vec<_> = world
            .crates
            .iter()
            .filter(|c| c.centre.x == cone.1.x && c.centre.y == cone.1.y)
            .flat_map(CrateSpec::sides)
            .collect();
        let (eye, target) = (eye(pose), Point2::new(cone.1.x, cone.1.y));
        let angle = (target.y - eye.y).atan2(target.x - eye.x);
        let others = World::Walls(walls.iter().filter(|s| !own.contains(s)).copied().collect());
        inside
            && others
                .ray_distance(eye, angle, eye.distance_to(target))
                .is_none()
    }

    /// The box around a cone's image, from points all over its side.
    fn projected_box(pose: Pose2, cone: &Truth) -> Option<[f64; 4]> {
        let (_, base, height, radius) = *cone;
        let eye = eye(pose);
        let towards = Vector3::new(base.x - eye.x, base.y - eye.y, 0.0).normalize();
        let side = Vector3::new(-towards.y, towards.x, 0.0);
        let pixels: Vec<Pixel<f64>> = (0..=10)
            .flat_map(|k| {
                let up = f64::from(k) / 10.0;
                let centre = base + Vector3::z() * (height * up);
                let r = radius * (1.0 - up);
                [side * r, -side * r, -towards * r].map(|offset| centre + offset)
            })
            .filter_map(|p| pixel(pose, &p))
            .collect();
        (!pixels.is_empty()).then(|| {
            pixels.iter().fold(
                [f64::MAX, f64::MAX, f64::MIN, f64::MIN],
                |[x0, y0, x1, y1], p| [x0.min(p.x), y0.min(p.y), x1.max(p.x), y1.max(p.y)],
            )
        })
    }

    /// Whether a detection is one of `cones` of its colour: its box's centre lies in the
    /// cone's image.
    fn explained(detection: &ConeDetection, pose: Pose2, cones: &[Truth]) -> bool {
        let [x0, y0, x1, y1] = detection.bbox_px.map(f64::from);
        let (x, y) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        cones.iter().filter(|c| c.0 == detection.colour).any(|c| {
            projected_box(pose, c).is_some_and(|[bx0, by0, bx1, by1]| {
                (bx0 - 3.0..bx1 + 3.0).contains(&x) && (by0 - 3.0..by1 + 3.0).contains(&y)
            })
        })
    }

    #[test]
    fn every_cone_in_view_is_found_with_its_colour_and_none_is_confused() {
        let world = WorldFile::parse(WAREHOUSE).expect("the warehouse");
        let cones = truths(&world);
        let detector = detector();
        let poses = [
            world.start,
            Pose2::new(0.4, 1.25, -0.4),
            Pose2::new(0.4, 1.25, 0.5),
            Pose2::new(1.2, 1.2, 0.0),
            Pose2::new(1.5, 1.25, -0.3),
            Pose2::new(1.6, 1.2, 0.6),
            Pose2::new(0.5, 0.4, 0.3),
            Pose2::new(0.6, 2.1, -0.2),
            Pose2::new(2.4, 1.25, 1.2),
            Pose2::new(2.4, 1.25, -1.2),
        ];
        let mut seen = 0;
        let cameras = cameras(&world, &CONDITIONS);
        for (k, pose) in poses.iter().enumerate() {
            for (j, ((exposure, _), camera)) in CONDITIONS.iter().zip(&cameras).enumerate() {
                let image = camera.render(*pose, &mut StdRng::seed_from_u64((10 * k + j) as u64));
                let found = detector.detect(&image);
                for cone in cones.iter().filter(|c| in_plain_view(&world, *pose, c)) {
                    seen += 1;
                    assert!(
                        found.iter().any(|d| explained(d, *pose, std::slice::from_ref(cone))),
                        "pose {pose:?}, exposure {exposure}: the {:?} cone at {} is missed; {found:?}",
                        cone.0,
                        cone.1
                    );
                }
                for d in &found {
                    assert!(
                        explained(d, *pose, &cones),
                        "pose {pose:?}, exposure {exposure}: {d:?} is no cone of its colour"
                    );
                }
            }
        }
        assert!(seen >= 20, "only {seen} cones were in plain view");
    }

    #[test]
    fn drop_off_cones_are_placed_within_3_cm_from_half_a_metre_to_one_and_a_half() {
        let detector = detector();
        let camera_x = CameraMount::default().position_m[0];
        for (k, distance_m) in [0.5, 0.8, 1.1, 1.5].into_iter().enumerate() {
            for (j, condition) in CONDITIONS.into_iter().enumerate() {
                // Side by side, the blue one a little nearer.
                let (blue, yellow) = (
                    Point2::new(camera_x + distance_m - 0.05, 0.13),
                    Point2::new(camera_x + distance_m, -0.14 - 0.05 * j as f64),
                );
                let world = room(&format!(
                    "cone {} {} blue\ncone {} {} yellow\n",
                    blue.x, blue.y, yellow.x, yellow.y
                ));
                let pose = Pose2::default();
                let camera = &cameras(&world, &[condition])[0];
                let image = camera.render(pose, &mut StdRng::seed_from_u64((10 * k + j) as u64));
                let found = detector.detect(&image);
                for (colour, truth) in [(ConeColour::Blue, blue), (ConeColour::Yellow, yellow)] {
                    let d = found
                        .iter()
                        .find(|d| d.colour == colour)
                        .unwrap_or_else(|| {
                            panic!("{distance_m} m, {condition:?}: {colour:?} missed")
                        });
                    let centre = cone_centre(
                        &pi_camera(),
                        &CameraMount::default(),
                        pose,
                        d.base_px,
                        0.0,
                        ConeSpec::BASE_RADIUS_M,
                    )
                    .expect("on the floor");
                    let error = centre.distance_to(truth);
                    assert!(
                        error < 0.03,
                        "{distance_m} m, {condition:?}: {colour:?} {error} m off"
                    );
                }
                assert_eq!(found.len(), 2, "{found:?}");
            }
        }
    }

    #[test]
    fn scenes_without_cones_in_view_have_no_detections() {
        let world = WorldFile::parse(WAREHOUSE).expect("the warehouse");
        let cones = truths(&world);
        let detector = detector();
        // Close to the crates (their cones above the image), and at walls and corners.
        let mut poses: Vec<Pose2> = world
            .crates
            .iter()
            .flat_map(|c| {
                (0..4).map(move |k| {
                    let face = c.heading_rad + f64::from(k) * std::f64::consts::FRAC_PI_2;
                    let (s, co) = face.sin_cos();
                    let back = c.size_m / 2.0 + 0.5;
                    Pose2::new(
                        c.centre.x + back * co,
                        c.centre.y + back * s,
                        face + std::f64::consts::PI,
                    )
                })
            })
            .collect();
        poses.extend([
            Pose2::new(0.4, 1.25, std::f64::consts::PI),
            Pose2::new(0.5, 0.4, -2.4),
            Pose2::new(2.5, 1.25, -0.6),
            Pose2::new(1.5, 1.25, -1.57),
            Pose2::new(0.6, 0.6, -1.57),
            Pose2::new(2.2, 0.7, -1.2),
            Pose2::new(2.0, 2.0, 1.57),
            Pose2::new(0.5, 2.0, 2.4),
            Pose2::new(2.6, 1.25, 0.0),
            Pose2::new(1.2, 1.2, 2.2),
        ]);
        let mut checked = 0;
        let cameras = cameras(&world, &CONDITIONS);
        for (k, pose) in poses.iter().enumerate() {
            let no_cone_in_image = cones.iter().all(|c| {
                projected_box(*pose, c)
                    .is_none_or(|[x0, y0, x1, y1]| x1 < 0.0 || y1 < 0.0 || x0 > 640.0 || y0 > 480.0)
            });
            if !no_cone_in_image {
                continue;
            }
            checked += 1;
            for (j, ((exposure, _), camera)) in CONDITIONS.iter().zip(&cameras).enumerate() {
                let image = camera.render(*pose, &mut StdRng::seed_from_u64((10 * k + j) as u64));
                let found = detector.detect(&image);
                assert!(
                    found.is_empty(),
                    "pose {pose:?}, exposure {exposure}: {found:?}"
                );
            }
        }
        assert!(checked >= 10, "only {checked} poses without cones");
    }

    #[test]
    fn floor_position_inverts_the_projection_of_a_point_on_the_plane() {
        let (camera, mount) = (pi_camera(), CameraMount::default());
        let pose = Pose2::new(1.0, -0.5, 0.7);
        let robot = Isometry3::from_parts(
            Translation3::new(pose.x, pose.y, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pose.theta),
        );
        let map_to_camera = (robot * mount.camera_to_robot()).inverse();
        for (x, y, z) in [(1.6, -0.1, 0.0), (2.0, 0.3, 0.15), (1.3, 0.1, 0.05)] {
            let p = camera
                .project(&(map_to_camera * Point3::new(x, y, z)))
                .expect("in front");
            assert!(camera.contains(&p), "{p}");
            let back = floor_position(&camera, &mount, pose, [p.x, p.y], z).expect("on the plane");
            assert!(back.distance_to(Point2::new(x, y)) < 1e-6, "{back:?}");
        }
        // Above the horizon the ray never comes down to the floor.
        assert_eq!(
            floor_position(&camera, &mount, pose, [320.0, 0.0], 0.0),
            None
        );
        assert_eq!(
            floor_position(&camera, &mount, pose, [f64::NAN, 9.0], 0.0),
            None
        );
    }

    /// A grey page with `shape(x, y)` painted red.
    fn painted(shape: impl Fn(f64, f64) -> bool) -> RgbImage {
        RgbImage::from_fn(200, 150, |x, y| {
            if shape(f64::from(x), f64::from(y)) {
                image::Rgb([200, 30, 25])
            } else {
                image::Rgb([140, 140, 136])
            }
        })
    }

    #[test]
    fn only_blobs_shaped_like_cones_are_cones() {
        let detector = detector();
        // An upright triangle with a rounded foot: a cone.
        let cone = painted(|x, y| {
            let half_width = (y - 40.0) * 0.4;
            (40.0..100.0).contains(&y) && (x - 100.0).abs() <= half_width
        });
        let found = detector.detect(&cone);
        assert_eq!(found.len(), 1, "{found:?}");
        let d = found[0];
        assert_eq!(d.colour, ConeColour::Red);
        assert_eq!((d.bbox_px[1], d.bbox_px[3]), (40, 100));
        assert!(
            (d.base_px[0] - 100.0).abs() < 0.5 && (d.base_px[1] - 99.5).abs() < 0.5,
            "{d:?}"
        );
        assert!(d.confidence > 0.3, "{d:?}");
        for (name, not_a_cone) in [
            (
                "a box",
                painted(|x, y| (50.0..90.0).contains(&x) && (40.0..100.0).contains(&y)),
            ),
            ("a disc", painted(|x, y| (x - 100.0).hypot(y - 70.0) < 25.0)),
            (
                "upside down",
                painted(|x, y| {
                    (40.0..100.0).contains(&y) && (x - 100.0).abs() <= (100.0 - y) * 0.4
                }),
            ),
            ("a speck", painted(|x, y| (x - 100.0).hypot(y - 70.0) < 3.0)),
        ] {
            let found = detector.detect(&not_a_cone);
            assert!(found.is_empty(), "{name}: {found:?}");
        }
    }

    #[test]
    fn settings_outside_their_range_are_refused_naming_the_field() {
        let config = ConeDetectorConfig {
            blue: ColourRange {
                saturation_min: 1.5,
                ..ConeDetectorConfig::default().blue
            },
            ..ConeDetectorConfig::default()
        };
        let e = ConeDetector::new(config).expect_err("saturation above 1");
        assert!(e.to_string().contains("blue.saturation_min"), "{e}");
        let inverted = ConeDetectorConfig {
            fill_min: 0.9,
            fill_max: 0.5,
            ..ConeDetectorConfig::default()
        };
        assert!(ConeDetector::new(inverted).is_err());
    }
}
