//! The live view of `--live`: a Foxglove WebSocket server (protocol `foxglove.websocket.v1`,
//! the Foxglove SDK's own server) that streams every message a session's recordings write, as
//! they are written, on the recordings' very topics, schemas (`ros2msg`) and encoding (CDR),
//! plus what only a live viewer wants: the baseline gate per array as JSON on
//! [`topic::GATE`], the arm's URDF on [`topic::ROBOT_DESCRIPTION`], and every URDF link's
//! frame on [`topic::TF`] at each joint state (what `robot_state_publisher` does for ROS), so
//! Foxglove's 3-D panel shows the arm move.
//!
//! A viewer can never slow the run or cost it data. The recorder's thread only copies each
//! message into a bounded queue ([`QUEUE`] messages; when it is full the message is dropped
//! from the view and counted, never from the file) and returns; one forwarding thread hands the
//! queue to the SDK, which keeps a backlog per viewer ([`BACKLOG`] messages) and drops a slow
//! viewer's oldest. The SDK does not count those, so [`Stats::dropped`] is what our queue
//! dropped. Latched topics (transient-local in the recording's QoS: `/tf_static`, `/map`, and
//! the URDF) are sent again to each viewer that subscribes to them, as a ROS 2 viewer expects.

use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{
    ChannelBuilder, ChannelId, Context, PartialMetadata, RawChannel, Schema, WebSocketServer,
    WebSocketServerHandle,
};
use scensory_arm::{ArmModel, Joints};
use scensory_dataset::recording::bag::{self, Durability};
use scensory_dataset::recording::mirror::{Sink, Topic};
use scensory_dataset::recording::{Mirror, frame, msg, schema, topic};
use scensory_labeling::Timestamp;
use serde::Serialize;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

/// Messages waiting for the forwarding thread: 10 s of the testbed's streams (six arrays at
/// 10 Hz, joints, pose) at the least.
pub const QUEUE: usize = 4096;

/// Messages the SDK keeps per viewer before it drops that viewer's oldest.
pub const BACKLOG: usize = 4096;

/// How long a closing server waits for its viewers to take what is queued for them.
pub const CLOSE_WAIT: std::time::Duration = std::time::Duration::from_secs(1);

/// Foxglove's own default address, on loopback: `--live` without an address.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// A live-only topic published as JSON, with the JSON Schema that describes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JsonTopic {
    /// The topic.
    pub topic: &'static str,
    /// The schema's name.
    pub schema_name: &'static str,
    /// The JSON Schema (draft 2020-12) text.
    pub schema: &'static str,
}

/// The live server failed to start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The address could not be bound (in use, not this host's, no permission).
    #[error("live view: cannot listen on {addr}: {message}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// The SDK's reason.
        message: String,
    },
    /// The forwarding thread could not be started.
    #[error("live view: cannot start its thread: {0}")]
    Thread(#[source] std::io::Error),
}

/// What the live view did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Stats {
    /// Messages handed to the SDK for its viewers.
    pub forwarded: u64,
    /// Messages dropped from the view because the queue was full (the files have them all).
    pub dropped: u64,
    /// Viewers connected now.
    pub viewers: usize,
}

/// What the forwarding thread is asked to do.
enum Item {
    /// Publish a message on a topic (declared on first sight).
    Message {
        topic: Arc<Topic>,
        log_time: u64,
        data: Vec<u8>,
    },
    /// Publish JSON on a live-only topic.
    Json {
        topic: JsonTopic,
        log_time: u64,
        data: Vec<u8>,
    },
    /// A viewer subscribed to a channel: send it the latched message, if any.
    Subscribed { channel: ChannelId, client: Client },
    /// The server closes: end after what is queued.
    Stop,
}

/// The queue's sending half and its counters, shared by the mirror, the listener and the server.
struct Feed {
    tx: SyncSender<Item>,
    dropped: AtomicU64,
    forwarded: Arc<AtomicU64>,
    /// The newest log time seen (what live-only topics are stamped with).
    now: AtomicU64,
}

