//! The real exhaust fan (DESIGN section 4): a relay on a GPIO line ([`GpioFan`], e.g. a Raspberry
//! Pi 5 through the GPIO character device) or a relay board on a serial port
//! ([`SerialRelayFan`]) that takes `FAN 1` / `FAN 0` lines and answers `OK`.
//!
//! Both start with the fan off and report the state they last switched to successfully. What
//! state is safe on a stop is the run engine's decision, not the backend's.

use crate::clock::Clock;
use crate::{Fan, RigError};
use gpiocdev::line::Value;
use serialport::{ClearBuffer, SerialPort};
use std::io::{ErrorKind, Read, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// Which level of the GPIO line runs the fan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Polarity {
    /// A high line switches the relay on.
    ActiveHigh,
    /// A low line switches the relay on (most opto-isolated relay boards).
    ActiveLow,
}

/// A fan relay on one GPIO output line, held for as long as this value lives.
#[derive(Debug)]
pub struct GpioFan {
    request: gpiocdev::Request,
    chip: PathBuf,
    offset: u32,
    on: bool,
}

impl GpioFan {
    /// Requests line `offset` of `chip` (e.g. `/dev/gpiochip0`) as an output, fan off. The
    /// polarity is given to the kernel, so "on" means the active level either way.
    pub fn open(
        chip: impl Into<PathBuf>,
        offset: u32,
        polarity: Polarity,
    ) -> Result<Self, RigError> {
        let chip = chip.into();
        let mut builder = gpiocdev::Request::builder();
        builder
            .on_chip(chip.clone())
            .with_consumer("scensory-fan")
            .with_line(offset);
        match polarity {
            Polarity::ActiveHigh => builder.as_active_high(),
            Polarity::ActiveLow => builder.as_active_low(),
        };
        let request =
            builder
                .as_output(Value::Inactive)
                .request()
                .map_err(|e| RigError::Device {
                    device: format!("fan on {} line {offset}", chip.display()),
                    what: "cannot request it as an output".into(),
                    error: Box::new(e),
                })?;
        Ok(Self {
            request,
            chip,
            offset,
            on: false,
        })
    }
}

impl Fan for GpioFan {
    fn set(&mut self, on: bool) -> Result<(), RigError> {
        let value = if on { Value::Active } else { Value::Inactive };
        self.request
            .set_value(self.offset, value)
            .map_err(|e| RigError::Device {
                device: format!("fan on {} line {}", self.chip.display(), self.offset),
                what: format!("cannot switch it {}", if on { "on" } else { "off" }),
                error: Box::new(e),
            })?;
        self.on = on;
        Ok(())
    }

    fn is_on(&self) -> bool {
        self.on
    }
}

/// A fan relay board on a serial port: `FAN 1\n` / `FAN 0\n`, each acknowledged by an `OK`
/// line within a timeout.
pub struct SerialRelayFan {
    port: Box<dyn SerialPort>,
    name: String,
    ack_timeout: Duration,
    clock: Arc<dyn Clock>,
    on: bool,
}

impl std::fmt::Debug for SerialRelayFan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialRelayFan")
            .field("port", &self.name)
            .field("on", &self.on)
            .finish_non_exhaustive()
    }
}

/// How long one read waits: short, so the acknowledgement deadline is kept on the clock.
const READ_SLICE: Duration = Duration::from_millis(20);

/// The longest answer line kept; a relay that babbles without newlines is a fault.
const MAX_ANSWER: usize = 128;

impl SerialRelayFan {
    /// Opens the relay's port at `path` and `baud`. The fan is assumed off until the first
    /// acknowledged switch (call `set(false)` to make sure). `clock` (a wall clock) times the
    /// acknowledgement.
    pub fn open(
        path: impl Into<PathBuf>,
        baud: u32,
        ack_timeout: Duration,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, RigError> {
        let path = path.into();
        let name = path
            .to_str()
            .ok_or_else(|| {
                RigError::Invalid(format!(
                    "fan relay {}: the path is not UTF-8",
                    path.display()
                ))
            })?
            .to_string();
        let port = serialport::new(&name, baud)
            .timeout(READ_SLICE)
            .open()
            .map_err(|e| RigError::Device {
                device: format!("fan relay {name}"),
                what: format!("cannot open at {baud} baud"),
                error: Box::new(e),
            })?;
        Ok(Self {
            port,
            name,
            ack_timeout,
            clock,
            on: false,
        })
    }

    /// The port's path.
    pub fn port(&self) -> &str {
        &self.name
    }

    /// Sends `command` and waits for `OK`.
    fn command(&mut self, command: &str) -> Result<(), RigError> {
        let fault = |what: String| RigError::Fault(format!("fan relay {}: {what}", self.name));
        // An old answer (from a command that timed out) must not acknowledge this one.
        self.port.clear(ClearBuffer::Input).ok();
        self.port
            .write_all(format!("{command}\n").as_bytes())
            .and_then(|()| self.port.flush())
            .map_err(|e| fault(format!("cannot send `{command}`: {e}")))?;
        let deadline = self.clock.now().plus_s(self.ack_timeout.as_secs_f64());
        let mut line = Vec::new();
        let mut byte = [0u8; 64];
        loop {
            match self.port.read(&mut byte) {
                Ok(0) => return Err(fault(format!("the port closed after `{command}`"))),
                Ok(n) => {
                    for &b in byte.get(..n).unwrap_or_default() {
                        if b != b'\n' {
                            line.push(b);
                            if line.len() > MAX_ANSWER {
                                return Err(fault(format!(
                                    "answered `{command}` with {MAX_ANSWER}+ bytes and no newline"
                                )));
                            }
                            continue;
                        }
                        let text = String::from_utf8_lossy(&line).trim().to_string();
                        line.clear();
                        match text.as_str() {
                            "OK" => return Ok(()),
                            // Blank lines, and our own command from a relay that echoes.
                            "" => {}
                            t if t == command => {}
                            t => {
                                return Err(fault(format!("answered `{command}` with `{t}`")));
                            }
                        }
                    }
                }
                Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::Interrupted) => {}
                Err(e) => return Err(fault(format!("read error after `{command}`: {e}"))),
            }
            if self.clock.now() >= deadline {
                return Err(fault(format!(
                    "no `OK` within {:.1} s after `{command}`",
                    self.ack_timeout.as_secs_f64()
                )));
            }
        }
    }
}

impl Fan for SerialRelayFan {
    /// Switches the relay. Without an acknowledgement the state is unknown: it is reported as
    /// the last acknowledged one, and the error says what happened.
    fn set(&mut self, on: bool) -> Result<(), RigError> {
        self.command(if on { "FAN 1" } else { "FAN 0" })?;
        self.on = on;
        Ok(())
    }

    fn is_on(&self) -> bool {
        self.on
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_gpio_chip_is_named() {
        match GpioFan::open("/nonexistent/gpiochip7", 17, Polarity::ActiveLow) {
            Err(e @ RigError::Device { .. }) => {
                assert!(
                    e.to_string().contains("/nonexistent/gpiochip7 line 17"),
                    "{e}"
                )
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_missing_relay_port_is_named() {
        let clock = Arc::new(crate::clock::SystemClock);
        match SerialRelayFan::open("/nonexistent/ttyUSB3", 9_600, Duration::from_secs(1), clock) {
            Err(e @ RigError::Device { .. }) => {
                assert!(e.to_string().contains("/nonexistent/ttyUSB3"), "{e}")
            }
            other => panic!("{other:?}"),
        }
    }
}
