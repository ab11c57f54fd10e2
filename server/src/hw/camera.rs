//! The real robot's camera through V4L2 (`linuxvideo`, no C library): a USB camera directly,
//! the Pi camera module through libcamera's V4L2 layer (`libcamerify botlab serve ...`).
//! Frames are asked for at the camera file's resolution in MJPEG, YUYV or RGB, decoded to
//! RGB and stamped with the robot's clock on arrival.

use crate::runtime::camera::{Camera, CameraError, CameraFrame, RobotClock};
use image::RgbImage;
use linuxvideo::format::{PixFormat, PixelFormat};
use linuxvideo::stream::ReadStream;
use linuxvideo::{BufType, Device};
use robot_core::camera::CameraIntrinsics;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Pixel formats botlab decodes, best first: MJPEG keeps USB bandwidth low; YUYV and RGB are
/// what libcamera's V4L2 layer offers for the Pi camera.
const FORMATS: [PixelFormat; 3] = [PixelFormat::MJPG, PixelFormat::YUYV, PixelFormat::RGB3];

/// How often a camera with no frame ready is looked at again.
const POLL: Duration = Duration::from_millis(2);

/// A V4L2 capture device streaming at the camera file's resolution.
pub struct V4l2Camera {
    path: PathBuf,
    stream: ReadStream,
    format: PixelFormat,
    intrinsics: CameraIntrinsics,
    clock: RobotClock,
}

impl V4l2Camera {
    /// Opens `path` and starts streaming at `intrinsics`' size; refuses a device that cannot
    /// deliver that size in a format botlab decodes (intrinsics hold for one resolution only).
    pub fn open(
        path: &Path,
        intrinsics: CameraIntrinsics,
        clock: RobotClock,
    ) -> Result<Self, CameraError> {
        let fail = |message: String| CameraError::Device {
            device: path.display().to_string(),
            message,
        };
        let device = Device::open(path).map_err(|e| fail(format!("cannot open: {e}")))?;
        let offered = device
            .formats(BufType::VIDEO_CAPTURE)
            .map(|f| f.map(|f| f.pixel_format()))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| fail(format!("not a capture device: {e}")))?;
        let format = FORMATS
            .into_iter()
            .find(|f| offered.contains(f))
            .ok_or_else(|| {
                fail(format!(
                    "offers {offered:?}; botlab reads MJPG, YUYV or RGB3"
                ))
            })?;
        let (width, height) = (intrinsics.width, intrinsics.height);
        let capture = device
            .video_capture(PixFormat::new(width, height, format))
            .map_err(|e| fail(format!("cannot set {width} × {height} {format:?}: {e}")))?;
        let got = capture.format();
        if (got.width(), got.height()) != (width, height) {
            return Err(fail(format!(
                "delivers {} × {} px, the camera file is for {width} × {height}; calibrate at \
                 the size the camera delivers",
                got.width(),
                got.height()
            )));
        }
        let stream = capture
            .into_stream()
            .map_err(|e| fail(format!("cannot start streaming: {e}")))?;
        tracing::info!("camera {}: {width} × {height} {format:?}", path.display());
        Ok(V4l2Camera {
            path: path.to_path_buf(),
            stream,
            format,
            intrinsics,
            clock,
        })
    }
}

impl Camera for V4l2Camera {
    fn intrinsics(&self) -> &CameraIntrinsics {
        &self.intrinsics
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Option<CameraFrame>, CameraError> {
        let fail = |message: String| CameraError::Device {
            device: self.path.display().to_string(),
            message,
        };
        let started = Instant::now();
        while self
            .stream
            .will_block()
            .map_err(|e| fail(format!("cannot read: {e}")))?
        {
            if started.elapsed() >= timeout {
                return Ok(None);
            }
            std::thread::sleep(POLL);
        }
        let time_us = self.clock.now_us();
        let (width, height, format) = (self.intrinsics.width, self.intrinsics.height, self.format);
        let decoded = self
            .stream
            .dequeue(|buf| {
                if buf.is_error() {
                    return Ok(None);
                }
                Ok(Some(decode(format, width, height, &buf)))
            })
            .map_err(|e| fail(format!("cannot read: {e}")))?;
        match decoded {
            // A corrupt buffer or frame is skipped: the next one may be fine.
            None | Some(Err(_)) => Ok(None),
            Some(Ok(image)) => Ok(Some(CameraFrame { time_us, image })),
        }
    }

    fn name(&self) -> String {
        self.path.display().to_string()
    }
}

/// Why a frame's bytes are not an image of the expected size.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FrameError {
    /// Fewer bytes than the format needs.
    #[error("frame has {got} bytes, {format} at {width} × {height} needs {needed}")]
    Short {
        /// The format.
        format: &'static str,
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
        /// Bytes needed.
        needed: usize,
        /// Bytes there.
        got: usize,
    },
    /// A JPEG that does not decode, or decodes to another size.
    #[error("MJPEG frame: {0}")]
    Jpeg(String),
}

