//! A sensor array over a serial device (DESIGN section 4): the ATmega2560 firmware behind an
//! HC-06 Bluetooth module shows up as `/dev/rfcommN` (or a USB adapter as `/dev/ttyUSBn`), read
//! with `serialport`.
//!
//! A background thread reads the port, splits lines, parses them ([`crate::line`]), stamps each
//! sample with the injected clock the moment its bytes arrive, and queues it for
//! [`ArrayLink::poll`]. Bad lines are counted ([`LinkCounters`]), never fatal. When the device
//! goes away (a read error, end of file, or its path vanishing as an rfcomm node does when the
//! Bluetooth link drops) the thread reports [`LinkEvent::Disconnected`], retries the same path
//! with exponential backoff, and reports [`LinkEvent::Reconnected`] with the outage length once
//! it is back. Samples lost in between show up as a sequence gap.
//!
//! The clock should be a wall clock ([`crate::clock::SystemClock`]): the link stamps real bytes
//! and waits out its backoff through it. This module does not open the port inside the run
//! engine: the caller opens the link and hands it in.

use crate::clock::Clock;
use crate::line::{self, Framing, LineError};
use crate::{ArrayLink, LinkCounters, LinkEvent, RigError, Sample};
use scensory_labeling::Timestamp;
use serialport::{ClearBuffer, SerialPort};
use std::collections::VecDeque;
use std::io::{ErrorKind, Read};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

/// How long the reader waits in one step while it is disconnected, so a stop is seen quickly.
const WAIT_SLICE_NS: u64 = 50_000_000;

/// Reconnection delays: `initial`, doubling after every failed attempt, never above `max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    /// Delay before the first attempt after a drop.
    pub initial: Duration,
    /// The longest delay between attempts.
    pub max: Duration,
}

impl Default for Backoff {
    /// 0.2 s doubling to 5 s: quick for a glitch, gentle on a Bluetooth stack that is pairing.
    fn default() -> Self {
        Self {
            initial: Duration::from_millis(200),
            max: Duration::from_secs(5),
        }
    }
}

impl Backoff {
    /// The delay before attempt `attempt` (0 = the first after the drop).
    pub fn delay(&self, attempt: u32) -> Duration {
        2u32.checked_pow(attempt)
            .and_then(|m| self.initial.checked_mul(m))
            .unwrap_or(self.max)
            .min(self.max)
    }
}

/// How a [`SerialArrayLink`] reads.
#[derive(Debug, Clone, PartialEq)]
pub struct SerialArrayOptions {
    /// How long one read waits for bytes; also how often the reader checks that the device path
    /// still exists and whether it was asked to stop.
    pub read_timeout: Duration,
    /// Reconnection delays.
    pub backoff: Backoff,
    /// Longest line kept (bytes); a longer run without a newline is garbage.
    pub max_line: usize,
    /// Most samples held for [`ArrayLink::poll`]; beyond it the oldest are dropped and counted
    /// ([`LinkCounters::overflow`]), so a link nobody drains cannot eat the memory.
    pub queue_limit: usize,
}

impl Default for SerialArrayOptions {
    /// 100 ms reads, the default backoff, 256-byte lines (a sentence is about 90), and ten
    /// minutes of samples at 10 Hz.
    fn default() -> Self {
        Self {
            read_timeout: Duration::from_millis(100),
            backoff: Backoff::default(),
            max_line: 256,
            queue_limit: 6_000,
        }
    }
}

/// What the reader thread and the link share.
#[derive(Debug, Default)]
struct Shared {
    stop: AtomicBool,
    state: Mutex<State>,
}

#[derive(Debug, Default)]
struct State {
    queue: VecDeque<Sample>,
    events: Vec<LinkEvent>,
    counters: LinkCounters,
    last_error: Option<LineError>,
    connected: bool,
}

