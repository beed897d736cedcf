//! `scensory localize`: randomized episodes on the mobile twin, each driven by the learned
//! controller, the hill-climbing baseline and the oracle-direction controller on the same
//! placement and seed; per-episode pictures, a results file, and the summary.

use super::perceive::load_models;
use crate::Outcome;
use crate::cli::{ControllerKind, LocalizeArgs};
use crate::output::json;
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use scensory_dataset::recording::{EpisodeRecorder, Mirror};
use scensory_dataset::{PreprocessConfig, WindowConfig};
use scensory_labeling::{ArrayPose, DirectionBin, Timestamp, Vec3};
use scensory_perception::controller::{Body, Controller, ControllerConfig, Event};
use scensory_perception::evidence::Observation;
use scensory_perception::hill::{HillClimb, HillClimbConfig};
use scensory_perception::nav::{astar, map_msg};
use scensory_perception::plot;
use scensory_perception::{LiveConfig, LiveStream, Perceiver, Update, mox_excess};
use scensory_rig::{ArrayLink, Robot};
use scensory_sim::random::Stream;
use scensory_sim::{Room, RoomWorld};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The placements' seed stream (apart from the twin's own streams).
const PLACEMENT_STREAM: u64 = 7001;
/// Episodes start once the culture's plume has had this long to spread (s).
const PLUME_S: f64 = 120.0;
/// The evidence map is logged every this many 0.1 s ticks (and at the end).
const EVIDENCE_EVERY_TICKS: u64 = 100;
/// Success: the endpoint within this of the source (m).
const SUCCESS_M: f64 = 0.5;

/// One episode of one controller.
#[derive(Debug, Clone, Serialize)]
struct EpisodeResult {
    episode: u32,
    controller: ControllerKind,
    /// `confirmed`, `settled`, or `timed_out`.
    outcome: String,
    error_m: f64,
    first_candidate_s: Option<f64>,
    path_m: f64,
    duration_s: f64,
    source: [f64; 3],
    endpoint: [f64; 2],
    reverse: bool,
    picture: PathBuf,
    log: PathBuf,
    /// The controller's decisions (candidates, verifications, approaches, suppressions), in
    /// order; none for hill climbing.
    events: Vec<Event>,
}

#[derive(Debug, Clone, Serialize)]
struct Summary {
    controller: ControllerKind,
    episodes: usize,
    success_rate: f64,
    error_mean_m: f64,
    error_std_m: f64,
    confirmed: usize,
    first_candidate_mean_s: Option<f64>,
    path_mean_m: f64,
}

