//! `scensory perceive`: a run set applied to every sample of a live array, a replayed recording
//! or the twin, one line (or JSON object) per update, an optional MCAP log, and the latency per
//! update on one thread at the end.

use super::load_rig;
use crate::Outcome;
use crate::cli::{PerceiveArgs, RigArg, RunSetArgs};
use crate::output::{json_line, xyz};
use anyhow::{Context, Result, bail};
use scensory_dataset::recording::{PerceptionRecorder, Recording};
use scensory_labeling::Timestamp;
use scensory_perception::{Comparison, ModelPaths, ModelSet, Perceiver, Update, against_offline};
use scensory_rig::{ArrayLink, Hardware, SerialArrayLink, SerialArrayOptions, SystemClock};
use scensory_sim::{ProbePoint, ProbeScript, SimConfig};
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

static STOP: AtomicBool = AtomicBool::new(false);

/// 10 Hz leaves this much per update.
const BUDGET_MS: f64 = 100.0 / 10.0;

pub fn run(args: PerceiveArgs) -> Result<Outcome> {
    // The latency figure is for one core: the models' batches of one would not gain from more.
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global();
    if args.live.live.is_some() && args.out.is_none() {
        bail!("--live streams what --out logs: give --out FILE too");
    }
    let models = load_models(&args.runs)?;
    let perceiver = Perceiver::new(models, args.startup)?;
    let server = super::live::start(&args.live)?;
    let mirror = super::live::mirror(server.as_ref());
    let recorder = args
        .out
        .as_deref()
        .map(|out| PerceptionRecorder::create(out, &mirror))
        .transpose()?;
    let mut sink = Sink {
        perceiver,
        recorder,
        json: args.json,
        array: args.array,
        first: None,
        samples: 0,
        latency_ms: Vec::new(),
        offline: None,
    };
    let _ = ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst));
    let ran = if let Some(file) = &args.recording {
        replay(file, args.speed, &mut sink)
    } else if args.sim {
        twin(&args, &mut sink)
    } else {
        hardware(&args, &mut sink)
    };
    let done = ran.and_then(|()| sink.finish());
    super::live::stop(server);
    done
}

/// Loads the run set the flags (or the models file) name.
pub(super) fn load_models(args: &RunSetArgs) -> Result<ModelSet> {
    let paths = match &args.models {
        Some(file) => ModelPaths::load(file)?,
        None => ModelPaths {
            species: args.species.clone(),
            direction: args.direction.clone(),
            distance: args.distance.clone(),
            seed: None,
        },
    };
    let paths = ModelPaths {
        seed: args.seed.or(paths.seed),
        ..paths
    };
    ModelSet::load(&paths).context("loading the run set")
}

/// Where samples go: the perceiver, the log, the terminal.
struct Sink {
    perceiver: Perceiver,
    recorder: Option<PerceptionRecorder>,
    json: bool,
    array: Option<u8>,
    first: Option<Timestamp>,
    samples: u64,
    latency_ms: Vec<f64>,
    /// A replay's live windows against the build's.
    offline: Option<Comparison>,
}

impl Sink {
    fn sample(&mut self, array_id: u8, seq: u32, stamp: Timestamp, values: [f64; 9]) -> Result<()> {
        if self.array.is_some_and(|a| a != array_id) {
            return Ok(());
        }
        self.samples += 1;
        let first = *self.first.get_or_insert(stamp);
        if let Some(r) = &mut self.recorder {
            r.array_sample(stamp, array_id, seq, &values)?;
        }
        let started = Instant::now();
        let updates = self.perceiver.push(array_id, stamp, values)?;
        if !updates.is_empty() {
            let ms = started.elapsed().as_secs_f64() * 1e3 / updates.len() as f64;
            self.latency_ms
                .extend(std::iter::repeat_n(ms, updates.len()));
        }
        for u in &updates {
            if let Some(r) = &mut self.recorder {
                r.prediction(u.stamp, &u.to_msg())?;
            }
            self.show(u, first)?;
        }
        Ok(())
    }

