//! The twin behind the rig seams: determinism, the arm following `scensory_arm`'s motion timing,
//! the operator mounting and removing the culture, the fan, and refusals.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use scensory_arm::{Joints, Move, NamedPose, Planner, Rig};
use scensory_labeling::Timestamp;
use scensory_rig::clock::{Clock, SimClock};
use scensory_rig::{Arm, ArrayLink, Fan, LoadRequest, Operator, RigError, Sample};
use scensory_sim::{ProbePoint, ProbeScript, SimConfig, SimRig};

fn rig() -> Rig {
    Rig::from_toml(include_str!("../../examples/rig.toml")).unwrap()
}

const START: Timestamp = Timestamp::from_ns(1_765_000_000_000_000_000);

fn request(species: &str) -> LoadRequest {
    LoadRequest {
        trial_id: "d0-t000".into(),
        species: species.into(),
        sample_id: "plate-1".into(),
        culture_age_days: Some(7.0),
    }
}

/// A short trial through the seams: purge, baseline, load, two waypoints, unload. Returns every
/// sample of every array.
fn trial(seed: u64) -> Vec<Sample> {
    let rig = rig();
    let clock = SimClock::new(START);
    let sim = SimRig::new(&rig, SimConfig::default(), seed, clock.clone()).unwrap();
    let (mut arm, mut fan, mut op) = (sim.arm(), sim.fan(), sim.operator());
    let mut links = sim.arrays().unwrap();
    let mut planner = Planner::new(&rig).unwrap();
    let mut samples = Vec::new();
    let mut wait = |s: f64, links: &mut Vec<_>| {
        clock.sleep_until(clock.now().plus_s(s));
        for l in links.iter_mut() {
            let l: &mut scensory_sim::SimArrayLink = l;
            samples.extend(l.poll().unwrap());
        }
    };
    fan.set(true).unwrap();
    wait(60.0, &mut links);
    fan.set(false).unwrap();
    wait(20.0, &mut links);
    op.load(&request("p513")).unwrap();
    let mut at = rig.park.joints;
    for p in [[0.95, 0.55, 0.25], [0.75, 0.3, 0.25]] {
        let q = planner.reach(p, &at).unwrap();
        let mv = planner.timed(at, q).unwrap();
        arm.move_to(q, mv.duration_s, mv.accel_s).unwrap();
        wait(mv.duration_s + 10.0, &mut links);
        at = q;
    }
    let back = planner.timed(at, rig.park.joints).unwrap();
    arm.move_to(rig.park.joints, back.duration_s, back.accel_s)
        .unwrap();
    wait(back.duration_s, &mut links);
    op.unload().unwrap();
    wait(5.0, &mut links);
    samples
}

#[test]
fn one_seed_gives_bit_identical_samples_and_another_seed_differs() {
    let (a, b, c) = (trial(42), trial(42), trial(43));
    assert!(!a.is_empty());
    assert_eq!(a.len(), b.len());
    let bits = |s: &[Sample]| -> Vec<(u8, u32, u64, [u64; 9])> {
        s.iter()
            .map(|x| {
                (
                    x.array_id,
                    x.seq,
                    x.stamp.as_ns(),
                    x.values.map(f64::to_bits),
                )
            })
            .collect()
    };
    assert_eq!(bits(&a), bits(&b), "same seed, same bits");
    assert_eq!(a.len(), c.len(), "the schedule does not depend on the seed");
    let differing = a
        .iter()
        .zip(&c)
        .filter(|(x, y)| x.values.map(f64::to_bits) != y.values.map(f64::to_bits))
        .count();
    assert!(
        differing > a.len() / 2,
        "another seed, other samples ({differing} of {})",
        a.len()
    );
}

#[test]
fn probe_scripts_are_deterministic_too() {
    let script = |seed| ProbeScript {
        seed,
        species: Some("b_adusta".into()),
        sample_id: "p".into(),
        purge_s: 20.0,
        baseline_s: 5.0,
        speed_m_s: 0.2,
        points: vec![ProbePoint {
            at: [0.9, 0.4, 0.3],
            dwell_s: 10.0,
        }],
        sim: SimConfig::default(),
    };
    let run = |seed| {
        script(seed)
            .collect(&rig())
            .unwrap()
            .iter()
            .map(|r| r.values.map(f64::to_bits))
            .collect::<Vec<_>>()
    };
    assert_eq!(run(1), run(1));
    assert_ne!(run(1), run(2));
}

#[test]
fn arrays_stream_at_10_hz_with_sequence_numbers_and_stamps() {
    let clock = SimClock::new(START);
    let sim = SimRig::new(&rig(), SimConfig::default(), 1, clock.clone()).unwrap();
    let mut links = sim.arrays().unwrap();
    assert_eq!(
        links.iter().map(|l| l.array_id()).collect::<Vec<_>>(),
        [0, 1, 2, 3, 4, 5]
    );
    clock.advance_s(3.0);
    let s = links[2].poll().unwrap();
    assert_eq!(s.len(), 30);
    assert!(s.windows(2).all(|w| w[1].seq == w[0].seq + 1));
    assert!(
        s.windows(2)
            .all(|w| w[1].stamp.as_ns() - w[0].stamp.as_ns() == 100_000_000)
    );
    assert_eq!(s.last().unwrap().stamp, clock.now());
    assert!(links[2].poll().unwrap().is_empty(), "drained");
    assert!(
        s.iter()
            .all(|x| x.array_id == 2 && x.values.iter().all(|v| v.is_finite()))
    );
}

