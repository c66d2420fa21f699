//! Messages as the nodes send them.

use proto::v1::{Header, JointPoint, JoystickSample, Vec2};
use proto::Message;

/// A header of `sender`'s stream.
pub fn header(sender: &str, seq: u64, stamp_s: f64) -> Option<Header> {
    Some(Header {
        stamp_s,
        seq,
        sender: sender.into(),
    })
}

/// A joystick sample with the deadman held, commanding board velocity `h` (m/s).
pub fn joystick(sender: &str, seq: u64, stamp_s: f64, h: [f64; 2]) -> JoystickSample {
    JoystickSample {
        header: header(sender, seq, stamp_s),
        velocity: Some(Vec2 { x: h[0], y: h[1] }),
        deadman: true,
        ..Default::default()
    }
}

/// [`joystick`], encoded.
pub fn joystick_bytes(sender: &str, seq: u64, stamp_s: f64, h: [f64; 2]) -> Vec<u8> {
    joystick(sender, seq, stamp_s, h).encode_to_vec()
}

/// `n` plan points from `t0`, `dt` apart, with joints and rates `q(t)`.
pub fn points(
    t0: f64,
    n: usize,
    dt: f64,
    q: impl Fn(f64) -> ([f64; 7], [f64; 7]),
) -> Vec<JointPoint> {
    (0..n)
        .map(|j| {
            let t = t0 + j as f64 * dt;
            let (q, qd) = q(t);
            JointPoint {
                t_s: t,
                q: q.to_vec(),
                qd: qd.to_vec(),
                board: None,
            }
        })
        .collect()
}