/// One array read from a serial device. See the module docs.
pub struct SerialArrayLink {
    array_id: u8,
    path: PathBuf,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for SerialArrayLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialArrayLink")
            .field("array_id", &self.array_id)
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl SerialArrayLink {
    /// Opens `path` at `baud` and starts reading lines of `framing` in the background. The first
    /// open must succeed (a wrong path should fail at start, not as an endless reconnect); later
    /// drops are retried. Errors name the port.
    pub fn open(
        path: impl Into<PathBuf>,
        baud: u32,
        framing: Framing,
        options: SerialArrayOptions,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, RigError> {
        let path = path.into();
        let invalid = |field: &str, what: &str| {
            RigError::Invalid(format!("array link {}: {field} {what}", path.display()))
        };
        if options.read_timeout.is_zero() {
            return Err(invalid("read_timeout", "must be positive"));
        }
        if options.backoff.initial.is_zero() || options.backoff.max < options.backoff.initial {
            return Err(invalid(
                "backoff",
                "needs 0 < initial <= max (a zero delay would spin)",
            ));
        }
        if options.max_line == 0 || options.queue_limit == 0 {
            return Err(invalid("max_line and queue_limit", "must be positive"));
        }
        let port = open_port(&path, baud, options.read_timeout)?;
        let shared = Arc::new(Shared::default());
        if let Ok(mut s) = shared.state.lock() {
            s.connected = true;
        }
        let reader = Reader {
            path: path.clone(),
            baud,
            framing,
            options,
            clock,
            shared: Arc::clone(&shared),
            buf: Vec::new(),
            skipping: false,
            last_seq: None,
            next_csv_seq: 0,
        };
        let thread = std::thread::Builder::new()
            .name(format!("array-{}", framing.array_id()))
            .spawn(move || reader.run(port))
            .map_err(|e| RigError::Device {
                device: format!("array link {}", path.display()),
                what: "cannot start its reader thread".into(),
                error: Box::new(e),
            })?;
        Ok(Self {
            array_id: framing.array_id(),
            path,
            shared,
            thread: Some(thread),
        })
    }

    /// The device path the link reads.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the port is open now.
    pub fn connected(&self) -> bool {
        self.state().map(|s| s.connected).unwrap_or(false)
    }

    /// The most recent rejected line's error (the counters say how many there were).
    pub fn last_line_error(&self) -> Option<LineError> {
        self.state().ok().and_then(|s| s.last_error.clone())
    }

    fn state(&self) -> Result<MutexGuard<'_, State>, RigError> {
        let alive = self.thread.as_ref().is_some_and(|t| !t.is_finished());
        match self.shared.state.lock() {
            Ok(s) if alive => Ok(s),
            _ => Err(RigError::Fault(format!(
                "array link {}: its reader thread stopped",
                self.path.display()
            ))),
        }
    }
}

impl Drop for SerialArrayLink {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            // The reader sees the flag within one read timeout or wait slice.
            t.join().ok();
        }
    }
}

impl ArrayLink for SerialArrayLink {
    fn array_id(&self) -> u8 {
        self.array_id
    }

    fn poll(&mut self) -> Result<Vec<Sample>, RigError> {
        Ok(self.state()?.queue.drain(..).collect())
    }

    fn take_events(&mut self) -> Vec<LinkEvent> {
        self.state()
            .map(|mut s| std::mem::take(&mut s.events))
            .unwrap_or_default()
    }

    fn counters(&self) -> LinkCounters {
        // Counters stay readable after the reader stopped: they say what happened.
        self.shared
            .state
            .lock()
            .map(|s| s.counters)
            .unwrap_or_default()
    }
}

/// Opens the port; the error names it.
fn open_port(path: &Path, baud: u32, timeout: Duration) -> Result<Box<dyn SerialPort>, RigError> {
    let name = path.to_str().ok_or_else(|| {
        RigError::Invalid(format!(
            "array link {}: the path is not UTF-8",
            path.display()
        ))
    })?;
    let port = serialport::new(name, baud)
        .timeout(timeout)
        .open()
        .map_err(|e| RigError::Device {
            device: format!("array link {name}"),
            what: format!("cannot open at {baud} baud"),
            error: Box::new(e),
        })?;
    // Bytes queued before the open were not received now; stamping them now would lie about
    // when they were measured.
    port.clear(ClearBuffer::Input).ok();
    Ok(port)
}

