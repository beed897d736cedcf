//! The real array link and serial fan relay, end to end against the byte-level emulators on
//! pseudo-terminals: 10 Hz sentences with the right id and in-order sequence numbers, line noise
//! counted and survived, a Bluetooth-style drop reconnected and reported, the relay switching,
//! and a silent relay timing out. Each test runs in a few seconds of wall time.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_arm::Rig;
use scensory_rig::clock::{Clock, SystemClock};
use scensory_rig::pty::Pty;
use scensory_rig::{
    ArrayLink, Backoff, Fan, Framing, LinkEvent, RigError, Sample, SerialArrayLink,
    SerialArrayOptions, SerialRelayFan,
};
use scensory_sim::emulate::{
    ArrayEmulator, ArrayEmulatorConfig, EmulatedSource, FanRelayConfig, FanRelayEmulator,
};
use std::io::Write;
use std::sync::Arc;
use std::time::{Duration, Instant};

const BAUD: u32 = 115_200;

fn rig() -> Rig {
    Rig::from_toml(include_str!("../../examples/rig.toml")).unwrap()
}

fn clock() -> Arc<dyn Clock> {
    Arc::new(SystemClock)
}

/// Quick retries, so a drop test takes about a second.
fn options() -> SerialArrayOptions {
    SerialArrayOptions {
        backoff: Backoff {
            initial: Duration::from_millis(50),
            max: Duration::from_millis(200),
        },
        ..SerialArrayOptions::default()
    }
}

/// Polls `link` for `seconds` of wall time, collecting samples and events.
fn collect(link: &mut SerialArrayLink, seconds: f64) -> (Vec<Sample>, Vec<LinkEvent>) {
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let (mut samples, mut events) = (Vec::new(), Vec::new());
    while Instant::now() < end {
        std::thread::sleep(Duration::from_millis(100));
        samples.extend(link.poll().unwrap());
        events.extend(link.take_events());
    }
    (samples, events)
}

fn assert_in_order(samples: &[Sample]) {
    for w in samples.windows(2) {
        assert!(w[1].seq > w[0].seq, "seq {} then {}", w[0].seq, w[1].seq);
        assert!(w[1].stamp >= w[0].stamp, "stamps go forward");
    }
}

#[test]
fn an_emulated_array_streams_ten_hertz_with_its_id_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ArrayEmulatorConfig::new(2, dir.path().join("rfcomm2"));
    config.source = EmulatedSource::Species {
        species: "p513".into(),
        at: [0.75, 0.5, 0.3],
    };
    let emulator = ArrayEmulator::start(&rig(), config, clock()).unwrap();
    let mut link = SerialArrayLink::open(
        emulator.path(),
        BAUD,
        Framing::Scn { array_id: 2 },
        options(),
        clock(),
    )
    .unwrap();
    assert_eq!(link.array_id(), 2);

    let (samples, events) = collect(&mut link, 1.6);
    let n = samples.len();
    // Real time on a shared machine: loose bounds around 16 samples.
    assert!((6..=26).contains(&n), "{n} samples in 1.6 s");
    assert!(samples.iter().all(|s| s.array_id == 2));
    assert_in_order(&samples);
    assert!(
        samples.windows(2).all(|w| w[1].seq == w[0].seq + 1),
        "no gaps on a clean line"
    );
    let span = samples[n - 1].stamp.seconds_since(samples[0].stamp);
    let period = span / (n - 1) as f64;
    assert!((0.05..=0.3).contains(&period), "period {period} s");
    // Readings from the twin: volts, ppb, %RH and degC in plausible ranges.
    for s in &samples {
        assert!(
            s.values[..6].iter().all(|v| (0.0..=5.0).contains(v)),
            "{s:?}"
        );
        assert!((0.0..=100.0).contains(&s.values[7]), "{s:?}");
        assert!((5.0..=45.0).contains(&s.values[8]), "{s:?}");
    }
    assert!(events.is_empty(), "{events:?}");
    let c = link.counters();
    assert_eq!(c.received, n as u64);
    assert_eq!(
        (c.garbage, c.bad_checksum, c.seq_gaps, c.disconnects),
        (0, 0, 0, 0)
    );
    drop(link);
    let stats = emulator.stop().unwrap();
    assert!(stats.sent >= n as u64, "{stats:?}");
}

#[test]
fn garbage_and_bad_checksums_are_counted_and_not_fatal() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ArrayEmulatorConfig::new(4, dir.path().join("rfcomm4"));
    config.garbage_rate = 0.4;
    config.seed = 7;
    let emulator = ArrayEmulator::start(&rig(), config, clock()).unwrap();
    let mut link = SerialArrayLink::open(
        emulator.path(),
        BAUD,
        Framing::Scn { array_id: 4 },
        options(),
        clock(),
    )
    .unwrap();
    let (samples, events) = collect(&mut link, 2.5);
    let c = link.counters();
    let (error, connected) = (link.last_line_error(), link.connected());
    drop(link);
    // The emulator counts a line once written, so a snapshot taken while it runs can miss the
    // line the link has just read; stopping it first makes its counts final.
    let stats = emulator.stop().unwrap();
    println!("emulator {stats:?}\nlink {c:?}");
    assert!(events.is_empty(), "{events:?}");
    assert!(connected);
    assert!(c.garbage > 0 && c.bad_checksum > 0, "{c:?}");
    assert!(error.is_some());
    assert_eq!(c.received, samples.len() as u64);
    assert_in_order(&samples);
    // Everything the link saw, the emulator sent (less what went out before the link opened,
    // was in flight, or went out while the link closed and the emulator stopped).
    let seen = c.received + c.garbage + c.bad_checksum;
    let sent = stats.sent + stats.garbage + stats.bad_checksum;
    assert!(seen <= sent && seen + 4 >= sent, "saw {seen} of {sent}");
    assert!(c.bad_checksum <= stats.bad_checksum && c.garbage <= stats.garbage);
    // Each corrupted line is a sample the firmware numbered and the link never got.
    assert!(c.missing <= c.garbage + c.bad_checksum, "{c:?}");
    assert!(c.missing + 2 >= c.garbage + c.bad_checksum, "{c:?}");
}