impl Feed {
    fn send(&self, item: Item) {
        match self.tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

impl Sink for Feed {
    fn message(&self, topic: &Arc<Topic>, log_time: Timestamp, data: &[u8]) {
        self.now.fetch_max(log_time.as_ns(), Ordering::Relaxed);
        self.send(Item::Message {
            topic: topic.clone(),
            log_time: log_time.as_ns(),
            data: data.to_vec(),
        });
    }
}

/// Tells the forwarding thread when a viewer subscribes.
struct Listener(Arc<Feed>);

impl ServerListener for Listener {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        self.0.send(Item::Subscribed {
            channel: channel.id(),
            client,
        });
    }
}

/// A running live view; [`LiveServer::stop`] (or drop) closes it.
pub struct LiveServer {
    feed: Arc<Feed>,
    handle: Option<WebSocketServerHandle>,
    forwarder: Option<JoinHandle<()>>,
    addr: SocketAddr,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

impl LiveServer {
    /// Listens on `addr` (port 0: any free port; [`LiveServer::addr`] says which).
    pub fn start(addr: SocketAddr) -> Result<Self, LiveError> {
        let ctx = Context::new();
        let (tx, rx) = sync_channel(QUEUE);
        let forwarded = Arc::new(AtomicU64::new(0));
        let feed = Arc::new(Feed {
            tx,
            dropped: AtomicU64::new(0),
            forwarded: forwarded.clone(),
            now: AtomicU64::new(0),
        });
        let handle = WebSocketServer::new()
            .name(concat!("scensory ", env!("CARGO_PKG_VERSION")))
            .context(&ctx)
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(BACKLOG)
            .listener(Arc::new(Listener(feed.clone())))
            .start_blocking()
            .map_err(|e| LiveError::Bind {
                addr,
                message: e.to_string(),
            })?;
        let bound = SocketAddr::new(addr.ip(), handle.port());
        let forwarder = std::thread::Builder::new()
            .name("live view".into())
            .spawn(move || forward(&ctx, &rx, &forwarded, ArmModel::wx200([0.0; 3]).ok()))
            .map_err(LiveError::Thread)?;
        Ok(Self {
            feed,
            handle: Some(handle),
            forwarder: Some(forwarder),
            addr: bound,
        })
    }

    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The `ws://` URL a viewer connects to.
    pub fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }

    /// The mirror to give the session's recorders.
    pub fn mirror(&self) -> Mirror {
        Mirror::to(self.feed.clone())
    }

