//! Tag poses from any four corners (`solve_tag_pose`; the corners are 8 little-endian f64,
//! NaN and infinity included, then a tag size and a distortion from the next bytes): a pose
//! found is a rotation with the tag in front of the camera and a finite reprojection error.
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_core::camera::CameraIntrinsics;
use robot_core::perception::tag_pose::solve_tag_pose;

fuzz_target!(|data: &[u8]| {
    let mut numbers = data
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")));
    let mut corners = [[0.0; 2]; 4];
    for corner in &mut corners {
        for v in corner.iter_mut() {
            let Some(n) = numbers.next() else {
                return;
            };
            *v = n;
        }
    }
    let size_m = numbers.next().unwrap_or(0.08);
    let k1 = numbers.next();
    // The simulated Pi camera, with the fuzzer's k1 or no distortion at all.
    let pi_camera = CameraIntrinsics::default();
    let camera = CameraIntrinsics {
        distortion: k1.map(|k1| [k1, -0.42, 0.001, -0.002, 0.25]),
        ..pi_camera
    };
    let Ok(pose) = solve_tag_pose(&corners, &camera, size_m) else {
        return;
    };
    let r = pose.rotation.matrix();
    assert!((r.transpose() * r).is_identity(1e-6), "{pose:?}");
    assert!(pose.translation_m.iter().all(|t| t.is_finite()), "{pose:?}");
    assert!(pose.translation_m.z > 0.0, "{pose:?}");
    assert!(
        pose.reprojection_px.is_finite() && pose.reprojection_px >= 0.0,
        "{pose:?}"
    );
});
