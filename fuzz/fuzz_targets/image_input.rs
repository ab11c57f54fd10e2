//! Camera frames from outside (`load_image`: PNG or JPEG, size checked before decoding), then
//! on a small frame the tag detector and each detection's pose: a frame that decodes has a side
//! within the limit and the grey image its size; a pose is a rotation in front of the camera.
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_core::camera::{CameraIntrinsics, MAX_SIDE_PX};
use robot_core::perception::image_input::{load_image, to_grey};
use robot_core::perception::tag_pose::solve_tag_pose;
use robot_core::perception::tags::{TagDetector, TagDetectorConfig};
use std::cell::RefCell;

/// Frames up to this many pixels are searched for tags (detection costs about 40 ns a pixel).
const DETECT_MAX_PIXELS: u32 = 256 * 256;

thread_local! {
    // Made once and never dropped: the apriltag crate hands the tag family to C, which does
    // not free it with the detector, and a thread-local detector made LeakSanitizer report
    // that family as a leak.
    static DETECTOR: &'static RefCell<TagDetector> = Box::leak(Box::new(RefCell::new(
        TagDetector::new(TagDetectorConfig::default()).expect("the default detector"),
    )));
}

fuzz_target!(|data: &[u8]| {
    let Ok(image) = load_image(data) else {
        return;
    };
    let (width, height) = (image.width(), image.height());
    assert!((1..=MAX_SIDE_PX).contains(&width) && (1..=MAX_SIDE_PX).contains(&height));
    if width * height > DETECT_MAX_PIXELS {
        return;
    }
    let grey = to_grey(&image);
    assert_eq!(grey.dimensions(), (width, height));
    let found = DETECTOR
        .with(|d| d.borrow_mut().detect(&grey))
        .expect("a frame in range");
    let camera = CameraIntrinsics {
        width,
        height,
        fx: 500.0,
        fy: 500.0,
        cx: f64::from(width) / 2.0,
        cy: f64::from(height) / 2.0,
        distortion: Some([0.1, -0.2, 0.001, 0.001, 0.05]),
    };
    for tag in found {
        let Ok(pose) = solve_tag_pose(&tag.corners_px, &camera, 0.08) else {
            continue;
        };
        let r = pose.rotation.matrix();
        assert!((r.transpose() * r).is_identity(1e-6), "{pose:?}");
        assert!(
            pose.translation_m.z > 0.0 && pose.reprojection_px.is_finite(),
            "{pose:?}"
        );
    }
});