    /// Publishes `value` as JSON on the live-only `topic`, stamped with the newest log time the
    /// recordings have written. Never blocks; dropped (and counted) if the queue is full.
    pub fn publish_json<T: Serialize>(&self, topic: JsonTopic, value: &T) {
        match serde_json::to_vec(value) {
            Ok(data) => self.feed.send(Item::Json {
                topic,
                log_time: self.feed.now.load(Ordering::Relaxed),
                data,
            }),
            // A value that cannot be JSON is nothing a viewer could read either.
            Err(_) => {
                self.feed.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Publishes the arm's URDF on [`topic::ROBOT_DESCRIPTION`], latched for later viewers.
    pub fn publish_robot_description(&self, urdf: &str) {
        let Some(data) = ros_string(urdf) else {
            self.feed.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        };
        self.feed.send(Item::Message {
            topic: Arc::new(robot_description()),
            log_time: self.feed.now.load(Ordering::Relaxed),
            data,
        });
    }

    /// What it has done so far.
    pub fn stats(&self) -> Stats {
        Stats {
            forwarded: self.feed.forwarded.load(Ordering::Relaxed),
            dropped: self.feed.dropped.load(Ordering::Relaxed),
            viewers: self
                .handle
                .as_ref()
                .map_or(0, WebSocketServerHandle::client_count),
        }
    }

    /// Sends what is queued, closes every viewer's connection, and says what it did.
    pub fn stop(mut self) -> Stats {
        self.close()
    }

    fn close(&mut self) -> Stats {
        if let Some(t) = self.forwarder.take() {
            // Behind everything queued: the forwarder hands that to the SDK, then ends. A
            // blocking send only waits for the forwarder, which always drains.
            if self.feed.tx.send(Item::Stop).is_ok() {
                let _ = t.join();
            }
        }
        let stats = self.stats();
        if let Some(handle) = self.handle.take() {
            // Viewers get [`CLOSE_WAIT`] to take what is queued for them; a viewer that stopped
            // reading would hold a graceful close for ever, so past that it is cut off (the
            // shutdown handle, dropped, aborts what is left).
            let shutdown = handle.stop();
            let (done, waited) = std::sync::mpsc::channel();
            let waiter = std::thread::Builder::new()
                .name("live view close".into())
                .spawn(move || {
                    shutdown.wait_blocking();
                    let _ = done.send(());
                });
            if waiter.is_ok() {
                let _ = waited.recv_timeout(CLOSE_WAIT);
            }
        }
        stats
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.close();
    }
}

/// The forwarding thread: declares each topic on first sight, keeps the latched topics' last
/// message, turns each joint state into the arm's link frames (with `arm`), and hands
/// everything to the SDK, until it is told to stop.
fn forward(
    ctx: &Arc<Context>,
    rx: &Receiver<Item>,
    forwarded: &AtomicU64,
    mut arm: Option<ArmModel>,
) {
    let tf_topic = tf();
    let mut channels: HashMap<String, Arc<RawChannel>> = HashMap::new();
    let mut latched: HashMap<ChannelId, (u64, Vec<u8>)> = HashMap::new();
    let meta = |log_time: u64| PartialMetadata::with_log_time(log_time);
    while let Ok(item) = rx.recv() {
        match item {
            Item::Message {
                topic,
                log_time,
                data,
            } => {
                let Some(channel) = channel_of(ctx, &mut channels, &topic.name, || ros2(&topic))
                else {
                    continue;
                };
                channel.log_with_meta(&data, meta(log_time));
                forwarded.fetch_add(1, Ordering::Relaxed);
                if topic.name == topic::JOINT_STATES
                    && let Some(frames) = arm.as_mut().and_then(|a| link_frames(a, &data))
                    && let Some(c) = channel_of(ctx, &mut channels, topic::TF, || ros2(&tf_topic))
                {
                    c.log_with_meta(&frames, meta(log_time));
                    forwarded.fetch_add(1, Ordering::Relaxed);
                }
                if bag::offered(&topic.name).durability == Durability::TransientLocal {
                    latched.insert(channel.id(), (log_time, data));
                }
            }
            Item::Json {
                topic,
                log_time,
                data,
            } => {
                let Some(channel) = channel_of(ctx, &mut channels, topic.topic, || json(topic))
                else {
                    continue;
                };
                channel.log_with_meta(&data, meta(log_time));
                forwarded.fetch_add(1, Ordering::Relaxed);
            }
            Item::Subscribed { channel, client } => {
                let Some((log_time, data)) = latched.get(&channel) else {
                    continue;
                };
                if let Some(c) = channels.values().find(|c| c.id() == channel) {
                    c.log_with_meta_to_sink(data, meta(*log_time), client.sink_id());
                }
            }
            Item::Stop => break,
        }
    }
}

/// The SDK channel of `name`, built on first sight; `None` if the SDK refuses it (it then
/// stays out of the view).
fn channel_of(
    ctx: &Arc<Context>,
    channels: &mut HashMap<String, Arc<RawChannel>>,
    name: &str,
    builder: impl FnOnce() -> ChannelBuilder,
) -> Option<Arc<RawChannel>> {
    if let Some(c) = channels.get(name) {
        return Some(c.clone());
    }
    let c = builder().context(ctx).build_raw().ok()?;
    channels.insert(name.to_string(), c.clone());
    Some(c)
}

/// A recorded topic's channel: its schema, CDR, its QoS metadata.
fn ros2(topic: &Topic) -> ChannelBuilder {
    ChannelBuilder::new(topic.name.clone())
        .message_encoding(Topic::MESSAGE_ENCODING)
        .schema(Schema::new(
            topic.schema_name.clone(),
            Topic::SCHEMA_ENCODING,
            topic.schema.clone().into_bytes(),
        ))
        .metadata(topic.metadata.clone())
}

/// A live-only JSON channel.
fn json(topic: JsonTopic) -> ChannelBuilder {
    ChannelBuilder::new(topic.topic)
        .message_encoding("json")
        .schema(Schema::new(
            topic.schema_name,
            "jsonschema",
            topic.schema.as_bytes(),
        ))
}

/// The arm's link frames at the joint state `cdr` (a recording's `sensor_msgs/msg/JointState`),
/// as a `tf2_msgs/msg/TFMessage` from `arm_base` (the rig's frame for the arm's base link) in
/// CDR; `None` for a state that does not decode or is outside the joint limits.
fn link_frames(arm: &mut ArmModel, cdr: &[u8]) -> Option<Vec<u8>> {
    let state: msg::JointState = cdr::deserialize(cdr).ok()?;
    let q: [f64; 5] = state.position.get(..5)?.try_into().ok()?;
    let frames = arm.link_frames(&Joints(q)).ok()?;
    let transforms = frames
        .into_iter()
        .map(|(name, pose)| {
            let t = pose.translation.vector;
            let r = pose.rotation;
            msg::TransformStamped {
                header: msg::Header {
                    stamp: state.header.stamp,
                    frame_id: frame::ARM_BASE.into(),
                },
                child_frame_id: name,
                translation: msg::Xyz {
                    x: t.x,
                    y: t.y,
                    z: t.z,
                },
                rotation: msg::Quaternion {
                    x: r.i,
                    y: r.j,
                    z: r.k,
                    w: r.w,
                },
            }
        })
        .collect();
    cdr::serialize::<_, _, cdr::CdrLe>(&msg::TfMessage { transforms }, cdr::Infinite).ok()
}

/// `/tf`'s declaration, as a localization episode records it.
fn tf() -> Topic {
    Topic {
        name: topic::TF.into(),
        schema_name: "tf2_msgs/msg/TFMessage".into(),
        schema: schema::tf_message(),
        metadata: bag::channel_metadata(topic::TF),
    }
}

/// `/robot_description`'s declaration: `std_msgs/msg/String`, latched.
fn robot_description() -> Topic {
    Topic {
        name: topic::ROBOT_DESCRIPTION.into(),
        schema_name: "std_msgs/msg/String".into(),
        schema: schema::string(),
        metadata: bag::channel_metadata(topic::ROBOT_DESCRIPTION),
    }
}

/// A `std_msgs/msg/String` in CDR (little-endian encapsulation); `None` for text CDR cannot
/// hold (4 GiB or more).
fn ros_string(text: &str) -> Option<Vec<u8>> {
    let value = msg::StringMsg { data: text.into() };
    cdr::serialize::<_, _, cdr::CdrLe>(&value, cdr::Infinite).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ros_string_is_cdr_with_its_header_length_and_nul() {
        assert_eq!(
            ros_string("ab"),
            Some(vec![0, 1, 0, 0, 3, 0, 0, 0, b'a', b'b', 0])
        );
    }
}