#[test]
fn a_dropped_array_is_reconnected_and_the_outage_reported() {
    let dir = tempfile::tempdir().unwrap();
    let name = dir.path().join("rfcomm1");
    let mut config = ArrayEmulatorConfig::new(1, &name);
    config.drop_after = Some(Duration::from_millis(800));
    config.away_for = Duration::from_millis(700);
    let emulator = ArrayEmulator::start(&rig(), config, clock()).unwrap();
    let mut link = SerialArrayLink::open(
        &name,
        BAUD,
        Framing::Scn { array_id: 1 },
        options(),
        clock(),
    )
    .unwrap();

    // Until it is back (the emulator returns about 1.5 s in), then a little more.
    let mut samples = Vec::new();
    let mut events = Vec::new();
    let end = Instant::now() + Duration::from_secs(4);
    while Instant::now() < end
        && !events
            .iter()
            .any(|e| matches!(e, LinkEvent::Reconnected { .. }))
    {
        std::thread::sleep(Duration::from_millis(50));
        samples.extend(link.poll().unwrap());
        events.extend(link.take_events());
    }
    let (more, later) = collect(&mut link, 0.5);
    samples.extend(more);
    events.extend(later);

    let [
        LinkEvent::Disconnected {
            at: down_at,
            reason,
        },
        LinkEvent::Reconnected { at: up_at, down_s },
        ..,
    ] = events.as_slice()
    else {
        panic!("expected a drop and a return, got {events:?}")
    };
    assert!(reason.contains("rfcomm1"), "{reason}");
    assert!(
        (0.6..=5.0).contains(down_s),
        "down for {down_s} s; the emulator was away 0.7 s"
    );
    assert!((up_at.seconds_since(*down_at) - down_s).abs() < 1e-6);
    let c = link.counters();
    println!("link {c:?}; down {down_s:.3} s ({reason})");
    assert_eq!((c.disconnects, c.reconnects), (1, 1), "{c:?}");
    assert!(link.connected());
    // Samples before and after, in order; the outage is a sequence gap of about 7 samples.
    assert!(samples.iter().any(|s| s.stamp < *down_at));
    assert!(samples.iter().any(|s| s.stamp > *up_at));
    assert_in_order(&samples);
    assert!(c.seq_gaps >= 1 && (3..=60).contains(&c.missing), "{c:?}");
    drop(link);
    let stats = emulator.stop().unwrap();
    assert!(stats.drops >= 1 && stats.reopens >= 1, "{stats:?}");
    assert!(!name.exists(), "the name is removed with the emulator");
}

#[test]
fn csv_lines_get_reader_sequence_numbers() {
    let pty = Pty::open(None).unwrap();
    let mut link = SerialArrayLink::open(
        pty.path(),
        BAUD,
        Framing::Csv { array_id: 6 },
        options(),
        clock(),
    )
    .unwrap();
    let mut master = pty.master();
    master
        .write_all(
            b"0.1,0.2,0.3,0.4,0.5,0.6,7,45,21\r\nnoise\r\n0.1,0.2,0.3,0.4,0.5,0.6,8,45,21\r\n",
        )
        .unwrap();
    let (samples, _) = collect(&mut link, 0.3);
    let seqs: Vec<u32> = samples.iter().map(|s| s.seq).collect();
    assert_eq!(seqs, [0, 1]);
    assert!(samples.iter().all(|s| s.array_id == 6));
    assert_eq!(samples[1].values[6], 8.0);
    assert_eq!(link.counters().garbage, 1);
}

#[test]
fn the_serial_relay_fan_switches_and_reports_its_state() {
    let relay = FanRelayEmulator::start(FanRelayConfig::default(), clock()).unwrap();
    let mut fan =
        SerialRelayFan::open(relay.path(), 9_600, Duration::from_millis(500), clock()).unwrap();
    assert!(!fan.is_on());
    fan.set(true).unwrap();
    assert!(fan.is_on());
    assert!(relay.is_on());
    fan.set(false).unwrap();
    assert!(!fan.is_on());
    assert!(!relay.is_on());
    fan.set(true).unwrap();
    let state = relay.stop().unwrap();
    assert!(state.on);
    assert_eq!((state.commands, state.unknown), (3, 0));
}

#[test]
fn a_relay_that_never_answers_times_out_naming_the_port() {
    let dir = tempfile::tempdir().unwrap();
    let name = dir.path().join("ttyRELAY");
    let relay = FanRelayEmulator::start(
        FanRelayConfig {
            link: Some(name.clone()),
            silent: true,
        },
        clock(),
    )
    .unwrap();
    let mut fan = SerialRelayFan::open(&name, 9_600, Duration::from_millis(300), clock()).unwrap();
    let t0 = Instant::now();
    let e = fan.set(true);
    let waited = t0.elapsed().as_secs_f64();
    match e {
        Err(RigError::Fault(m)) => {
            assert!(m.contains("ttyRELAY"), "{m}");
            assert!(m.contains("no `OK`") && m.contains("FAN 1"), "{m}");
        }
        other => panic!("{other:?}"),
    }
    assert!((0.3..2.0).contains(&waited), "waited {waited} s");
    assert!(
        !fan.is_on(),
        "an unacknowledged switch is not reported as done"
    );
    // It heard the command; it just never answered.
    assert!(relay.is_on());
}
