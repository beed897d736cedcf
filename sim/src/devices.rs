//! The twin's devices: [`SimRig`] owns one [`World`] and hands out an arm, one link per array,
//! a fan and an operator that implement the rig seams of `scensory-rig`, all sharing it and a
//! [`SimClock`]. Every call first steps the physics up to the clock's time, then acts, so a
//! command lands at the simulated instant it was given; nothing advances the clock but the
//! caller's waiting.

use crate::Result;
use crate::config::SimConfig;
use crate::world::World;
use scensory_arm::{Joints, Rig};
use scensory_rig::{
    Arm, ArmState, ArrayLink, Clock, Fan, LoadRequest, Operator, RigError, Sample, SimClock,
};
use std::sync::{Arc, Mutex};

/// The twin: one shared world and clock.
#[derive(Debug, Clone)]
pub struct SimRig {
    world: Arc<Mutex<World>>,
    clock: SimClock,
}

impl SimRig {
    /// The twin of `rig` under `config` and `seed`, starting at the clock's time.
    pub fn new(rig: &Rig, config: SimConfig, seed: u64, clock: SimClock) -> Result<Self> {
        let world = World::new(rig, config, seed, clock.now())?;
        Ok(Self {
            world: Arc::new(Mutex::new(world)),
            clock,
        })
    }

    /// The shared clock.
    pub fn clock(&self) -> SimClock {
        self.clock.clone()
    }

    /// Runs `f` on the world after stepping it to the clock's time.
    pub fn with_world<R>(&self, f: impl FnOnce(&mut World) -> R) -> Result<R, RigError> {
        let mut w = self
            .world
            .lock()
            .map_err(|_| RigError::Fault("simulator state poisoned by an earlier panic".into()))?;
        w.advance_to(self.clock.now());
        Ok(f(&mut w))
    }

    /// The arm.
    pub fn arm(&self) -> SimArm {
        SimArm(self.clone())
    }

    /// One link per array, in rig order.
    pub fn arrays(&self) -> Result<Vec<SimArrayLink>, RigError> {
        let ids = self.with_world(|w| w.array_ids().to_vec())?;
        Ok(ids
            .into_iter()
            .enumerate()
            .map(|(index, id)| SimArrayLink {
                rig: self.clone(),
                index,
                id,
            })
            .collect())
    }

    /// The fan.
    pub fn fan(&self) -> SimFan {
        SimFan {
            rig: self.clone(),
            on: false,
        }
    }

    /// The simulated operator.
    pub fn operator(&self) -> SimOperator {
        SimOperator(self.clone())
    }
}

/// The simulated arm: follows `scensory_arm`'s time-based trapezoid exactly.
#[derive(Debug, Clone)]
pub struct SimArm(SimRig);

impl Arm for SimArm {
    fn move_to(&mut self, target: Joints, duration_s: f64, accel_s: f64) -> Result<(), RigError> {
        self.0
            .with_world(|w| w.arm_move(target, duration_s, accel_s))?
    }

    fn state(&mut self) -> Result<ArmState, RigError> {
        self.0.with_world(|w| w.arm_state())
    }

    fn set_torque(&mut self, on: bool) -> Result<(), RigError> {
        self.0.with_world(|w| w.arm_torque(on))?
    }
}

/// One simulated array's stream.
#[derive(Debug, Clone)]
pub struct SimArrayLink {
    rig: SimRig,
    index: usize,
    id: u8,
}

impl ArrayLink for SimArrayLink {
    fn array_id(&self) -> u8 {
        self.id
    }

    fn poll(&mut self) -> Result<Vec<Sample>, RigError> {
        let i = self.index;
        self.rig.with_world(|w| w.drain(i))
    }
}

/// The simulated fan.
#[derive(Debug, Clone)]
pub struct SimFan {
    rig: SimRig,
    on: bool,
}

impl Fan for SimFan {
    fn set(&mut self, on: bool) -> Result<(), RigError> {
        self.rig.with_world(|w| w.set_fan(on))?;
        self.on = on;
        Ok(())
    }

    fn is_on(&self) -> bool {
        self.on
    }
}

/// The simulated operator: opens the box, mounts or removes the culture, closes it.
#[derive(Debug, Clone)]
pub struct SimOperator(SimRig);

impl Operator for SimOperator {
    fn load(&mut self, request: &LoadRequest) -> Result<(), RigError> {
        self.0.with_world(|w| w.load(request))?
    }

    fn unload(&mut self) -> Result<(), RigError> {
        self.0.with_world(|w| w.unload())?
    }
}
