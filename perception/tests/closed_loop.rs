//! The controller closed around the mobile twin with an oracle for eyes: observations give the
//! true direction bin and distance whenever the array is within reach of the plume, so what is
//! tested is the loop itself (patrol, candidate, verification, approach, confirmation,
//! recovery), not any model. The room is the shipped example.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_labeling::{ArrayPose, DirectionBin, Timestamp, Vec3};
use scensory_perception::controller::{Body, Controller, ControllerConfig, Outcome};
use scensory_perception::evidence::Observation;
use scensory_rig::ArrayLink;
use scensory_sim::{Room, RoomWorld};
use std::path::Path;

fn room() -> Room {
    Room::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/room-lab.toml")).unwrap()
}

/// What a perfect model would say from the array's pose: the true bin and distance within 1.5
/// m of the source, and beyond it (or when `smells` is false) a call the thresholds reject, as
/// a model in clean air gives (an update comes every sample either way; only a dead link
/// gives none).
fn oracle(world: &RoomWorld, smells: bool) -> Observation {
    let nothing = Observation {
        species_probability: 0.1,
        direction: [0.25; 4],
        distance_m: 1.0,
        gas_excess_v: 0.0,
    };
    if !smells {
        return nothing;
    }
    sensed(world).unwrap_or(nothing)
}

fn sensed(world: &RoomWorld) -> Option<Observation> {
    let (p, h) = world.array_pose();
    let s = world.source();
    let (dx, dy) = (s[0] - p[0], s[1] - p[1]);
    let d = dx.hypot(dy);
    if d > 1.5 {
        return None;
    }
    let array = ArrayPose::new(0, Vec3::from_array(p), h);
    let local = array.local_from_bed(Vec3::from_array(s));
    let bin = DirectionBin::from_local(local)?;
    let mut direction = [0.0; 4];
    direction[usize::from(bin.index())] = 1.0;
    Some(Observation {
        species_probability: 0.9,
        direction,
        distance_m: d,
        gas_excess_v: 1.0,
    })
}

/// Runs one episode for up to `max_s`; the oracle smells only while `sees(controller)` holds.
fn episode(
    at: [f64; 3],
    max_s: f64,
    mut sees: impl FnMut(&Controller) -> bool,
) -> (Option<Outcome>, f64, Controller) {
    episode_with(ControllerConfig::default(), at, max_s, |w, c| {
        oracle(w, sees(c))
    })
}

/// A controller with `config` in the shipped room (its evidence grid centred on the room),
/// patrolling the route (reversed with `reverse`), and the twin with a culture at `at` whose
/// odometry drifts by `seed`.
fn controller_in_room(
    mut config: ControllerConfig,
    at: [f64; 3],
    seed: u64,
    reverse: bool,
) -> (Controller, RoomWorld) {
    let room = room();
    let r = &room.robot;
    let body = Body {
        radius_m: r.radius_m,
        array_ahead_m: r.array_ahead_m,
        extend_m: r.extend_m,
    };
    let (lo, hi) = room.map.bounds();
    config.evidence.origin_m = Some([(lo[0] + hi[0]) / 2.0 - 6.0, (lo[1] + hi[1]) / 2.0 - 6.0]);
    let c = Controller::new(config, body, &room.map, room.patrol.clone(), reverse).unwrap();
    let w = RoomWorld::new(&room, "b_adusta", at, seed, Timestamp::from_ns(0)).unwrap();
    (c, w)
}

/// Runs one episode of a controller with `config` for up to `max_s`, each sample's observation
/// from `observe`.
fn episode_with(
    config: ControllerConfig,
    at: [f64; 3],
    max_s: f64,
    mut observe: impl FnMut(&RoomWorld, &Controller) -> Observation,
) -> (Option<Outcome>, f64, Controller) {
    let (mut c, mut w) = controller_in_room(config, at, 5, false);
    let mut outcome = None;
    for k in 1..=(max_s * 10.0) as u64 {
        let t = k as f64 * 0.1;
        w.advance_to(Timestamp::from_ns(k * 100_000_000));
        // One observation per 100 ms sample, as the perceiver gives them.
        let samples = w.poll().unwrap().len();
        let obs: Vec<Observation> = (0..samples).map(|_| observe(&w, &c)).collect();
        outcome = c.step(t, &mut w, &obs).unwrap();
        if outcome.is_some() {
            break;
        }
    }
    let (p, _) = w.array_pose();
    let s = w.source();
    (outcome, (p[0] - s[0]).hypot(p[1] - s[1]), c)
}