pub fn run(args: LocalizeArgs) -> Result<Outcome> {
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global();
    let room = Room::load(&args.world)?;
    let Some(culture) = room.culture.clone() else {
        bail!("{}: no [culture] species to seek", args.world.display());
    };
    let kinds = if args.only.is_empty() {
        vec![
            ControllerKind::Learned,
            ControllerKind::Hill,
            ControllerKind::Oracle,
        ]
    } else {
        args.only.clone()
    };
    let r = &args.runs;
    let no_runs =
        r.species.is_none() && r.direction.is_none() && r.distance.is_none() && r.models.is_none();
    let hill_only = kinds.iter().all(|k| *k == ControllerKind::Hill);
    // Hill climbing needs no models: without runs it reads the gas through a stream alone.
    let mut perceiver = if hill_only && no_runs {
        None
    } else {
        let models = load_models(&args.runs)?;
        if !hill_only
            && (models.species.is_none() || models.direction.is_none() || models.distance.is_none())
        {
            bail!(
                "the learned and oracle controllers need a species, a direction and a distance run"
            );
        }
        Some(Perceiver::new(models, args.startup)?.with_target(&culture.species)?)
    };
    let mut config = match &args.controller {
        Some(file) => ControllerConfig::load(file)?,
        None => ControllerConfig::default(),
    };
    if config.evidence.origin_m.is_none() {
        // The paper's 12 m grid, centred on the room.
        let (lo, hi) = room.map.bounds();
        let half = config.evidence.size_m / 2.0;
        config.evidence.origin_m =
            Some([(lo[0] + hi[0]) / 2.0 - half, (lo[1] + hi[1]) / 2.0 - half]);
    }
    let results_file = args.out.join("results.json");
    if results_file.exists() {
        bail!(
            "{} holds results already: give another --out",
            results_file.display()
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let placements = placements(&room, args.episodes, args.episode_seed)?;
    let server = super::live::start(&args.live)?;
    let mirror = super::live::mirror(server.as_ref());
    let bar = if args.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(placements.len() as u64 * kinds.len() as u64).with_style(
            ProgressStyle::with_template("localize {bar:30.cyan/blue} {pos}/{len}  {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        )
    };
    // Every episode, then the live view closed whether they all ran or one failed.
    let mut run_all = || -> Result<Vec<_>> {
        let mut results = Vec::new();
        for (i, at) in placements.iter().enumerate() {
            let episode = i as u32 + 1;
            for &kind in &kinds {
                bar.set_message(format!("episode {episode}, {kind:?}"));
                let setup = Setup {
                    room: &room,
                    species: &culture.species,
                    at: *at,
                    seed: args
                        .episode_seed
                        .wrapping_mul(1000)
                        .wrapping_add(u64::from(episode)),
                    reverse: episode.is_multiple_of(2),
                    max_s: args.max_s,
                    config: &config,
                    episode,
                    out: &args.out,
                    mirror: &mirror,
                };
                results.push(run_episode(&setup, kind, perceiver.as_mut(), args.startup)?);
                bar.inc(1);
            }
        }
        Ok(results)
    };
    let results = run_all();
    bar.finish_and_clear();
    super::live::stop(server);
    let results = results?;
    let summaries: Vec<Summary> = kinds.iter().map(|&k| summarise(k, &results)).collect();
    let doc = serde_json::json!({
        "world": args.world,
        "species": culture.species,
        "episodes": results,
        "summary": summaries,
    });
    std::fs::write(&results_file, serde_json::to_string_pretty(&doc)? + "\n")
        .with_context(|| format!("writing {}", results_file.display()))?;
    if args.json {
        json(&doc)?;
        return Ok(Outcome::Done);
    }
    show(&results, &summaries, &results_file)?;
    Ok(Outcome::Done)
}

/// Seeded culture placements: free spots a base can reach a standoff of, one per episode.
fn placements(room: &Room, n: u32, seed: u64) -> Result<Vec<[f64; 3]>> {
    let r = &room.robot;
    let footprint = room.map.inflated(r.radius_m);
    // The dish keeps clear of walls by more than the base's radius, so a standoff exists.
    let clear = room.map.inflated(r.radius_m + 0.15);
    let Some(start) = footprint.cell_of([r.start[0], r.start[1]]) else {
        bail!("the robot's start is outside the map");
    };
    let (lo, hi) = room.map.bounds();
    let mut rng = Stream::new(seed, &[PLACEMENT_STREAM]);
    let mut out = Vec::new();
    let mut tries = 0;
    while out.len() < n as usize {
        tries += 1;
        if tries > 100_000 {
            bail!(
                "no reachable free spot for a culture in {}",
                room.file.display()
            );
        }
        let p = [rng.between(lo[0], hi[0]), rng.between(lo[1], hi[1])];
        let Some(c) = clear.cell_of(p).filter(|&c| clear.is_free(c)) else {
            continue;
        };
        // At least a metre from the start, and reachable.
        if (p[0] - r.start[0]).hypot(p[1] - r.start[1]) < 1.0
            || astar(&footprint, start, c).is_none()
        {
            continue;
        }
        out.push([p[0], p[1], rng.between(0.15, 0.5)]);
    }
    Ok(out)
}

struct Setup<'a> {
    room: &'a Room,
    species: &'a str,
    at: [f64; 3],
    seed: u64,
    reverse: bool,
    max_s: f64,
    config: &'a ControllerConfig,
    episode: u32,
    out: &'a Path,
    mirror: &'a Mirror,
}

/// What a controller sees of one update: the oracle's has the true bin for direction.
fn observation(u: &Update, target: usize, truth: Option<usize>) -> Option<Observation> {
    let mut o = u.observation(target)?;
    if let Some(bin) = truth {
        o.direction = [0.0; 4];
        o.direction[bin.min(3)] = 1.0;
    }
    Some(o)
}

/// The true bin of the source from the array.
fn true_bin(world: &RoomWorld) -> Option<usize> {
    let (p, h) = world.array_pose();
    let array = ArrayPose::new(0, Vec3::from_array(p), h);
    let local = array.local_from_bed(Vec3::from_array(world.source()));
    DirectionBin::from_local(local).map(|b| usize::from(b.index()))
}

fn run_episode(
    s: &Setup,
    kind: ControllerKind,
    mut perceiver: Option<&mut Perceiver>,
    startup_s: f64,
) -> Result<EpisodeResult> {
    let room = s.room;
    let r = &room.robot;
    let body = Body {
        radius_m: r.radius_m,
        array_ahead_m: r.array_ahead_m,
        extend_m: r.extend_m,
    };
    let mut world = RoomWorld::new(room, s.species, s.at, s.seed, Timestamp::from_ns(0))?;
    // The culture stood there before the robot came in: its plume has spread.
    world.advance_to(Timestamp::from_ns((PLUME_S * 1e9) as u64));
    world.poll()?;
    // Without a run set (hill climbing alone) the gas comes from a stream set up as the
    // dataset build's defaults.
    let mut gas = LiveStream::new(LiveConfig {
        startup_s,
        ..LiveConfig::new(PreprocessConfig::default(), WindowConfig::default().length)
    })?;
    let target = match perceiver.as_deref_mut() {
        Some(p) => {
            p.reset();
            p.target_label().unwrap_or(0)
        }
        None => 0,
    };
    let mut learned = match kind {
        ControllerKind::Hill => None,
        _ => Some(Controller::new(
            s.config.clone(),
            body,
            &room.map,
            room.patrol.clone(),
            s.reverse,
        )?),
    };
    let mut hill = HillClimb::new(HillClimbConfig::default(), body, &room.map);
    let mut trajectory = vec![[world.true_pose()[0], world.true_pose()[1]]];
    let name = format!("{kind:?}").to_lowercase();
    let log_file = s.out.join(format!("episode-{:03}-{name}.mcap", s.episode));
    let mut log = EpisodeRecorder::create(&log_file, s.mirror)?;
    log.map(world.now(), &map_msg(world.map(), world.now()))?;
    let mut outcome = None;
    let ticks = (s.max_s * 10.0).ceil() as u64;
    for k in 1..=ticks {
        let t_s = k as f64 * 0.1;
        world.advance_to(Timestamp::from_ns(((PLUME_S + t_s) * 1e9).round() as u64));
        let mut updates = Vec::new();
        let mut excess = Vec::new();
        for sample in world.poll()? {
            match perceiver.as_deref_mut() {
                Some(p) => updates.extend(p.push(sample.array_id, sample.stamp, sample.values)?),
                None => excess.extend(
                    gas.push(sample.stamp, sample.values)
                        .into_iter()
                        .filter_map(|row| row.gas.as_ref().map(mox_excess)),
                ),
            }
        }
        for u in &updates {
            log.prediction(u.stamp, &u.to_msg())?;
        }
        let done = match &mut learned {
            Some(c) => {
                let truth = (kind == ControllerKind::Oracle)
                    .then(|| true_bin(&world))
                    .flatten();
                let obs: Vec<Observation> = updates
                    .iter()
                    .filter_map(|u| observation(u, target, truth))
                    .collect();
                c.step(t_s, &mut world, &obs)?
            }
            None => {
                excess.extend(updates.iter().map(Update::mox_excess));
                hill.step(t_s, &mut world, &excess)?
            }
        };
        if k.is_multiple_of(5) {
            let p = world.pose()?;
            log.pose(p.stamp, p.x, p.y, p.heading)?;
        }
        if k.is_multiple_of(10) {
            let p = world.true_pose();
            trajectory.push([p[0], p[1]]);
        }
        let evidence_due = k.is_multiple_of(EVIDENCE_EVERY_TICKS) || done.is_some();
        if let (true, Some(c)) = (evidence_due, &learned) {
            log.evidence(world.now(), &c.evidence().to_msg(world.now()))?;
        }
        if let Some(o) = done {
            outcome = Some(o);
            break;
        }
    }
    let log_file = log.finish()?;
    let (end, _) = world.array_pose();
    let endpoint = [end[0], end[1]];
    let source = world.source();
    let error_m = (endpoint[0] - source[0]).hypot(endpoint[1] - source[1]);
    let outcome = outcome.map_or("timed_out".to_string(), |o| {
        serde_json::to_value(o)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default()
    });
    let picture = s.out.join(format!("episode-{:03}-{name}.png", s.episode));
    let title = format!(
        "episode {} {name}: {outcome}, error {error_m:.2} m, {:.0} s, {:.1} m driven",
        s.episode,
        world.time_s() - PLUME_S,
        world.travelled_m()
    );
    plot::episode(
        &picture,
        &plot::Episode {
            map: world.map(),
            evidence: learned.as_ref().map(Controller::evidence),
            trajectory: &trajectory,
            source: [source[0], source[1]],
            endpoint,
            title: &title,
        },
    )?;
    Ok(EpisodeResult {
        episode: s.episode,
        controller: kind,
        outcome,
        error_m,
        first_candidate_s: learned.as_ref().and_then(Controller::first_candidate_s),
        path_m: world.travelled_m(),
        duration_s: world.time_s() - PLUME_S,
        source,
        endpoint,
        reverse: s.reverse,
        picture,
        log: log_file,
        events: learned
            .as_ref()
            .map_or_else(Vec::new, |c| c.events().to_vec()),
    })
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / n;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, s)
}

fn summarise(kind: ControllerKind, results: &[EpisodeResult]) -> Summary {
    let mine: Vec<&EpisodeResult> = results.iter().filter(|r| r.controller == kind).collect();
    let errors: Vec<f64> = mine.iter().map(|r| r.error_m).collect();
    let (error_mean_m, error_std_m) = mean_std(&errors);
    let firsts: Vec<f64> = mine.iter().filter_map(|r| r.first_candidate_s).collect();
    let paths: Vec<f64> = mine.iter().map(|r| r.path_m).collect();
    Summary {
        controller: kind,
        episodes: mine.len(),
        success_rate: errors.iter().filter(|&&e| e < SUCCESS_M).count() as f64
            / mine.len().max(1) as f64,
        error_mean_m,
        error_std_m,
        confirmed: mine.iter().filter(|r| r.outcome == "confirmed").count(),
        first_candidate_mean_s: (!firsts.is_empty()).then(|| mean_std(&firsts).0),
        path_mean_m: mean_std(&paths).0,
    }
}

fn show(results: &[EpisodeResult], summaries: &[Summary], file: &Path) -> Result<()> {
    say!(
        "{:>7}  {:<8} {:<10} {:>9} {:>12} {:>8}",
        "episode",
        "control",
        "outcome",
        "error (m)",
        "candidate (s)",
        "path (m)"
    )?;
    for r in results {
        say!(
            "{:>7}  {:<8} {:<10} {:>9.2} {:>12} {:>8.1}",
            r.episode,
            format!("{:?}", r.controller).to_lowercase(),
            r.outcome,
            r.error_m,
            r.first_candidate_s
                .map_or("-".into(), |t| format!("{t:.0}")),
            r.path_m
        )?;
    }
    say!()?;
    say!(
        "{:<8} {:>8} {:>22} {:>10} {:>10} {:>14} {:>9}",
        "control",
        "episodes",
        "endpoint error (m)",
        "< 0.5 m",
        "confirmed",
        "candidate (s)",
        "path (m)"
    )?;
    for s in summaries {
        say!(
            "{:<8} {:>8} {:>22} {:>9.0}% {:>10} {:>14} {:>9.1}",
            format!("{:?}", s.controller).to_lowercase(),
            s.episodes,
            format!("{:.2} +/- {:.2}", s.error_mean_m, s.error_std_m),
            s.success_rate * 100.0,
            s.confirmed,
            s.first_candidate_mean_s
                .map_or("-".into(), |t| format!("{t:.0}")),
            s.path_mean_m
        )?;
    }
    say!(
        "(the paper: 0.606 +/- 0.294 m over 8 selected runs) results in {}",
        file.display()
    )?;
    Ok(())
}
