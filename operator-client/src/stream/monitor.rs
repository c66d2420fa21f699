//! The subscriptions that feed the live view: the service's status and plans, the bridge's
//! joint states and the tracker's obstacles and board pose, each applied to a shared
//! [`ViewModel`] from zenoh's callbacks (short: decode, lock, update).
//!
//! Contract: a message that does not decode is counted in [`ViewModel::ignored`], never applied.

use std::sync::{Arc, Mutex};

use proto::keys::{RobotKeys, Stream};
use proto::net::now_s;
use proto::v1::{BoardPose, ControllerStatus, JointPlan, JointState, ObstacleUpdate};
use proto::Message;

use super::{zerr, ClientError};
use crate::view::ViewModel;

/// The subscriptions that keep a [`ViewModel`] up to date; dropping it unsubscribes.
pub struct Monitor {
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

/// Subscribes to the service's status and plans, the bridge's joint states and the tracker's
/// obstacles and board pose, updating `view` from zenoh's callbacks (short: decode, lock,
/// update).
pub async fn monitor(
    session: &zenoh::Session,
    keys: &RobotKeys,
    view: Arc<Mutex<ViewModel>>,
) -> Result<Monitor, ClientError> {
    type Apply = fn(&mut ViewModel, &[u8], f64) -> bool;
    fn decoded<M: Message + Default>(bytes: &[u8], f: impl FnOnce(&M)) -> bool {
        M::decode(bytes).map(|m| f(&m)).is_ok()
    }
    let streams: [(Stream, Apply); 5] = [
        (Stream::Status, |vm, b, rx| {
            decoded::<ControllerStatus>(b, |m| vm.on_status(m, rx))
        }),
        (Stream::JointPlan, |vm, b, _| {
            decoded::<JointPlan>(b, |m| vm.on_plan(m))
        }),
        (Stream::JointState, |vm, b, _| {
            decoded::<JointState>(b, |m| vm.on_joint_state(m))
        }),
        (Stream::Obstacles, |vm, b, _| {
            decoded::<ObstacleUpdate>(b, |m| vm.on_obstacles(m))
        }),
        (Stream::BoardPose, |vm, b, _| {
            decoded::<BoardPose>(b, |m| vm.on_board_pose(m))
        }),
    ];
    let mut subscribers = Vec::new();
    for (stream, apply) in streams {
        let key = keys.stream(stream);
        let view = view.clone();
        let sub = session
            .declare_subscriber(&key)
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                if let Ok(mut vm) = view.lock() {
                    if !apply(&mut vm, &bytes, now_s()) {
                        vm.ignored += 1;
                    }
                }
            })
            .await
            .map_err(zerr("subscriber", &key))?;
        subscribers.push(sub);
    }
    Ok(Monitor {
        _subscribers: subscribers,
    })
}