#[test]
fn with_perfect_eyes_the_loop_confirms_within_half_a_metre() {
    // Inside the patrol loop, 0.8 m from its far side.
    let (outcome, error, c) = episode([3.5, 2.8, 0.35], 400.0, |_| true);
    assert_eq!(outcome, Some(Outcome::Confirmed), "{:#?}", c.events());
    assert!(
        error < 0.5,
        "endpoint {error:.2} m from the source: {:#?}",
        c.events()
    );
    assert!(c.first_candidate_s().is_some());
    let phases: Vec<&str> = c.events().iter().map(|e| e.what.as_str()).collect();
    assert!(
        phases.iter().any(|w| w.starts_with("candidate")),
        "{phases:?}"
    );
    assert!(
        phases.iter().any(|w| w.starts_with("verified")),
        "{phases:?}"
    );
    assert!(
        phases.iter().any(|w| w.starts_with("confirmed")),
        "{phases:?}"
    );
}

#[test]
fn a_candidate_that_fades_during_verification_is_suppressed_and_the_patrol_resumes() {
    // The smell stops once verification starts: the verification adds no accepted
    // observation, fails, the spot is suppressed, and the base patrols again.
    let mut verified_once = false;
    let (outcome, _, c) = episode([3.5, 2.8, 0.35], 200.0, |c| {
        verified_once |= c.phase() == "verify";
        !verified_once
    });
    let events: Vec<&str> = c.events().iter().map(|e| e.what.as_str()).collect();
    assert!(outcome.is_none(), "{events:#?}");
    assert!(
        events.iter().any(|w| w.starts_with("candidate")),
        "{events:#?}"
    );
    assert!(
        events
            .iter()
            .any(|w| w.starts_with("verification failed")
                && w.ends_with("suppressed, patrol resumed")),
        "{events:#?}"
    );
    assert!(
        !events.iter().any(|w| w.starts_with("verified")),
        "{events:#?}"
    );
    // The spot stays suppressed: no later candidate lies within its radius.
    let first = c
        .events()
        .iter()
        .find(|e| e.what.starts_with("candidate"))
        .map(|e| e.what.clone());
    let later = events.iter().filter(|w| w.starts_with("candidate")).skip(1);
    for w in later {
        assert_ne!(Some(w.to_string()), first, "{events:#?}");
    }
}

/// The oracle's bin with what a testbed-trained model says of range: never beyond 0.45 m (its
/// band ends at 0.65 m), so evidence from further sits between the base and the source; the gas
/// falls with distance as the plume does.
fn short_sighted(world: &RoomWorld) -> Observation {
    let mut o = oracle(world, true);
    let (p, _) = world.array_pose();
    let s = world.source();
    let d = (s[0] - p[0]).hypot(s[1] - p[1]);
    o.distance_m = o.distance_m.min(0.45);
    o.gas_excess_v = 2.0 / (1.0 + 4.0 * d);
    o
}

fn refining() -> ControllerConfig {
    let mut config = ControllerConfig::default();
    config.confirm.refinements = 3;
    config
}

#[test]
fn refinement_approaches_a_confirmed_estimate_that_moved_and_ends_nearer() {
    // The source 0.9 m inside the patrol's far side: seen first from about a metre, where the
    // short-sighted range puts the evidence too near the base.
    let at = [3.0, 2.7, 0.35];
    let (plain, plain_error, p) = episode_with(ControllerConfig::default(), at, 400.0, |w, _| {
        short_sighted(w)
    });
    let (refined, error, c) = episode_with(refining(), at, 400.0, |w, _| short_sighted(w));
    assert_eq!(plain, Some(Outcome::Confirmed), "{:#?}", p.events());
    assert_eq!(refined, Some(Outcome::Confirmed), "{:#?}", c.events());
    let events: Vec<&str> = c.events().iter().map(|e| e.what.as_str()).collect();
    assert!(events.iter().any(|w| w.contains("refining")), "{events:#?}");
    assert!(
        error < 0.5 && error < plain_error - 0.1,
        "refined {error:.2} m against {plain_error:.2} m: {events:#?}"
    );
}

/// A refining episode whose observations come from `observe(world, refined)`, `refined` once
/// the first refinement started; with how far the array ended from where it first confirmed.
fn refining_episode(
    mut observe: impl FnMut(&RoomWorld, bool) -> Observation,
) -> (Option<Outcome>, Controller, f64) {
    let mut first_confirmed_at: Option<[f64; 2]> = None;
    let mut last = [f64::NAN; 2];
    let (outcome, _, c) = episode_with(refining(), [3.0, 2.7, 0.35], 400.0, |w, c| {
        let refined = c.events().iter().any(|e| e.what.contains("refining"));
        let (p, _) = w.array_pose();
        last = [p[0], p[1]];
        if !refined && c.phase() == "confirm" {
            first_confirmed_at = Some(last);
        }
        observe(w, refined)
    });
    let first = first_confirmed_at.expect("a first confirmation");
    (outcome, c, (last[0] - first[0]).hypot(last[1] - first[1]))
}