/// The connection as the reader thread sees it.
enum Conn {
    Up(Box<dyn SerialPort>),
    Down {
        since: Timestamp,
        attempt: u32,
        next_try: Timestamp,
    },
}

/// The background reader: owns the port and the line buffer.
struct Reader {
    path: PathBuf,
    baud: u32,
    framing: Framing,
    options: SerialArrayOptions,
    clock: Arc<dyn Clock>,
    shared: Arc<Shared>,
    /// The line so far.
    buf: Vec<u8>,
    /// Inside an over-long line: drop bytes until the next newline.
    skipping: bool,
    last_seq: Option<u32>,
    next_csv_seq: u32,
}

impl Reader {
    fn run(mut self, port: Box<dyn SerialPort>) {
        let mut conn = Conn::Up(port);
        let mut chunk = [0u8; 1024];
        while !self.shared.stop.load(Ordering::Relaxed) {
            conn = match conn {
                Conn::Up(mut port) => match port.read(&mut chunk) {
                    Ok(0) => self.disconnected("end of file"),
                    Ok(n) => {
                        // Stamp on receipt: every line completed by these bytes arrived now.
                        let now = self.clock.now();
                        if !self.feed(chunk.get(..n).unwrap_or_default(), now) {
                            return;
                        }
                        Conn::Up(port)
                    }
                    Err(e) if e.kind() == ErrorKind::TimedOut => {
                        // A quiet port may be one whose device node is gone (rfcomm released);
                        // the open descriptor alone would not say so.
                        if self.path.exists() {
                            Conn::Up(port)
                        } else {
                            self.disconnected("the device path disappeared")
                        }
                    }
                    Err(e) if e.kind() == ErrorKind::Interrupted => Conn::Up(port),
                    Err(e) => self.disconnected(&format!("read error: {e}")),
                },
                Conn::Down {
                    since,
                    attempt,
                    next_try,
                } => self.reconnect(since, attempt, next_try),
            };
        }
    }

    /// Records the drop; the port was closed by dropping it.
    fn disconnected(&mut self, reason: &str) -> Conn {
        let now = self.clock.now();
        let cut = !self.buf.is_empty() || self.skipping;
        self.buf.clear();
        self.skipping = false;
        if let Ok(mut s) = self.shared.state.lock() {
            if cut {
                // The line the drop cut off.
                s.counters.garbage += 1;
            }
            s.counters.disconnects += 1;
            s.connected = false;
            s.events.push(LinkEvent::Disconnected {
                at: now,
                reason: format!("{}: {reason}", self.path.display()),
            });
        }
        Conn::Down {
            since: now,
            attempt: 0,
            next_try: now.plus_ns(duration_ns(self.options.backoff.delay(0))),
        }
    }

    /// Waits (in slices, to see a stop) for the next attempt, then tries to open the port.
    fn reconnect(&mut self, since: Timestamp, attempt: u32, next_try: Timestamp) -> Conn {
        let now = self.clock.now();
        if now < next_try {
            self.clock
                .sleep_until(next_try.min(now.plus_ns(WAIT_SLICE_NS)));
            return Conn::Down {
                since,
                attempt,
                next_try,
            };
        }
        match open_port(&self.path, self.baud, self.options.read_timeout) {
            Ok(port) => {
                let at = self.clock.now();
                if let Ok(mut s) = self.shared.state.lock() {
                    s.counters.reconnects += 1;
                    s.connected = true;
                    s.events.push(LinkEvent::Reconnected {
                        at,
                        down_s: at.seconds_since(since),
                    });
                }
                Conn::Up(port)
            }
            Err(_) => {
                // Still away; the Disconnected event already said why.
                let attempt = attempt.saturating_add(1);
                Conn::Down {
                    since,
                    attempt,
                    next_try: now.plus_ns(duration_ns(self.options.backoff.delay(attempt))),
                }
            }
        }
    }