    fn show(&self, u: &Update, first: Timestamp) -> Result<()> {
        if self.json {
            return json_line(u);
        }
        let t = u.stamp.as_ns().saturating_sub(first.as_ns()) as f64 / 1e9;
        let pct = |p: Option<f64>| p.map(|v| format!(" {:.0}%", v * 100.0)).unwrap_or_default();
        let mut line = format!("{t:7.1} s  array {}", u.array_id);
        if let Some(s) = &u.species {
            line += &format!("  {}{}", s.class, pct(s.probability));
        }
        if let Some(d) = &u.direction {
            let name = scensory_labeling::DirectionBin::from_index(d.label as u8)
                .map(|b| format!("{b:?}"))
                .unwrap_or_default();
            line += &format!("  bin {} {name}{}", d.label, pct(d.probability));
        }
        if let Some(m) = u.distance_m {
            line += &format!("  {m:.2} m");
        }
        Ok(say!("{line}")?)
    }

    fn finish(self) -> Result<Outcome> {
        let log = self.recorder.map(PerceptionRecorder::finish).transpose()?;
        let summary = Summary::new(self.samples, &self.latency_ms, log.as_deref(), self.offline);
        if self.json {
            json_line(&serde_json::json!({ "summary": summary }))?;
        } else {
            tell!(
                "{} sample(s), {} update(s); latency per update on one thread: median {:.2} ms, p99 {:.2} ms, max {:.2} ms (10 Hz allows {BUDGET_MS} ms){}",
                summary.samples,
                summary.updates,
                summary.latency_ms.median,
                summary.latency_ms.p99,
                summary.latency_ms.max,
                log.map(|p| format!("; log {}", p.display()))
                    .unwrap_or_default()
            );
        }
        if let (Some(c), false) = (&summary.against_build, self.json) {
            let pct = |v: &[f64]| {
                v.iter()
                    .map(|x| format!("{:.0}", x * 100.0))
                    .collect::<Vec<_>>()
                    .join("/")
            };
            let agree = |name: &str, a: Option<f64>| {
                a.map(|v| format!(", {name} calls alike {:.1} %", v * 100.0))
                    .unwrap_or_default()
            };
            tell!(
                "against the dataset build's windows of this recording: {} matched ({} in the start-up), RMS difference {} % of the build's gas values per channel, correlation {}{}{}",
                c.windows,
                c.unmatched,
                pct(&c.gas_nrms),
                c.gas_correlation
                    .iter()
                    .map(|x| format!("{x:.2}"))
                    .collect::<Vec<_>>()
                    .join("/"),
                agree("species", c.species_agreement),
                agree("direction", c.direction_agreement)
            );
        }
        if summary.updates == 0 {
            tell!("no window completed: the source gave less than the start-up and one window");
        }
        Ok(Outcome::Done)
    }
}

#[derive(Debug, Serialize)]
struct Latency {
    median: f64,
    p99: f64,
    max: f64,
    budget: f64,
}

#[derive(Debug, Serialize)]
struct Summary {
    samples: u64,
    updates: usize,
    latency_ms: Latency,
    log: Option<std::path::PathBuf>,
    /// A replay's live windows against the dataset build's windows of the same recording.
    against_build: Option<Comparison>,
}

impl Summary {
    fn new(
        samples: u64,
        latency_ms: &[f64],
        log: Option<&Path>,
        against_build: Option<Comparison>,
    ) -> Self {
        let mut sorted = latency_ms.to_vec();
        sorted.sort_by(f64::total_cmp);
        let at = |q: f64| {
            let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
            sorted.get(i).copied().unwrap_or(0.0)
        };
        Self {
            samples,
            updates: sorted.len(),
            latency_ms: Latency {
                median: at(0.5),
                p99: at(0.99),
                max: sorted.last().copied().unwrap_or(0.0),
                budget: BUDGET_MS,
            },
            log: log.map(Path::to_path_buf),
            against_build,
        }
    }
}

/// Waits until `t` after `start` of the source's time has come at `speed` x real time.
fn pace(speed: Option<f64>, wall: Instant, elapsed_s: f64) {
    if let Some(speed) = speed {
        let due = Duration::from_secs_f64((elapsed_s / speed).max(0.0));
        if let Some(wait) = due.checked_sub(wall.elapsed()) {
            std::thread::sleep(wait);
        }
    }
}

