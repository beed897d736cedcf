//! `collect --live`: a Foxglove WebSocket client written here (the `foxglove.websocket.v1`
//! protocol, which the Foxglove SDK's server negotiates under its new name `foxglove.sdk.v1`:
//! the same messages, renamed) connects during a paced simulated run, subscribes to every channel as it is advertised, and
//! decodes samples of every array, the gate and `/tf_static`; a second viewer that never reads
//! costs the recordings nothing (they are the bytes of a run without a viewer).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{BIN, collect_sim, example, text};
use scensory_dataset::recording::{msg, topic};
use serde_json::{Value, json};
use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

/// What the client offers: the protocol's old name and its new one, as current viewers do.
const OFFERED: &str = "foxglove.websocket.v1, foxglove.sdk.v1";
/// What the SDK's server picks.
const NEGOTIATED: &str = "foxglove.sdk.v1";

/// A viewer connected to `url` with Foxglove's subprotocol.
fn connect(url: &str) -> WebSocket<TcpStream> {
    let mut request = url.into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", OFFERED.parse().unwrap());
    let addr = url.trim_start_matches("ws://");
    let stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let (ws, response) = tungstenite::client(request, stream).unwrap();
    assert_eq!(
        response.headers()["Sec-WebSocket-Protocol"],
        NEGOTIATED,
        "the server speaks Foxglove's protocol"
    );
    ws
}

/// What the reading viewer saw.
#[derive(Default)]
struct Seen {
    /// Topic -> (schema name, encoding, schema encoding).
    advertised: BTreeMap<String, (String, String, String)>,
    /// Array id -> samples decoded on its topic.
    samples: BTreeMap<u8, usize>,
    gate: Vec<Value>,
    tf_static: usize,
    /// The gripper's position in `arm_base` at each `/tf` the view derived from a joint state.
    gripper: Vec<[f64; 3]>,
}

impl Seen {
    fn enough(&self) -> bool {
        self.samples.len() == 6 && self.samples.values().all(|&n| n >= 20) && !self.gate.is_empty()
    }