#[test]
fn a_refinement_where_the_gas_fell_goes_back_to_the_best_confirmation() {
    // The gas reads high until the first refinement starts, then low: that move went the wrong
    // way, so the array returns to where it first confirmed and the episode ends there.
    let (outcome, c, apart) = refining_episode(|w, refined| {
        let mut o = short_sighted(w);
        o.gas_excess_v = if refined { 0.5 } else { 2.0 };
        o
    });
    let events: Vec<&str> = c.events().iter().map(|e| e.what.as_str()).collect();
    assert_eq!(outcome, Some(Outcome::Confirmed), "{events:#?}");
    let refinements = events.iter().filter(|w| w.contains("refining")).count();
    assert_eq!(refinements, 2, "one forward, one back: {events:#?}");
    assert_eq!(
        events.last().copied(),
        Some("back at the best confirmation: array extended"),
        "{events:#?}"
    );
    assert!(apart < 0.15, "ended {apart:.2} m from it: {events:#?}");
}

#[test]
fn a_refinement_that_fails_to_confirm_goes_back_to_the_best_confirmation() {
    // The smell stops once the first refinement starts: its confirmation fails, but the
    // candidate was confirmed, so the array goes back there instead of giving it up.
    let (outcome, c, apart) = refining_episode(|w, refined| {
        if refined {
            oracle(w, false)
        } else {
            short_sighted(w)
        }
    });
    let events: Vec<&str> = c.events().iter().map(|e| e.what.as_str()).collect();
    assert_eq!(outcome, Some(Outcome::Confirmed), "{events:#?}");
    assert!(
        events
            .iter()
            .any(|w| w.starts_with("confirmation failed") && w.contains("while refining")),
        "{events:#?}"
    );
    assert!(
        !events.iter().any(|w| w.contains("suppressed")),
        "{events:#?}"
    );
    assert!(apart < 0.15, "ended {apart:.2} m from it: {events:#?}");
}

/// How far each candidate lay from the base (true pose) when it was taken, with perfect eyes
/// whose distance reaches 1.5 m, so evidence lands up to that far from the base.
fn candidate_ranges(config: ControllerConfig) -> Vec<f64> {
    let mut out = Vec::new();
    let mut seen = 0;
    episode_with(config, [3.5, 2.8, 0.35], 300.0, |w, c| {
        let p = w.true_pose();
        for e in &c.events()[seen..] {
            let Some(rest) = e.what.strip_prefix("candidate at (") else {
                continue;
            };
            let xy: Vec<f64> = rest
                .split(')')
                .next()
                .unwrap()
                .split(", ")
                .map(|v| v.parse().unwrap())
                .collect();
            out.push((xy[0] - p[0]).hypot(xy[1] - p[1]));
        }
        seen = c.events().len();
        oracle(w, true)
    });
    out
}

#[test]
fn a_peak_far_from_the_base_waits_for_the_patrol_to_come_near() {
    // Unbounded, the first candidate is taken about a metre and a half away; bounded at
    // 0.8 m, every candidate waits until the base is that near (true pose: its odometry,
    // which the rule reads, has drifted a little).
    let mut anywhere = ControllerConfig::default();
    anywhere.candidate.max_distance_m = f64::INFINITY;
    let far = candidate_ranges(anywhere);
    assert!(far.iter().any(|&d| d > 1.1), "{far:?}");
    let mut near = ControllerConfig::default();
    near.candidate.max_distance_m = 0.8;
    let ranges = candidate_ranges(near);
    assert!(!ranges.is_empty());
    assert!(ranges.iter().all(|&d| d < 0.8 + 0.1), "{ranges:?}");
}

#[test]
fn the_patrol_never_stalls_either_way_round() {
    // Nothing to smell: the base patrols for 600 s, an episode, each way round on ten twin
    // seeds (their odometry drifts differently, by 0.1-0.2 m per 100 m driven: enough to
    // bump the cabinet's corners on a path planned clear of them). It must never stand still
    // for a minute: a stalled base backs off and plans again.
    let seeds = [false, true]
        .into_iter()
        .flat_map(|r| (1031..=1040u64).map(move |s| (r, s)));
    for (reverse, seed) in seeds {
        let (mut c, mut w) =
            controller_in_room(ControllerConfig::default(), [3.5, 2.8, 0.35], seed, reverse);
        let mut still_since = 0.0;
        let mut last = [0.0; 2];
        for k in 1..=6000u64 {
            let t = k as f64 * 0.1;
            w.advance_to(Timestamp::from_ns(k * 100_000_000));
            let samples = w.poll().unwrap().len();
            let obs: Vec<Observation> = (0..samples).map(|_| oracle(&w, false)).collect();
            c.step(t, &mut w, &obs).unwrap();
            let p = w.true_pose();
            if (p[0] - last[0]).hypot(p[1] - last[1]) > 0.01 {
                last = [p[0], p[1]];
                still_since = t;
            }
            assert!(
                t - still_since < 60.0,
                "reverse {reverse} seed {seed}: still at ({:.2}, {:.2}) since {still_since:.1} s: {:#?}",
                p[0],
                p[1],
                c.events()
            );
        }
    }
}
