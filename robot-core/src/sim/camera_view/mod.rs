//! The simulated camera: what the robot's camera sees of a world, ray-cast pixel by pixel
//! through the lens model, distortion included, so that calibration, tag poses and cone
//! positions found on a render can be checked against the truth.
//!
//! The scene: a light grey floor with a faint texture, the walls (a grid world's occupied
//! cells as boxes: their free-facing sides become walls) `wall_height_m` tall with no tops,
//! the crates as cardboard boxes with their two tags, and the cones. Lighting is an ambient
//! term, brighter from above, plus one directional light, so that faces differ. Then the
//! sensor: exposure gain (jittered per frame), vignetting, the lens's blur (and the smear of
//! a turn during the exposure), noise, 8 bits.
//!
//! Pixel coordinates are OpenCV's, as in [`CameraIntrinsics`]: pixel `(u, v)` is centred at
//! `(u, v)` (the AprilTag library's corners are half a pixel further right and down). Pixels
//! on an edge — between solids, faces or a tag's cells — average four rays.
//!
//! Fast enough for 10 Hz on one core: every pixel's ray is computed once, each 16 × 16 tile
//! of the image tests only the solids whose bounding spheres it can see, and every solid is
//! intersected in closed form.
//!
//! `scene` holds the solids and where rays meet them, `sensor` the blur and the noise.

#[cfg(test)]
mod fixtures;
mod scene;
mod sensor;

use image::RgbImage;
use mbot_firmware::bounds::{check, OutOfRange};
use nalgebra::{
    Isometry3, Point2 as Pixel, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use rand::rngs::SmallRng;
use rand::{Rng, RngCore, SeedableRng};
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::{Mutex, PoisonError};
use thiserror::Error;

use super::world::WorldFile;
use crate::camera::{CameraIntrinsics, CameraMount};
use crate::geometry::Pose2;
use scene::{scene, FloorTexture, Shape, BACKGROUND, FLOOR};
use sensor::{box_kernel, convolve, gaussian_kernel, unit_noise};

/// The camera's settings: its frame rate, and how far its pictures are from perfect.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraViewConfig {
    /// Frames per second the simulator takes.
    pub rate_hz: f64,
    /// Sensor noise, standard deviation in grey levels (0…255) per channel.
    pub noise_sigma_levels: f64,
    /// The lens's blur, Gaussian standard deviation, px.
    pub blur_sigma_px: f64,
    /// Gain: at 1 the brightest surfaces (a lit yellow cone) come out near 220 of 255.
    pub exposure: f64,
    /// Relative standard deviation of the gain from frame to frame (auto-exposure hunting).
    pub exposure_jitter: f64,
    /// How much darker the image's corners are than its centre, 0…1.
    pub vignetting: f64,
    /// Height of the walls, m.
    pub wall_height_m: f64,
    /// Exposure time, s: turning smears the image sideways by the angle turned in it.
    pub exposure_time_s: f64,
    /// Threads a render uses; 1 renders on the caller's thread.
    pub threads: u32,
}

impl Default for CameraViewConfig {
    /// A Pi camera module at 10 Hz indoors.
    fn default() -> Self {
        CameraViewConfig {
            rate_hz: 10.0,
            noise_sigma_levels: 3.0,
            blur_sigma_px: 0.7,
            exposure: 1.0,
            exposure_jitter: 0.03,
            vignetting: 0.25,
            wall_height_m: 0.30,
            exposure_time_s: 0.01,
            threads: 1,
        }
    }
}

impl CameraViewConfig {
    /// 0.1…120 Hz; noise up to 50 levels; blur up to 5 px; gain 0.05…20, jittered by up to
    /// 50 %; vignetting 0…0.9; walls 1 cm…5 m; exposures up to 0.5 s; 1…64 threads.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("rate_hz", self.rate_hz, 0.1, 120.0)?;
        check("noise_sigma_levels", self.noise_sigma_levels, 0.0, 50.0)?;
        check("blur_sigma_px", self.blur_sigma_px, 0.0, 5.0)?;
        check("exposure", self.exposure, 0.05, 20.0)?;
        check("exposure_jitter", self.exposure_jitter, 0.0, 0.5)?;
        check("vignetting", self.vignetting, 0.0, 0.9)?;
        check("wall_height_m", self.wall_height_m, 0.01, 5.0)?;
        check("exposure_time_s", self.exposure_time_s, 0.0, 0.5)?;
        check("threads", f64::from(self.threads), 1.0, 64.0)
    }
}

