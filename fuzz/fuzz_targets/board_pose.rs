//! The bridge's check of a tracker's `BoardPose`: no panic; an accepted frame is finite.
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_bridge::status::BoardPoseCheck;

fuzz_target!(|data: &[u8]| {
    let mut check = BoardPoseCheck::default();
    if let Ok(frame) = check.check(data) {
        let [x, y] = frame.board_coordinates(&[0.5, 0.0, 0.3].into()).0;
        assert!(x.is_finite() && y.is_finite());
    }
});
