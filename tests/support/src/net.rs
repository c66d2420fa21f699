//! Zenoh sessions for tests: on loopback, explicit endpoints, multicast scouting off
//! (`proto::net::NetConfig`'s defaults), and decoding what arrives.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use proto::net::{free_tcp_endpoint, NetConfig};
use proto::Message;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

/// A session that opens with `net`.
pub async fn open(net: &NetConfig) -> zenoh::Session {
    zenoh::open(net.zenoh_config().expect("a valid test configuration"))
        .await
        .expect("the test session opens")
}

/// A peer session listening on `endpoint`.
pub async fn listening(endpoint: &str) -> zenoh::Session {
    open(&NetConfig::listening(&[endpoint])).await
}

/// A peer session connecting to `endpoint`.
pub async fn connecting(endpoint: &str) -> zenoh::Session {
    open(&NetConfig::connecting(&[endpoint])).await
}

/// A listening session on a free loopback port (the service's side), a session connected to it
/// (the client's), and the endpoint.
pub async fn pair() -> (zenoh::Session, zenoh::Session, String) {
    let endpoint = free_tcp_endpoint().expect("a free loopback port");
    let listener = listening(&endpoint).await;
    let client = connecting(&endpoint).await;
    (listener, client, endpoint)
}

/// The message in a sample, which must decode.
pub fn decode<M: Message + Default>(sample: &Sample) -> M {
    M::decode(&*sample.payload().to_bytes()).expect("a valid protobuf message")
}

/// The next message `subscriber` receives, within `timeout`; panics naming `what` otherwise.
pub async fn next<M: Message + Default>(
    subscriber: &Subscriber<FifoChannelHandler<Sample>>,
    timeout: Duration,
    what: &str,
) -> M {
    let sample = tokio::time::timeout(timeout, subscriber.recv_async())
        .await
        .unwrap_or_else(|_| panic!("no {what} within {timeout:?}"))
        .expect("the subscriber is open");
    decode(&sample)
}

/// Messages collected by a subscriber callback ([`collector`]).
pub type Collected<M> = Arc<Mutex<Vec<M>>>;

/// A subscriber callback that decodes every sample into the shared list.
pub fn collector<M: Message + Default + Send + 'static>(
) -> (Collected<M>, impl Fn(Sample) + Send + Sync + 'static) {
    let got: Collected<M> = Arc::new(Mutex::new(Vec::new()));
    let sink = got.clone();
    (got, move |s: Sample| sink.lock().unwrap().push(decode(&s)))
}

/// Every message published on `key`, decoded as it arrives, until the returned subscriber is
/// dropped.
pub async fn collect<M: Message + Default + Send + 'static>(
    session: &zenoh::Session,
    key: String,
) -> (Collected<M>, Subscriber<()>) {
    let (got, callback) = collector::<M>();
    let subscriber = session
        .declare_subscriber(key)
        .callback(callback)
        .await
        .expect("the test subscriber is declared");
    (got, subscriber)
}