/// The most wall faces the camera draws: every ray is tested against each one in view.
pub const MAX_WALL_FACES: usize = 4096;

/// Why a camera view could not be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CameraViewError {
    /// A setting, an intrinsic or the mount is outside its range.
    #[error("camera view: {0}")]
    Config(#[from] OutOfRange),
    /// The world has more wall faces than the camera draws.
    #[error("camera view: the world has {0} wall faces, more than {MAX_WALL_FACES}")]
    TooManyWalls(usize),
    /// The render threads could not be started.
    #[error("camera view: {0}")]
    Threads(String),
}

/// The light: ambient (a quarter brighter from straight above than from the side) and one
/// directional light from up and to one side, so that a crate's faces differ.
const AMBIENT: f64 = 0.62;
const DIRECT: f64 = 0.42;
const LIGHT_FROM: [f64; 3] = [-0.35, 0.45, 0.82];

/// Noise streams of consecutive rows start this far apart (the golden ratio in 64 bits).
const ROW_SEED_STEP: u64 = 0x9e37_79b9_7f4a_7c15;

/// Where in a pixel the rays of a supersampled pixel go: a rotated grid, so that each of the
/// four has its own column and row and an edge near horizontal or vertical is placed to a
/// quarter of a pixel.
const SUBPIXELS: [(f64, f64); 4] = [
    (-0.375, -0.125),
    (0.125, -0.375),
    (0.375, 0.125),
    (-0.125, 0.375),
];

/// Tiles of this many pixels square share one list of the solids they can see.
const TILE_PX: usize = 16;

/// A pixel's first sample: its radiance (before the sensor) and what it hit, so that pixels on
/// edges can be found and supersampled.
#[derive(Debug, Clone, Copy, Default)]
struct Sample {
    rgb: [f32; 3],
    key: u32,
}

/// A key's lowest bits: the sample lies on a tag's white cell, on a tag; then the face; the
/// solid's number above those.
const WHITE_CELL: u32 = 1;
const ON_TAG: u32 = 2;
const FACE_SHIFT: u32 = 2;
const SOLID_SHIFT: u32 = 5;

/// What a ray hit first.
#[derive(Debug, Clone, Copy)]
enum Hit {
    Nothing,
    Floor,
    Shape(usize),
}

/// A tile's rays lie within an angle of `axis` (camera frame), kept as its cosine and sine.
#[derive(Debug, Clone, Copy)]
struct TileCone {
    axis: Vector3<f64>,
    cos_half: f64,
    sin_half: f64,
}

/// What one frame needs: the camera's pose and which solids each tile can see.
struct Frame {
    origin: Point3<f64>,
    rotation: Rotation3<f64>,
    /// Tile `i`'s solids are `visible[offsets[i]..offsets[i + 1]]`.
    offsets: Vec<usize>,
    visible: Vec<u32>,
}

/// The robot's camera in a world: renders what it sees from a robot pose.
#[derive(Debug)]
pub struct CameraView {
    config: CameraViewConfig,
    intrinsics: CameraIntrinsics,
    mount: CameraMount,
    shapes: Vec<Shape>,
    /// The solid each shape is part of (a wall is drawn in pieces), for the pixels' keys.
    solids: Vec<u32>,
    /// Each shape's bounding sphere in the map frame: centre and radius.
    bounds: Vec<(Point3<f64>, f64)>,
    width: usize,
    height: usize,
    /// The ray of every pixel centre, camera frame, with a ring of one pixel around the image
    /// so that sub-pixel rays interpolate without special cases: `(width + 2) × (height + 2)`.
    /// Single precision (3·10⁻⁵ px) halves what a frame reads.
    rays: Vec<[f32; 3]>,
    tiles_x: usize,
    tiles: Vec<TileCone>,
    vignette: Vec<f32>,
    /// Towards the directional light, unit.
    light: Vector3<f64>,
    /// The floor's texture.
    floor: FloorTexture,
    pool: Option<rayon::ThreadPool>,
    /// The last frame's buffers, kept so that a frame does not fault in fresh memory.
    scratch: Mutex<Scratch>,
}

/// A frame's working buffers.
#[derive(Debug, Default)]
struct Scratch {
    samples: Vec<Sample>,
    rgb: Vec<f32>,
    spare: Vec<f32>,
}