    /// How far the gripper got from where the first `/tf` had it (m).
    fn arm_moved(&self) -> f64 {
        let first = self.gripper.first().copied().unwrap_or_default();
        self.gripper
            .iter()
            .map(|p| {
                (0..3)
                    .map(|i| (p[i] - first[i]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .fold(0.0, f64::max)
    }
}

/// Reads until every array, the gate and `/tf_static` were decoded or the server closed.
fn watch(ws: &mut WebSocket<TcpStream>) -> Seen {
    let mut seen = Seen::default();
    // Subscription id -> topic.
    let mut subscriptions: BTreeMap<u32, String> = BTreeMap::new();
    let mut next = 1u32;
    let deadline = Instant::now() + Duration::from_secs(120);
    while !(seen.enough() && seen.tf_static > 0 && seen.arm_moved() > 0.05)
        && Instant::now() < deadline
    {
        let Ok(m) = ws.read() else { break };
        match m {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["op"] != "advertise" {
                    continue;
                }
                let mut subs = Vec::new();
                for c in v["channels"].as_array().unwrap() {
                    let name = c["topic"].as_str().unwrap().to_string();
                    seen.advertised.insert(
                        name.clone(),
                        (
                            c["schemaName"].as_str().unwrap_or("").into(),
                            c["encoding"].as_str().unwrap_or("").into(),
                            c["schemaEncoding"].as_str().unwrap_or("").into(),
                        ),
                    );
                    subscriptions.insert(next, name);
                    subs.push(json!({"id": next, "channelId": c["id"]}));
                    next += 1;
                }
                let subscribe = json!({"op": "subscribe", "subscriptions": subs});
                ws.send(Message::text(subscribe.to_string())).unwrap();
            }
            Message::Binary(b) => {
                // opcode 1 (message data), subscription id u32, log time u64, payload.
                if b.first() != Some(&1) || b.len() < 13 {
                    continue;
                }
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let payload = &b[13..];
                let Some(name) = subscriptions.get(&sub) else {
                    continue;
                };
                if let Some(id) = name
                    .strip_prefix(topic::ARRAY_PREFIX)
                    .and_then(|rest| rest.strip_suffix("/sample"))
                {
                    let s: msg::ArraySample = cdr::deserialize(payload).unwrap();
                    assert_eq!(id, s.array_id.to_string(), "{name} carries its own array");
                    assert!((5.0..=95.0).contains(&s.humidity), "{s:?}");
                    assert!((5.0..=45.0).contains(&s.temperature), "{s:?}");
                    *seen.samples.entry(s.array_id).or_default() += 1;
                } else if name == topic::GATE {
                    seen.gate.push(serde_json::from_slice(payload).unwrap());
                } else if name == topic::TF_STATIC {
                    let tf: msg::TfMessage = cdr::deserialize(payload).unwrap();
                    assert_eq!(tf.transforms.len(), 7, "six arrays and the arm base");
                    seen.tf_static += 1;
                } else if name == topic::TF {
                    let tf: msg::TfMessage = cdr::deserialize(payload).unwrap();
                    assert_eq!(tf.transforms.len(), 13, "every URDF link");
                    assert!(
                        tf.transforms
                            .iter()
                            .all(|t| t.header.frame_id == "arm_base")
                    );
                    let ee = tf
                        .transforms
                        .iter()
                        .find(|t| t.child_frame_id == "wx200/ee_gripper_link")
                        .unwrap();
                    seen.gripper
                        .push([ee.translation.x, ee.translation.y, ee.translation.z]);
                }
            }
            _ => {}
        }
    }
    seen
}

/// Every topic the shipped Foxglove layout names (message paths, panels' topics, layers').
fn layout_topics() -> BTreeSet<String> {
    fn walk(v: &Value, out: &mut BTreeSet<String>) {
        match v {
            Value::Object(o) => {
                for (k, x) in o {
                    if k == "topics" {
                        out.extend(x.as_object().into_iter().flat_map(|t| t.keys().cloned()));
                    }
                    if let (true, Some(s)) = (
                        ["value", "topicPath", "topic"].contains(&k.as_str()),
                        x.as_str(),
                    ) {
                        out.insert(s.split('.').next().unwrap_or(s).to_string());
                    }
                    walk(x, out);
                }
            }
            Value::Array(a) => a.iter().for_each(|x| walk(x, out)),
            _ => {}
        }
    }
    let text = std::fs::read_to_string(example("foxglove-layout.json")).unwrap();
    let mut out = BTreeSet::new();
    walk(&serde_json::from_str(&text).unwrap(), &mut out);
    out
}

/// Every file under `dir/recordings`, by name.
fn recordings(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir.join("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect()
}

#[test]
fn a_foxglove_client_decodes_every_array_and_the_gate_live_and_the_recordings_lose_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (live, plain) = (dir.path().join("live"), dir.path().join("plain"));
    let campaign = example("campaign-sim.toml");
    let mut child = Command::new(BIN)
        .args(["collect", campaign.to_str().unwrap(), "--out"])
        .arg(&live)
        .args([
            "--sim",
            "--unattended",
            "--speed",
            "200",
            "--live=127.0.0.1:0",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The server's address is the first line; the rest of stderr is kept for the asserts.
    let (tx, rx) = mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut all = String::new();
        for line in BufReader::new(stderr).lines() {
            let line = line.unwrap();
            if let Some(url) = line
                .strip_prefix("live: ")
                .and_then(|l| l.split(' ').next())
            {
                let _ = tx.send(url.to_string());
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    let url = rx.recv_timeout(Duration::from_secs(60)).unwrap();
    assert!(url.starts_with("ws://127.0.0.1:"), "{url}");

    // A viewer that subscribes to everything and then never reads: a slow one.
    let mut stalled = connect(&url);
    let mut reading = connect(&url);
    let seen = watch(&mut reading);
    // Subscribe the stalled one to what is advertised by now.
    let subs: Vec<Value> = (1..=40).map(|i| json!({"id": i, "channelId": i})).collect();
    let _ = stalled.send(Message::text(
        json!({"op": "subscribe", "subscriptions": subs}).to_string(),
    ));
    drop(reading);

    let status = child.wait().unwrap();
    let stderr = reader.join().unwrap();
    assert!(status.success(), "{stderr}");
    drop(stalled);

    // The recording's own topics, schemas and encodings.
    let array1 = &seen.advertised[&topic::array(1)];
    assert_eq!(
        array1,
        &(
            "scensory_msgs/msg/ArraySample".to_string(),
            "cdr".to_string(),
            "ros2msg".to_string()
        )
    );
    for t in [
        topic::EVENTS,
        topic::JOINT_STATES,
        topic::SOURCE_POSE,
        topic::FAN,
    ] {
        assert!(seen.advertised.contains_key(t), "{t} not advertised");
    }
    assert_eq!(seen.advertised[topic::GATE].1, "json");
    // The shipped layout shows only what is streamed.
    let named = layout_topics();
    assert!(named.len() >= 10, "{named:?}");
    for t in &named {
        assert!(
            seen.advertised.contains_key(t),
            "the layout names {t}, which is not streamed"
        );
    }
    assert!(
        seen.enough(),
        "samples per array {:?}, gate {}; the run said: {stderr}",
        seen.samples,
        seen.gate.len()
    );
    assert!(
        seen.tf_static > 0,
        "/tf_static is latched for a viewer that joins late"
    );
    // The arm moves in the view: /tf follows the joint states.
    assert!(
        seen.arm_moved() > 0.05,
        "the gripper moved {} m over {} frames",
        seen.arm_moved(),
        seen.gripper.len()
    );
    let gate = &seen.gate[0];
    assert_eq!(gate["arrays"].as_array().unwrap().len(), 6, "{gate}");
    let ids: BTreeSet<u64> = gate["arrays"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["id"].as_u64().unwrap())
        .collect();
    assert_eq!(ids, (0..6).collect());
    assert!(
        gate["trial"].as_str().unwrap().starts_with("d01-"),
        "{gate}"
    );
    assert!(
        stderr.contains("messages streamed,") && stderr.contains("dropped from the view"),
        "{stderr}"
    );

    // Nothing a viewer did changed a byte of what was recorded.
    collect_sim(&campaign, &plain, &[]);
    let (with_view, without) = (recordings(&live), recordings(&plain));
    assert_eq!(with_view.len(), 6, "{:?}", with_view.keys());
    assert_eq!(
        with_view.keys().collect::<Vec<_>>(),
        without.keys().collect::<Vec<_>>()
    );
    for (name, bytes) in &with_view {
        assert!(bytes == &without[name], "{name} differs with a live view");
    }
}

#[test]
fn live_on_an_address_in_use_is_a_clear_error_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap();
    let out = Command::new(BIN)
        .args([
            "collect",
            example("campaign-sim.toml").to_str().unwrap(),
            "--out",
        ])
        .arg(dir.path().join("run"))
        .args(["--sim", "--unattended"])
        .arg(format!("--live={addr}"))
        .output()
        .unwrap();
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains(&format!("cannot listen on {addr}")), "{err}");
    assert!(!dir.path().join("run").exists(), "nothing was started");
}

#[test]
fn localize_streams_its_episode_logs_and_perceive_live_needs_the_log_it_streams() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(BIN)
        .args(["localize", "--world"])
        .arg(example("room-lab.toml"))
        .args([
            "--only",
            "hill",
            "--episodes",
            "1",
            "--max-s",
            "60",
            "--out",
        ])
        .arg(dir.path().join("loc"))
        .arg("--live=127.0.0.1:0")
        .output()
        .unwrap();
    let err = text(&out.stderr);
    assert!(out.status.success(), "{err}");
    let streamed: u64 = err
        .lines()
        .find_map(|l| {
            l.strip_prefix("live: ")?
                .split(" messages streamed")
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no stream count in {err}"));
    // The map, then 10 Hz of pose, tf and evidence over up to 60 s.
    assert!(streamed > 100, "{err}");

    let out = Command::new(BIN)
        .args([
            "perceive",
            "--sim",
            "--culture",
            "p513",
            "--at",
            "0.6,0.5,0.25",
            "--live",
        ])
        .output()
        .unwrap();
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("--live streams what --out logs"), "{err}");
}
