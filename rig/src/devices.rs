//! The seams themselves: the [`Arm`], [`ArrayLink`], [`Fan`] and [`Operator`] traits with
//! their written contract, what they exchange ([`Sample`], [`ArmState`], [`LoadRequest`],
//! [`LinkEvent`], [`LinkCounters`]), and the [`Devices`] bundle the run engine is driven with.

use crate::RigError;
use scensory_arm::Joints;
use scensory_labeling::Timestamp;

/// One sample of one array: the nine channels in DESIGN section 3's order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Array id.
    pub array_id: u8,
    /// The firmware's sequence number (gaps mean lost samples).
    pub seq: u32,
    /// When the host received it.
    pub stamp: Timestamp,
    /// `mq3, mq7, mq135, mq136, mq138, tgs2602, hcho, humidity, temperature`.
    pub values: [f64; 9],
}

/// The arm's measured joint state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    /// When it was read.
    pub stamp: Timestamp,
    /// Joint positions (rad), in `scensory_arm::JOINT_NAMES` order.
    pub positions: Joints,
    /// Joint velocities (rad/s).
    pub velocities: [f64; 5],
    /// Whether a move is in progress.
    pub moving: bool,
    /// Whether the servos hold torque.
    pub torque: bool,
}

/// What the operator is asked to mount.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadRequest {
    /// Trial id (for the prompt and the record).
    pub trial_id: String,
    /// Species id (DESIGN section 3), e.g. `p513`.
    pub species: String,
    /// The physical sample (plate) id.
    pub sample_id: String,
    /// Culture age (days), if known.
    pub culture_age_days: Option<f64>,
}

/// A WidowX-style arm driven by time-based joint moves.
pub trait Arm {
    /// Starts a move to `target` that takes `duration_s`, accelerating for `accel_s` at each end
    /// (the servos' time-based profile); returns at once.
    fn move_to(&mut self, target: Joints, duration_s: f64, accel_s: f64) -> Result<(), RigError>;

    /// Reads the joint state.
    fn state(&mut self) -> Result<ArmState, RigError>;

    /// Holds (`true`) or releases (`false`) torque. Releasing is refused anywhere but the sleep
    /// pose, where the arm rests on its own.
    fn set_torque(&mut self, on: bool) -> Result<(), RigError>;
}

/// Something that happened to a link's connection, for the engine to record as a gap.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkEvent {
    /// The device went away (a read error, end of file, the device path vanishing).
    Disconnected {
        /// When the link noticed.
        at: Timestamp,
        /// What it saw, naming the port.
        reason: String,
    },
    /// The device is back and samples flow again.
    Reconnected {
        /// When the port was open again.
        at: Timestamp,
        /// How long it was away (s), from the matching [`LinkEvent::Disconnected`].
        down_s: f64,
    },
}

/// What a link has seen since it was opened. Bad lines are counted here, never fatal.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Samples accepted and queued.
    pub received: u64,
    /// Lines that were not the protocol at all: noise, fragments, wrong field counts, bad
    /// numbers, over-long lines, a partial line cut by a disconnect.
    pub garbage: u64,
    /// Sentences whose checksum did not match.
    pub bad_checksum: u64,
    /// Lines with a NaN or infinite channel (dropped).
    pub non_finite: u64,
    /// Sentences from another array id (dropped).
    pub wrong_id: u64,
    /// Forward jumps in the sequence number.
    pub seq_gaps: u64,
    /// Samples missing in those jumps (including any lost while disconnected).
    pub missing: u64,
    /// Backward jumps in the sequence number (the firmware restarted).
    pub seq_resets: u64,
    /// Samples thrown away because nobody drained the queue (see
    /// [`crate::SerialArrayOptions::queue_limit`]).
    pub overflow: u64,
    /// Times the device went away.
    pub disconnects: u64,
    /// Times it came back.
    pub reconnects: u64,
}

/// One sensor array's stream.
pub trait ArrayLink {
    /// The array's id.
    fn array_id(&self) -> u8;

    /// Every sample received since the last call, oldest first.
    fn poll(&mut self) -> Result<Vec<Sample>, RigError>;

    /// Connection events since the last call, oldest first. Links that cannot drop (the twin)
    /// have none.
    fn take_events(&mut self) -> Vec<LinkEvent> {
        Vec::new()
    }

    /// What the link has counted so far (zeros for links that count nothing).
    fn counters(&self) -> LinkCounters {
        LinkCounters::default()
    }
}

/// The exhaust fan.
pub trait Fan {
    /// Switches the fan on or off.
    fn set(&mut self, on: bool) -> Result<(), RigError>;

    /// Whether it is on.
    fn is_on(&self) -> bool;
}

/// Whoever mounts and removes the sample: a person at a prompt on the real rig, a simulated
/// operator in the twin. The dish is in the box only between [`Operator::load`] and
/// [`Operator::unload`].
pub trait Operator {
    /// Mounts the requested sample, uncovered, on the arm's dish holder and closes the box.
    fn load(&mut self, request: &LoadRequest) -> Result<(), RigError>;

    /// Removes (or covers) the sample and closes the box.
    fn unload(&mut self) -> Result<(), RigError>;
}

/// The real rig's operator: a person. The engine reports each load and unload prompt through
/// its progress callback before it calls the operator, and the front end shows the prompt and
/// waits for the person to confirm (or, unattended, does not wait); by the time these are
/// called the person has done it.
#[derive(Debug, Clone, Copy, Default)]
pub struct PromptedOperator;

impl Operator for PromptedOperator {
    fn load(&mut self, _request: &LoadRequest) -> Result<(), RigError> {
        Ok(())
    }

    fn unload(&mut self) -> Result<(), RigError> {
        Ok(())
    }
}

/// The rig's devices, as the engine sees them.
pub struct Devices {
    /// The arm.
    pub arm: Box<dyn Arm>,
    /// One link per array, in rig order.
    pub arrays: Vec<Box<dyn ArrayLink>>,
    /// The exhaust fan.
    pub fan: Box<dyn Fan>,
    /// Whoever mounts the samples.
    pub operator: Box<dyn Operator>,
}

impl std::fmt::Debug for Devices {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Devices")
            .field("arrays", &self.arrays.len())
            .finish_non_exhaustive()
    }
}