/// One frame's bytes as RGB.
fn decode(
    format: PixelFormat,
    width: u32,
    height: u32,
    bytes: &[u8],
) -> Result<RgbImage, FrameError> {
    if format == PixelFormat::MJPG {
        let image = robot_core::perception::image_input::load_image(bytes)
            .map_err(|e| FrameError::Jpeg(e.to_string()))?
            .into_rgb8();
        if image.dimensions() != (width, height) {
            return Err(FrameError::Jpeg(format!(
                "{} × {} px, not {width} × {height}",
                image.width(),
                image.height()
            )));
        }
        return Ok(image);
    }
    if format == PixelFormat::YUYV {
        return yuyv_to_rgb(width, height, bytes);
    }
    rgb(width, height, bytes)
}

fn needed(
    format: &'static str,
    width: u32,
    height: u32,
    per_px: usize,
    got: usize,
) -> Result<usize, FrameError> {
    let needed = width as usize * height as usize * per_px;
    if got < needed {
        return Err(FrameError::Short {
            format,
            width,
            height,
            needed,
            got,
        });
    }
    Ok(needed)
}

/// Packed RGB, 3 bytes a pixel.
fn rgb(width: u32, height: u32, bytes: &[u8]) -> Result<RgbImage, FrameError> {
    let n = needed("RGB3", width, height, 3, bytes.len())?;
    RgbImage::from_raw(width, height, bytes[..n].to_vec()).ok_or(FrameError::Short {
        format: "RGB3",
        width,
        height,
        needed: n,
        got: bytes.len(),
    })
}

/// YUYV 4:2:2 (two pixels share a U and a V) to RGB with BT.601's limited-range coefficients,
/// what V4L2 cameras deliver unless they say otherwise.
fn yuyv_to_rgb(width: u32, height: u32, bytes: &[u8]) -> Result<RgbImage, FrameError> {
    needed("YUYV", width, height, 2, bytes.len())?;
    let clamp = |v: f32| v.round().clamp(0.0, 255.0) as u8;
    let convert = |y: u8, u: u8, v: u8| {
        let (c, d, e) = (
            1.164 * (f32::from(y) - 16.0),
            f32::from(u) - 128.0,
            f32::from(v) - 128.0,
        );
        [
            clamp(c + 1.596 * e),
            clamp(c - 0.392 * d - 0.813 * e),
            clamp(c + 2.017 * d),
        ]
    };
    let mut out = Vec::with_capacity(width as usize * height as usize * 3);
    let row_bytes = width as usize * 2;
    for row in bytes.chunks_exact(row_bytes).take(height as usize) {
        for quad in row.chunks_exact(4) {
            out.extend_from_slice(&convert(quad[0], quad[1], quad[3]));
            out.extend_from_slice(&convert(quad[2], quad[1], quad[3]));
        }
        if width % 2 == 1 {
            let last = &row[row_bytes - 2..];
            out.extend_from_slice(&convert(last[0], last[1], 128));
        }
    }
    RgbImage::from_raw(width, height, out).ok_or(FrameError::Short {
        format: "YUYV",
        width,
        height,
        needed: row_bytes * height as usize,
        got: bytes.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yuyv_grey_and_colours_convert_to_rgb() {
        // Two pixels of black then white (Y 16 and 235, no colour), then pure red.
        let bytes = [16, 128, 235, 128, 82, 90, 82, 240];
        let image = yuyv_to_rgb(2, 2, &bytes).expect("two rows");
        assert_eq!(image.get_pixel(0, 0).0, [0, 0, 0]);
        assert_eq!(image.get_pixel(1, 0).0, [255, 255, 255]);
        let [r, g, b] = image.get_pixel(0, 1).0;
        assert!(r > 240 && g < 10 && b < 10, "{r} {g} {b}");
    }

    #[test]
    fn a_short_frame_is_an_error_not_a_panic() {
        let err = yuyv_to_rgb(640, 480, &[0; 1000]).expect_err("short");
        assert!(
            matches!(
                err,
                FrameError::Short {
                    needed: 614_400,
                    ..
                }
            ),
            "{err}"
        );
        assert!(rgb(4, 4, &[0; 47]).is_err());
        assert!(decode(PixelFormat::MJPG, 4, 4, b"not a jpeg").is_err());
    }

    #[test]
    fn a_missing_device_is_a_clear_error() {
        let (_tx, rx) = tokio::sync::watch::channel(Default::default());
        let intrinsics = CameraIntrinsics {
            width: 640,
            height: 480,
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
            distortion: None,
        };
        let err = V4l2Camera::open(
            Path::new("/dev/video-none"),
            intrinsics,
            RobotClock::new(rx),
        )
        .err()
        .expect("no such device");
        let text = err.to_string();
        assert!(
            text.contains("/dev/video-none") && text.contains("cannot open"),
            "{text}"
        );
    }
}