    /// Splits `bytes` into lines and handles each; false if the shared state is gone.
    fn feed(&mut self, bytes: &[u8], now: Timestamp) -> bool {
        // One lock per read, not per line; the Arc is cloned so `self` stays free to borrow.
        let shared = Arc::clone(&self.shared);
        let Ok(mut s) = shared.state.lock() else {
            return false;
        };
        for &b in bytes {
            if b == b'\n' {
                if self.skipping {
                    self.skipping = false;
                    s.counters.garbage += 1;
                } else {
                    let line = std::mem::take(&mut self.buf);
                    self.line(&mut s, &line, now);
                    self.buf = line;
                }
                self.buf.clear();
            } else if self.skipping {
                // Inside an over-long line.
            } else if self.buf.len() >= self.options.max_line {
                self.skipping = true;
                self.buf.clear();
            } else {
                self.buf.push(b);
            }
        }
        true
    }

    fn line(&mut self, s: &mut State, line: &[u8], now: Timestamp) {
        let parsed = match line::parse_line(self.framing, line) {
            Ok(p) => p,
            Err(LineError::Empty) => return,
            Err(e) => {
                let c = &mut s.counters;
                match e {
                    LineError::BadChecksum { .. } => c.bad_checksum += 1,
                    LineError::NonFinite { .. } => c.non_finite += 1,
                    LineError::WrongArrayId { .. } => c.wrong_id += 1,
                    _ => c.garbage += 1,
                }
                s.last_error = Some(e);
                return;
            }
        };
        let seq = match parsed.seq {
            Some(seq) => {
                self.track(&mut s.counters, seq);
                seq
            }
            None => {
                let seq = self.next_csv_seq;
                self.next_csv_seq = seq.wrapping_add(1);
                seq
            }
        };
        if s.queue.len() >= self.options.queue_limit {
            s.queue.pop_front();
            s.counters.overflow += 1;
        }
        s.queue.push_back(Sample {
            array_id: parsed.array_id,
            seq,
            stamp: now,
            values: parsed.values,
        });
        s.counters.received += 1;
    }

    /// Counts jumps in the firmware's sequence numbers (which wrap at `u32::MAX`).
    fn track(&mut self, c: &mut LinkCounters, seq: u32) {
        if let Some(last) = self.last_seq {
            let step = seq.wrapping_sub(last);
            if step == 1 {
                // In order.
            } else if step == 0 || step > u32::MAX / 2 {
                c.seq_resets += 1;
            } else {
                c.seq_gaps += 1;
                c.missing += u64::from(step - 1);
            }
        }
        self.last_seq = Some(seq);
    }
}

fn duration_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_its_cap() {
        let b = Backoff::default();
        let ms: Vec<u128> = (0..8).map(|a| b.delay(a).as_millis()).collect();
        assert_eq!(ms, [200, 400, 800, 1600, 3200, 5000, 5000, 5000]);
        assert_eq!(b.delay(200), Duration::from_secs(5), "no overflow");
    }

    #[test]
    fn a_missing_port_fails_at_open_naming_it() {
        let e = SerialArrayLink::open(
            "/nonexistent/rfcomm9",
            115_200,
            Framing::Scn { array_id: 1 },
            SerialArrayOptions::default(),
            Arc::new(crate::clock::SystemClock),
        );
        match e {
            Err(e @ RigError::Device { .. }) => {
                assert!(e.to_string().contains("/nonexistent/rfcomm9"), "{e}")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn bad_options_are_refused() {
        let options = SerialArrayOptions {
            read_timeout: Duration::ZERO,
            ..SerialArrayOptions::default()
        };
        let e = SerialArrayLink::open(
            "/dev/null",
            9_600,
            Framing::Csv { array_id: 1 },
            options,
            Arc::new(crate::clock::SystemClock),
        );
        assert!(matches!(e, Err(RigError::Invalid(m)) if m.contains("read_timeout")));
    }
}