#[test]
fn the_arm_follows_the_servo_profile_and_carries_the_dish() {
    let rig = rig();
    let clock = SimClock::new(START);
    let sim = SimRig::new(&rig, SimConfig::default(), 1, clock.clone()).unwrap();
    let mut arm = sim.arm();
    let mut planner = Planner::new(&rig).unwrap();
    let park = rig.park.joints;
    let q = planner.reach([0.95, 0.55, 0.25], &park).unwrap();
    let mv = planner.timed(park, q).unwrap();
    arm.move_to(q, mv.duration_s, mv.accel_s).unwrap();
    // Midway the joints are where the time-based trapezoid puts them.
    clock.advance_s(mv.duration_s / 2.0);
    let s = arm.state().unwrap();
    let elapsed = s.stamp.seconds_since(START);
    let expect = Move::plan(park, q, planner.limits())
        .unwrap()
        .joints_at(elapsed);
    assert!(s.moving && s.positions.max_abs_diff(&expect) < 1e-9);
    assert!(s.velocities.iter().any(|v| v.abs() > 0.01));
    clock.advance_s(mv.duration_s);
    let s = arm.state().unwrap();
    assert!(!s.moving && s.positions.max_abs_diff(&q) < 1e-12);
    // No dish until the operator loads one; then it sits where forward kinematics says.
    assert_eq!(sim.with_world(|w| w.dish_position()).unwrap(), None);
    sim.operator().load(&request("t508")).unwrap();
    let dish = sim.with_world(|w| w.dish_position()).unwrap().unwrap();
    let (fk, _) = planner.dish_in_bed(&q).unwrap();
    assert!(
        dish.iter().zip(fk).all(|(a, b)| (a - b).abs() < 1e-9),
        "{dish:?} vs {fk:?}"
    );
    sim.operator().unload().unwrap();
    assert_eq!(sim.with_world(|w| w.dish_position()).unwrap(), None);
}

#[test]
fn unsafe_and_invalid_commands_are_refused() {
    let rig = rig();
    let clock = SimClock::new(START);
    let sim = SimRig::new(&rig, SimConfig::default(), 1, clock.clone()).unwrap();
    let (mut arm, mut op, mut fan) = (sim.arm(), sim.operator(), sim.fan());
    // Torque off only at rest in the sleep pose.
    let home = NamedPose::Home.joints();
    arm.move_to(home, 3.0, 0.5).unwrap();
    clock.advance_s(4.0);
    assert!(matches!(arm.set_torque(false), Err(RigError::Unsafe(_))));
    arm.move_to(NamedPose::Sleep.joints(), 3.0, 0.5).unwrap();
    clock.advance_s(1.0);
    assert!(
        matches!(arm.set_torque(false), Err(RigError::Unsafe(_))),
        "still moving"
    );
    clock.advance_s(3.0);
    arm.set_torque(false).unwrap();
    assert!(matches!(
        arm.move_to(home, 3.0, 0.5),
        Err(RigError::Unsafe(_))
    ));
    arm.set_torque(true).unwrap();
    // Targets beyond the joint limits and bad timings.
    let wild = Joints([0.0, 3.0, 0.0, 0.0, 0.0]);
    assert!(matches!(
        arm.move_to(wild, 3.0, 0.5),
        Err(RigError::Invalid(_))
    ));
    assert!(matches!(
        arm.move_to(home, f64::NAN, 0.5),
        Err(RigError::Invalid(_))
    ));
    // The operator: unknown species, double load, unload without a sample.
    let e = op.load(&request("p_notatum")).unwrap_err();
    assert!(e.to_string().contains("p_notatum"), "{e}");
    assert!(matches!(op.unload(), Err(RigError::Invalid(_))));
    op.load(&request("x510")).unwrap();
    assert!(matches!(
        op.load(&request("x510")),
        Err(RigError::Invalid(_))
    ));
    fan.set(true).unwrap();
    assert!(fan.is_on());
    assert!(sim.with_world(|w| w.fan_on()).unwrap());
}

/// FNV-1a over the bits of every value of the example probe script (`examples/probe.toml`).
/// It pins the simulator's output across platforms and dependency updates (libm, ChaCha): a
/// change here is a change to every simulated dataset. If a model change is intended, replace
/// the constant with the value the failure prints, and say so in the commit.
const GOLDEN: u64 = 0x485c_bf8d_5937_c7a9;

#[test]
fn the_example_probe_is_bit_stable() {
    let script = ProbeScript::from_toml(include_str!("../../examples/probe.toml")).unwrap();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for r in script.collect(&rig()).unwrap() {
        for v in r.values {
            for b in v.to_bits().to_le_bytes() {
                h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3);
            }
        }
    }
    assert_eq!(h, GOLDEN, "simulator output changed: new hash {h:#018x}");
}