fn replay(file: &Path, speed: Option<f64>, sink: &mut Sink) -> Result<()> {
    let rec = Recording::read(file)?;
    let mut samples = rec.samples.to_vec();
    // Receipt order: the arrays' streams interleave as they arrived.
    samples.sort_by_key(|(t, _)| *t);
    let Some(&(t0, _)) = samples.first() else {
        bail!("{}: the recording has no array samples", file.display());
    };
    let wall = Instant::now();
    for (t, s) in samples {
        if STOP.load(Ordering::SeqCst) {
            break;
        }
        pace(
            speed,
            wall,
            t.as_ns().saturating_sub(t0.as_ns()) as f64 / 1e9,
        );
        sink.sample(s.array_id, s.seq, t, s.values())?;
    }
    let p = &sink.perceiver;
    sink.offline = Some(against_offline(&rec, file, p.models(), p.config())?);
    Ok(())
}

fn twin(args: &PerceiveArgs, sink: &mut Sink) -> Result<()> {
    let rig = load_rig(&RigArg {
        rig: args.rig.clone(),
    })?;
    let (Some(culture), Some(at)) = (&args.culture, args.at) else {
        bail!("--sim needs --culture and --at");
    };
    let script = ProbeScript {
        seed: args.sim_seed,
        species: Some(culture.clone()),
        sample_id: "perceive".into(),
        purge_s: 0.0,
        // The culture arrives once the start-up's clean air is over.
        baseline_s: args.startup + 1.0,
        speed_m_s: 0.15,
        points: vec![ProbePoint {
            at,
            dwell_s: args.duration.unwrap_or(60.0),
        }],
        sim: SimConfig::default(),
    };
    let wall = Instant::now();
    let mut failed = None;
    let mut seq = 0u32;
    script
        .run(&rig, |rows| {
            if failed.is_some() || STOP.load(Ordering::SeqCst) {
                return;
            }
            if let Some(r) = rows.first() {
                pace(args.speed, wall, r.t_s);
            }
            seq = seq.wrapping_add(1);
            for r in rows {
                let stamp = Timestamp::from_ns((r.t_s * 1e9).round() as u64);
                if let Err(e) = sink.sample(r.array_id, seq, stamp, r.values) {
                    failed = Some(e);
                    return;
                }
            }
        })
        .with_context(|| format!("the twin with the culture at --at {}", xyz(at)))?;
    failed.map_or(Ok(()), Err)
}

fn hardware(args: &PerceiveArgs, sink: &mut Sink) -> Result<()> {
    let (Some(file), Some(id)) = (&args.rig, args.array) else {
        bail!("--hardware needs --rig and --array");
    };
    let (rig, text) = scensory_arm::Rig::load_with_text(file)?;
    let hardware = Hardware::from_rig_toml(&text, file, &rig)?;
    let Some(port) = hardware.arrays.iter().find(|a| a.id == id) else {
        bail!(
            "{}: array {id} is not one of the rig's arrays",
            file.display()
        );
    };
    let mut link = SerialArrayLink::open(
        &port.port,
        port.baud,
        port.framing,
        SerialArrayOptions::default(),
        Arc::new(SystemClock),
    )?;
    tell!(
        "array {id} on {}: {} s of clean air first, then one update per sample; Ctrl-C stops",
        port.port.display(),
        args.startup
    );
    let wall = Instant::now();
    let until = args
        .duration
        .map(|d| Duration::from_secs_f64(d + args.startup));
    while !STOP.load(Ordering::SeqCst) && until.is_none_or(|u| wall.elapsed() < u) {
        for s in link.poll()? {
            sink.sample(s.array_id, s.seq, s.stamp, s.values)?;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let c = link.counters();
    tell!(
        "link: {} received, {} garbage, {} bad checksums, {} missing, {} disconnects",
        c.received,
        c.garbage,
        c.bad_checksum,
        c.missing,
        c.disconnects
    );
    Ok(())
}
