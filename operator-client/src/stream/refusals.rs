//! The service's refusal notices (`RejectedInput` on the rejected key): [`refusal_for`] picks
//! out those addressed to one sender, [`watch_refusals`] hands them on as they come — e.g.
//! `joystick/not_in_control`, `held by op-1` when another operator holds the lease.
//!
//! Contract: a notice that does not decode, or concerns another sender, is ignored.

use proto::keys::{RobotKeys, Stream};
use proto::v1::RejectedInput;
use proto::Message;

use super::{zerr, ClientError};

/// A refusal of one of our messages, as the service explained it.
#[derive(Clone, Debug, PartialEq)]
pub struct Refusal {
    /// Key the refused message arrived on.
    pub key: String,
    /// `<stream>/<why>`, e.g. `joystick/not_in_control`.
    pub reason: String,
    /// e.g. `held by op-1`, or "".
    pub detail: String,
    /// Service clock at receipt (s).
    pub received_s: f64,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "refused by the service: {}", self.reason)?;
        if !self.detail.is_empty() {
            write!(f, " ({})", self.detail)?;
        }
        Ok(())
    }
}

/// The refusal notice in `payload` if it decodes and concerns `sender`.
pub fn refusal_for(payload: &[u8], sender: &str) -> Option<Refusal> {
    let n = RejectedInput::decode(payload).ok()?;
    (n.origin_sender == sender).then_some(Refusal {
        key: n.key,
        reason: n.reason,
        detail: n.detail,
        received_s: n.received_s,
    })
}

/// The subscription of [`watch_refusals`]; dropping it unsubscribes.
pub struct RefusalWatch {
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

/// Calls `on_refusal` (from zenoh's callback: keep it short) for every refusal notice the
/// service publishes about `operator_id`'s messages.
pub async fn watch_refusals(
    session: &zenoh::Session,
    keys: &RobotKeys,
    operator_id: &str,
    on_refusal: impl Fn(Refusal) + Send + Sync + 'static,
) -> Result<RefusalWatch, ClientError> {
    let key = keys.stream(Stream::Rejected);
    let id = operator_id.to_owned();
    let subscriber = session
        .declare_subscriber(&key)
        .callback(move |sample| {
            if let Some(r) = refusal_for(&sample.payload().to_bytes(), &id) {
                on_refusal(r);
            }
        })
        .await
        .map_err(zerr("subscriber", &key))?;
    Ok(RefusalWatch {
        _subscriber: subscriber,
    })
}