impl CameraView {
    /// The camera at `mount` with `intrinsics`, in `world`. Every pixel's ray is computed here,
    /// once.
    pub fn new(
        world: &WorldFile,
        intrinsics: CameraIntrinsics,
        mount: CameraMount,
        config: CameraViewConfig,
    ) -> Result<Self, CameraViewError> {
        config.validate()?;
        intrinsics.validate().map_err(|e| e.within("intrinsics"))?;
        mount.validate().map_err(|e| e.within("mount"))?;
        let (shapes, solids) = scene(world)?;
        let bounds = shapes
            .iter()
            .map(|s| s.bounding_sphere(config.wall_height_m))
            .collect();
        let (width, height) = (intrinsics.width as usize, intrinsics.height as usize);
        let mut rays = Vec::with_capacity((width + 2) * (height + 2));
        for v in -1..=height as i64 {
            for u in -1..=width as i64 {
                let ray = intrinsics.ray(&Pixel::new(u as f64, v as f64));
                rays.push([ray.x as f32, ray.y as f32, ray.z as f32]);
            }
        }
        let r_max2 = [0.0, intrinsics.width as f64]
            .into_iter()
            .flat_map(|x| [0.0, intrinsics.height as f64].map(|y| (x, y)))
            .map(|(x, y)| (x - intrinsics.cx).powi(2) + (y - intrinsics.cy).powi(2))
            .fold(f64::MIN_POSITIVE, f64::max);
        let mut vignette = Vec::with_capacity(width * height);
        for v in 0..height {
            for u in 0..width {
                let r2 = (u as f64 - intrinsics.cx).powi(2) + (v as f64 - intrinsics.cy).powi(2);
                vignette.push((1.0 - config.vignetting * r2 / r_max2) as f32);
            }
        }
        let pool = if config.threads > 1 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(config.threads as usize)
                .build()
                .map_err(|e| CameraViewError::Threads(e.to_string()))?;
            Some(pool)
        } else {
            None
        };
        let mut view = CameraView {
            config,
            intrinsics,
            mount,
            shapes,
            solids,
            bounds,
            width,
            height,
            rays,
            tiles_x: width.div_ceil(TILE_PX),
            tiles: Vec::new(),
            vignette,
            light: Vector3::from(LIGHT_FROM).normalize(),
            floor: FloorTexture::new(),
            pool,
            scratch: Mutex::default(),
        };
        view.tiles = view.tile_cones();
        Ok(view)
    }

    /// Its settings.
    pub fn config(&self) -> &CameraViewConfig {
        &self.config
    }

    /// The lens it renders through.
    pub fn intrinsics(&self) -> &CameraIntrinsics {
        &self.intrinsics
    }

    /// Where it sits on the robot.
    pub fn mount(&self) -> &CameraMount {
        &self.mount
    }

    /// The camera frame in the map frame when the robot is at `robot_pose`.
    pub fn camera_to_map(&self, robot_pose: Pose2) -> Isometry3<f64> {
        let robot = Isometry3::from_parts(
            Translation3::new(robot_pose.x, robot_pose.y, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), robot_pose.theta),
        );
        robot * self.mount.camera_to_robot()
    }

    /// What the camera sees with the robot standing at `robot_pose`.
    pub fn render(&self, robot_pose: Pose2, rng: &mut impl Rng) -> RgbImage {
        self.render_turning(robot_pose, 0.0, rng)
    }

    /// What the camera sees with the robot at `robot_pose` turning at `turn_rate_radps`: the
    /// turn smears the image sideways over the exposure time.
    pub fn render_turning(
        &self,
        robot_pose: Pose2,
        turn_rate_radps: f64,
        rng: &mut impl Rng,
    ) -> RgbImage {
        // The buffers of the last frame, whatever a panic in it left: each pass overwrites
        // all of its output.
        let mut scratch = self.scratch.lock().unwrap_or_else(PoisonError::into_inner);
        let Scratch {
            samples,
            rgb,
            spare,
        } = &mut *scratch;
        samples.resize(self.width * self.height, Sample::default());
        rgb.resize(3 * self.width * self.height, 0.0);
        spare.resize(3 * self.width * self.height, 0.0);
        let frame = self.frame(robot_pose);
        self.first_samples(&frame, samples);
        let jitter = self.config.exposure_jitter * rng.sample::<f64, _>(StandardNormal);
        let gain = self.config.exposure * (1.0 + jitter).max(0.0);
        self.refined(&frame, samples, (255.0 * gain) as f32, rgb);
        let lens = gaussian_kernel(self.config.blur_sigma_px);
        let smear_px = (turn_rate_radps * self.config.exposure_time_s).abs() * self.intrinsics.fx;
        let across = convolve(&lens, &box_kernel(smear_px.min(self.width as f64)));
        self.blur_rows(rgb, &across, spare);
        self.blur_columns(spare, &lens, rgb);
        let sigma = self.config.noise_sigma_levels as f32;
        let seed = rng.next_u64();
        let mut image = RgbImage::new(self.intrinsics.width, self.intrinsics.height);
        self.rows(&mut image, 3, |v, row| {
            // One stream a row: the same noise whether rows run on one thread or several.
            let mut noise = SmallRng::seed_from_u64(seed ^ (v as u64).wrapping_mul(ROW_SEED_STEP));
            let line = &rgb[v * row.len()..(v + 1) * row.len()];
            for (pair, values) in row.chunks_mut(2).zip(line.chunks(2)) {
                let bits = noise.next_u64();
                for (k, (out, value)) in pair.iter_mut().zip(values).enumerate() {
                    let noisy = value + sigma * unit_noise(bits >> (32 * k));
                    // Rounded (half up) by truncation: `round` is a library call here.
                    *out = (noisy + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        });
        image
    }

    /// The camera's pose and each tile's visible solids.
    fn frame(&self, robot_pose: Pose2) -> Frame {
        let camera_to_map = self.camera_to_map(robot_pose);
        let map_to_camera = camera_to_map.inverse();
        let spheres: Vec<(Point3<f64>, f64)> = self
            .bounds
            .iter()
            .map(|(centre, radius)| (map_to_camera * centre, *radius))
            .collect();
        let mut offsets = Vec::with_capacity(self.tiles.len() + 1);
        let mut visible = Vec::new();
        offsets.push(0);
        for tile in &self.tiles {
            for (i, (centre, radius)) in spheres.iter().enumerate() {
                // Seen when the angle to the centre is within the tile's half angle plus the
                // sphere's: the cosines compared, as cos(a + b) expanded.
                let distance = centre.coords.norm();
                let seen = distance <= *radius || {
                    let (sin_b, cos) =
                        (radius / distance, tile.axis.dot(&centre.coords) / distance);
                    let cos_b = (1.0 - sin_b * sin_b).sqrt();
                    let cos_sum = tile.cos_half * cos_b - tile.sin_half * sin_b;
                    // Past a half turn every direction is within reach.
                    tile.cos_half * sin_b + tile.sin_half * cos_b < 0.0 || cos >= cos_sum
                };
                if seen {
                    visible.push(i as u32);
                }
            }
            offsets.push(visible.len());
        }
        Frame {
            origin: Point3::from(camera_to_map.translation.vector),
            rotation: camera_to_map.rotation.to_rotation_matrix(),
            offsets,
            visible,
        }
    }

    /// One ray through every pixel's centre, into `samples`.
    fn first_samples(&self, frame: &Frame, samples: &mut [Sample]) {
        let stride = self.width + 2;
        self.rows(samples, 1, |v, row| {
            for (u, sample) in row.iter_mut().enumerate() {
                let ray = frame.rotation * self.ray((v + 1) * stride + u + 1);
                *sample = self.trace(&frame.origin, &ray, self.visible(frame, u, v));
            }
        });
    }

    /// The exposed image into `exposed`, RGB interleaved: `gain` times the radiance,
    /// vignetted; pixels on an edge (their neighbours hit another solid, face or tag cell)
    /// average four rays.
    fn refined(&self, frame: &Frame, samples: &[Sample], gain: f32, exposed: &mut [f32]) {
        let (w, h) = (self.width, self.height);
        self.rows(exposed, 3, |v, row| {
            for (u, out) in row.chunks_mut(3).enumerate() {
                let i = v * w + u;
                let key = samples[i].key;
                let edge = (u > 0 && samples[i - 1].key != key)
                    || (u + 1 < w && samples[i + 1].key != key)
                    || (v > 0 && samples[i - w].key != key)
                    || (v + 1 < h && samples[i + w].key != key);
                let rgb = if edge {
                    let visible = self.visible(frame, u, v);
                    let mut sum = [0.0f32; 3];
                    for (du, dv) in SUBPIXELS {
                        let ray = frame.rotation * self.ray_at(u as f64 + du, v as f64 + dv);
                        let s = self.trace(&frame.origin, &ray, visible);
                        for (acc, c) in sum.iter_mut().zip(s.rgb) {
                            *acc += c / 4.0;
                        }
                    }
                    sum
                } else {
                    samples[i].rgb
                };
                let scale = gain * self.vignette[i];
                for (o, c) in out.iter_mut().zip(rgb) {
                    *o = c * scale;
                }
            }
        });
    }

    /// Runs `f(v, row)` over the image's rows of `channels` values a pixel, on the render
    /// threads if there are any.
    fn rows<T: Send>(&self, buffer: &mut [T], channels: usize, f: impl Fn(usize, &mut [T]) + Sync) {
        let row_len = (channels * self.width).max(1);
        match &self.pool {
            Some(pool) => pool.install(|| {
                buffer
                    .par_chunks_mut(row_len)
                    .enumerate()
                    .for_each(|(v, row)| f(v, row))
            }),
            None => buffer
                .chunks_mut(row_len)
                .enumerate()
                .for_each(|(v, row)| f(v, row)),
        }
    }

    /// The solids the tile of pixel `(u, v)` can see.
    fn visible<'a>(&self, frame: &'a Frame, u: usize, v: usize) -> &'a [u32] {
        let tile = (v / TILE_PX) * self.tiles_x + u / TILE_PX;
        &frame.visible[frame.offsets[tile]..frame.offsets[tile + 1]]
    }

    /// The ray through `(x, y)`, interpolated between the pixel centres' rays (the lens's
    /// distortion changes far too slowly to notice within a pixel).
    fn ray_at(&self, x: f64, y: f64) -> Vector3<f64> {
        let (gx, gy) = (x + 1.0, y + 1.0);
        let i = (gx.floor().max(0.0) as usize).min(self.width);
        let j = (gy.floor().max(0.0) as usize).min(self.height);
        let (fx, fy) = (gx - i as f64, gy - j as f64);
        let stride = self.width + 2;
        let at = |i: usize, j: usize| self.ray(j * stride + i);
        let top = at(i, j) * (1.0 - fx) + at(i + 1, j) * fx;
        let bottom = at(i, j + 1) * (1.0 - fx) + at(i + 1, j + 1) * fx;
        (top * (1.0 - fy) + bottom * fy).normalize()
    }

    /// Each tile's bounding cone of rays, its ring of neighbouring pixels included so that it
    /// holds the sub-pixel rays too.
    fn tile_cones(&self) -> Vec<TileCone> {
        let stride = self.width + 2;
        let tiles_y = self.height.div_ceil(TILE_PX);
        let mut tiles = Vec::with_capacity(self.tiles_x * tiles_y);
        for ty in 0..tiles_y {
            for tx in 0..self.tiles_x {
                // Padded indices: pixel u is column u + 1.
                let us = tx * TILE_PX..=((tx + 1) * TILE_PX).min(self.width) + 1;
                let vs = ty * TILE_PX..=((ty + 1) * TILE_PX).min(self.height) + 1;
                let rays = || {
                    vs.clone()
                        .flat_map(|j| us.clone().map(move |i| self.ray(j * stride + i)))
                };
                let axis = rays().sum::<Vector3<f64>>().normalize();
                // A microradian more, for the rays' rounding to single precision.
                let half_angle_rad = rays()
                    .map(|r| axis.dot(&r).clamp(-1.0, 1.0).acos())
                    .fold(0.0, f64::max)
                    + 1e-6;
                tiles.push(TileCone {
                    axis,
                    cos_half: half_angle_rad.cos(),
                    sin_half: half_angle_rad.sin(),
                });
            }
        }
        tiles
    }

    /// The ray of padded pixel `i`, camera frame.
    fn ray(&self, i: usize) -> Vector3<f64> {
        Vector3::from(self.rays[i].map(f64::from))
    }

    /// The radiance along one ray (map frame), and a key for what it hit.
    fn trace(&self, origin: &Point3<f64>, ray: &Vector3<f64>, visible: &[u32]) -> Sample {
        let mut nearest = f64::INFINITY;
        let mut hit = Hit::Nothing;
        if ray.z < 0.0 && origin.z > 0.0 {
            nearest = -origin.z / ray.z;
            hit = Hit::Floor;
        }
        for &i in visible {
            let i = i as usize;
            if let Some(t) = self.shapes[i].hit(origin, ray, nearest, self.config.wall_height_m) {
                nearest = t;
                hit = Hit::Shape(i);
            }
        }
        let point = origin + ray * nearest;
        let (albedo, normal, key) = match hit {
            Hit::Nothing => {
                return Sample {
                    rgb: BACKGROUND.map(|c| c as f32),
                    key: 0,
                }
            }
            Hit::Floor => {
                let texture = 1.0 + self.floor.at(point.x, point.y);
                (FLOOR.map(|c| c * texture), Vector3::z(), 1 << SOLID_SHIFT)
            }
            Hit::Shape(i) => {
                let (albedo, normal, sub) = self.shapes[i].surface(&point, ray);
                (albedo, normal, ((self.solids[i] + 2) << SOLID_SHIFT) | sub)
            }
        };
        let shade = AMBIENT * (0.8 + 0.2 * normal.z) + DIRECT * normal.dot(&self.light).max(0.0);
        Sample {
            rgb: albedo.map(|c| (c * shade) as f32),
            key,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::fixtures::{crossing, pi_camera, view};
    use super::*;
    use crate::perception::tags::{TagDetection, TagDetector, TagDetectorConfig};
    use crate::sim::world::CrateSpec;
    use rand::rngs::StdRng;
    use std::f64::consts::PI;

    /// A wide lens with strong barrel distortion: 8 px at the top of the image.
    fn barrel_camera() -> CameraIntrinsics {
        CameraIntrinsics {
            distortion: Some([-0.28, 0.09, 0.0005, 0.001, 0.0]),
            ..pi_camera()
        }
    }

    /// A 5 × 4 m room with the robot at its origin, and `items` (world file lines).
    fn room(items: &str) -> WorldFile {
        let walls = "start 0 0 0\nwall -1 -2 4 -2\nwall 4 -2 4 2\nwall 4 2 -1 2\nwall -1 2 -1 -2\n";
        WorldFile::parse(&format!("{walls}{items}")).expect("a valid world")
    }

    /// A crate with tags 7 (front) and 8 (left) whose front face is `distance_m` ahead of the
    /// default camera of a robot at the origin, the face turned `turn_rad` from facing it.
    fn crate_ahead(distance_m: f64, turn_rad: f64) -> WorldFile {
        let x = CameraMount::default().position_m[0] + distance_m + 0.075;
        room(&format!("crate {x} 0 {} 0.15 0.1 7 8 red\n", PI + turn_rad))
    }

    fn tags(image: &RgbImage) -> Vec<TagDetection> {
        let mut detector = TagDetector::new(TagDetectorConfig::default()).expect("detector");
        let grey = image::imageops::grayscale(image);
        detector.detect(&grey).expect("detect")
    }

    /// Where the corners of the black square of the crate's tag on `face` (0 front, 1 left)
    /// image, through the lens model.
    fn projected_corners(view: &CameraView, spec: &CrateSpec, face: usize) -> Vec<Pixel<f64>> {
        let crate_to_map = Isometry3::from_parts(
            Translation3::new(spec.centre.x, spec.centre.y, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), spec.heading_rad),
        );
        let map_to_camera = view.camera_to_map(Pose2::default()).inverse();
        let (h, t) = (spec.size_m / 2.0, spec.tag_size_m / 2.0);
        [(-t, -t), (t, -t), (t, t), (-t, t)]
            .into_iter()
            .filter_map(|(a, z)| {
                let on_face = match face {
                    0 => Point3::new(h, a, h + z),
                    _ => Point3::new(-a, h, h + z),
                };
                view.intrinsics()
                    .project(&(map_to_camera * (crate_to_map * on_face)))
            })
            .collect()
    }

    #[test]
    fn the_image_has_the_intrinsics_size() {
        let world = room("");
        let small = CameraIntrinsics {
            width: 160,
            height: 120,
            fx: 126.0,
            fy: 126.0,
            cx: 80.0,
            cy: 60.0,
            distortion: None,
        };
        let mut rng = StdRng::seed_from_u64(1);
        for intrinsics in [pi_camera(), small] {
            let image = view(&world, intrinsics).render(Pose2::default(), &mut rng);
            assert_eq!(image.dimensions(), (intrinsics.width, intrinsics.height));
        }
    }

    #[test]
    fn a_crate_head_on_is_read_back_with_its_front_tag_near_and_far() {
        let mut rng = StdRng::seed_from_u64(2);
        for distance_m in [0.5, 1.2] {
            let world = crate_ahead(distance_m, 0.0);
            let image = view(&world, pi_camera()).render(Pose2::default(), &mut rng);
            let ids: Vec<u32> = tags(&image).iter().map(|d| d.id).collect();
            assert_eq!(ids, [7], "at {distance_m} m");
        }
    }

    #[test]
    fn a_crate_turned_45_degrees_shows_both_tags() {
        // Turned clockwise, its front face looks to the robot's left and its left face right.
        let world = crate_ahead(0.6, -PI / 4.0);
        let mut rng = StdRng::seed_from_u64(3);
        let image = view(&world, pi_camera()).render(Pose2::default(), &mut rng);
        let mut ids: Vec<u32> = tags(&image).iter().map(|d| d.id).collect();
        ids.sort_unstable();
        assert_eq!(ids, [7, 8]);
    }

    #[test]
    fn detected_tag_corners_are_the_projections_of_the_tags_corners() {
        let mut rng = StdRng::seed_from_u64(4);
        let mut worst: f64 = 0.0;
        for (intrinsics, distance_m, turn_rad) in [
            (pi_camera(), 0.5, 0.0),
            (barrel_camera(), 0.5, 0.0),
            (barrel_camera(), 0.8, 0.3),
            (barrel_camera(), 0.6, -PI / 4.0),
            (pi_camera(), 1.2, -0.2),
        ] {
            let world = crate_ahead(distance_m, turn_rad);
            let view = view(&world, intrinsics);
            let found = tags(&view.render(Pose2::default(), &mut rng));
            assert!(!found.is_empty(), "{distance_m} m, {turn_rad} rad");
            for detection in &found {
                let face = if detection.id == 7 { 0 } else { 1 };
                let truth = projected_corners(&view, &world.crates[0], face);
                assert_eq!(truth.len(), 4);
                for [x, y] in detection.corners_centred_px() {
                    let error = truth
                        .iter()
                        .map(|p| (p.x - x).hypot(p.y - y))
                        .fold(f64::MAX, f64::min);
                    worst = worst.max(error);
                }
            }
        }
        assert!(worst < 0.75, "a corner is {worst} px off");
    }

    #[test]
    fn the_same_seed_renders_the_same_image_and_another_seed_other_noise() {
        let world = crate_ahead(0.7, 0.2);
        let view = view(&world, pi_camera());
        let render = |seed| view.render(Pose2::default(), &mut StdRng::seed_from_u64(seed));
        let (a, b, c) = (render(5), render(5), render(6));
        assert_eq!(a, b);
        let differing = a
            .as_raw()
            .iter()
            .zip(c.as_raw())
            .filter(|(p, q)| p != q)
            .count();
        assert!(differing > a.as_raw().len() / 2, "{differing}");
        // Noise, not another scene: the mean difference is small.
        let mean = a
            .as_raw()
            .iter()
            .zip(c.as_raw())
            .map(|(&p, &q)| f64::from(p) - f64::from(q))
            .sum::<f64>()
            / a.as_raw().len() as f64;
        assert!(mean.abs() < 3.0, "{mean}");
    }

    #[test]
    fn render_threads_give_the_same_image_as_one() {
        let world = crate_ahead(0.6, 0.3);
        let config = CameraViewConfig {
            threads: 2,
            ..CameraViewConfig::default()
        };
        let two = CameraView::new(&world, pi_camera(), CameraMount::default(), config)
            .expect("a valid camera");
        let one = view(&world, pi_camera());
        let pose = Pose2::new(0.05, 0.02, 0.1);
        let render = |v: &CameraView| v.render(pose, &mut StdRng::seed_from_u64(9));
        assert_eq!(render(&one), render(&two));
    }

    #[test]
    fn a_wall_meets_the_floor_where_its_foot_projects() {
        // The room's wall at x = 4 is 1 m ahead of the camera.
        let pose = Pose2::new(4.0 - 1.0 - CameraMount::default().position_m[0], 0.0, 0.0);
        let world = room("");
        let config = CameraViewConfig {
            noise_sigma_levels: 1.0,
            ..CameraViewConfig::default()
        };
        for intrinsics in [pi_camera(), barrel_camera()] {
            let view = CameraView::new(&world, intrinsics, CameraMount::default(), config)
                .expect("a valid camera");
            let image = view.render(pose, &mut StdRng::seed_from_u64(7));
            let map_to_camera = view.camera_to_map(pose).inverse();
            for y in [-0.3, 0.0, 0.25] {
                let foot = intrinsics
                    .project(&(map_to_camera * Point3::new(4.0, y, 0.0)))
                    .expect("in front");
                let u = foot.x.round() as u32;
                let v0 = foot.y.round() as u32;
                let v = crossing(&image, u, v0 - 12..v0 + 12);
                assert!(
                    (v - foot.y).abs() < 0.5,
                    "at y = {y}: {v} against {}",
                    foot.y
                );
            }
        }
    }

    #[test]
    fn turning_smears_the_image_sideways() {
        let world = crate_ahead(0.6, 0.0);
        let view = view(&world, pi_camera());
        let sharpness = |image: &RgbImage| {
            // The steepest step along the row through the tag's middle.
            let v = 90;
            (1..image.width())
                .map(|u| {
                    let (a, b) = (image.get_pixel(u - 1, v).0[1], image.get_pixel(u, v).0[1]);
                    (i32::from(a) - i32::from(b)).abs()
                })
                .max()
                .unwrap_or(0)
        };
        let mut rng = StdRng::seed_from_u64(10);
        let still = sharpness(&view.render(Pose2::default(), &mut rng));
        let turning = sharpness(&view.render_turning(Pose2::default(), 2.0, &mut rng));
        assert!(turning * 3 < still, "{turning} against {still}");
    }

    #[test]
    fn settings_outside_their_range_are_refused_naming_the_field() {
        let world = room("");
        let bad = CameraViewConfig {
            blur_sigma_px: -1.0,
            ..CameraViewConfig::default()
        };
        let e = CameraView::new(&world, pi_camera(), CameraMount::default(), bad)
            .expect_err("negative blur");
        assert!(e.to_string().contains("blur_sigma_px"), "{e}");
        let lens = CameraIntrinsics {
            fx: 0.0,
            ..pi_camera()
        };
        let e = CameraView::new(
            &world,
            lens,
            CameraMount::default(),
            CameraViewConfig::default(),
        )
        .expect_err("fx = 0");
        assert!(e.to_string().contains("intrinsics.fx"), "{e}");
    }

    /// On-CPU time of this thread, ns, where Linux tells it (wall time is inflated on a
    /// machine shared with other work).
    fn thread_cpu_ns() -> Option<u64> {
        let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
        stat.split_whitespace().next()?.parse().ok()
    }

    /// `cargo test -p robot-core --release --lib render_speed -- --ignored --nocapture`
    #[test]
    #[ignore = "a benchmark: run in release"]
    fn render_speed() {
        let world = WorldFile::parse(include_str!("../../../../static/worlds/warehouse.world"))
            .expect("the warehouse");
        let detector =
            crate::perception::cones::ConeDetector::new(Default::default()).expect("detector");
        for threads in [1, 2] {
            let config = CameraViewConfig {
                threads,
                ..CameraViewConfig::default()
            };
            let started = std::time::Instant::now();
            let view = CameraView::new(&world, pi_camera(), CameraMount::default(), config)
                .expect("a valid camera");
            let setup = started.elapsed();
            let mut rng = StdRng::seed_from_u64(1);
            let (mut wall, mut cpu, mut detect) = (Vec::new(), Vec::new(), Vec::new());
            for k in 0..40 {
                // A turn on the spot at the start, then across the arena.
                let pose = Pose2::new(0.4 + 0.05 * f64::from(k), 1.25, 0.3 * f64::from(k));
                let (t0, c0) = (std::time::Instant::now(), thread_cpu_ns());
                let image = view.render(pose, &mut rng);
                let (t1, c1) = (t0.elapsed(), thread_cpu_ns());
                wall.push(t1.as_secs_f64() * 1e3);
                cpu.extend(c0.zip(c1).map(|(a, b)| (b - a) as f64 * 1e-6));
                let t2 = std::time::Instant::now();
                std::hint::black_box(detector.detect(&image));
                detect.push(t2.elapsed().as_secs_f64() * 1e3);
            }
            let median = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
            };
            eprintln!(
                "{threads} thread(s): set-up {:.0} ms; render median {:.1} ms wall, {:.1} ms on \
                 this thread's CPU, max {:.1} ms wall; cone detection median {:.1} ms",
                setup.as_secs_f64() * 1e3,
                median(&mut wall),
                median(&mut cpu),
                wall.iter().copied().fold(0.0, f64::max),
                median(&mut detect),
            );
        }
    }
}
