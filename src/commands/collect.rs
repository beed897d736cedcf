//! `scensory collect`: run a campaign on the (simulated) rig with progress bars — campaign,
//! trial and phase, per-array baseline status — a Ctrl-C that stops safely, and with `--live`
//! the recordings and the gate streamed to Foxglove.

use super::live;
use super::plan::{duration, load_and_plan};
use crate::Outcome;
use crate::cli::CollectArgs;
use crate::output::json;
use anyhow::{Context, Result};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use scensory_collector::CollectorError;
use scensory_collector::campaign::{Campaign, CampaignPlan};
use scensory_collector::engine::EngineEvent;
use scensory_collector::engine::gate::LiveGate;
use scensory_collector::session::{self, Backend, Ended, Options, SessionEvent, Summary, calendar};
use scensory_dataset::recording::topic;
use scensory_live::{JsonTopic, LiveServer};
use scensory_rig::clock::SystemClock;
use scensory_rig::{Hardware, PromptedOperator};
use std::io::{BufRead, IsTerminal};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The gate on the live view.
const GATE: JsonTopic = JsonTopic {
    topic: topic::GATE,
    schema_name: LiveGate::SCHEMA_NAME,
    schema: LiveGate::JSON_SCHEMA,
};

/// Raised by Ctrl-C; the engine polls it every tick.
static STOP: AtomicBool = AtomicBool::new(false);

/// Whether Ctrl-C was pressed since a session installed the handler (commands that go on after
/// a collection, as `sim calibrate` does, stop at their next step).
pub(super) fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// The terminal view of a session: bars on a terminal, one line per trial otherwise.
struct View {
    multi: MultiProgress,
    campaign: ProgressBar,
    trial: ProgressBar,
    gate: ProgressBar,
    tty: bool,
    attended: bool,
    current: String,
}

impl View {
    fn new(attended: bool) -> Self {
        let tty = std::io::stderr().is_terminal();
        let multi = MultiProgress::with_draw_target(if tty {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        });
        let style = |t: &str| {
            ProgressStyle::with_template(t).unwrap_or_else(|_| ProgressStyle::default_bar())
        };
        let campaign = multi.add(ProgressBar::new(0));
        campaign.set_style(style(
            "campaign {bar:30.cyan/blue} {pos}/{len} trials  {msg}",
        ));
        let trial = multi.add(ProgressBar::new_spinner());
        trial.set_style(style("{spinner} {msg}"));
        let gate = multi.add(ProgressBar::new_spinner());
        gate.set_style(style("  {msg}"));
        Self {
            multi,
            campaign,
            trial,
            gate,
            tty,
            attended,
            current: String::new(),
        }
    }

    fn line(&self, text: &str) {
        if self.tty {
            let _ = self.multi.println(text);
        } else {
            tell!("{text}");
        }
    }

    fn on(&mut self, e: SessionEvent) {
        match e {
            SessionEvent::TookOverLock { holder } => {
                self.line(&format!(
                    "note: took over the campaign folder's lock from process {holder}, which no longer runs"
                ));
            }
            SessionEvent::Opened {
                total,
                done,
                to_run,
            } => {
                self.campaign.set_length(to_run as u64);
                self.campaign
                    .set_message(format!("({done} of {total} done before this run)"));
                self.line(&format!(
                    "{to_run} trials to run ({done} of {total} already done)"
                ));
            }
            SessionEvent::OffPlan {
                day,
                planned,
                date,
                days,
            } => {
                let (n, when, ages) = if days > 0 {
                    (days, "late", "older")
                } else {
                    (-days, "early", "younger")
                };
                self.line(&format!(
                    "warning: day {day} is planned for {planned} and runs on {date}, {n} days {when}: its cultures are {n} days {ages} than planned (the journal and the recordings say so)"
                ));
            }
            SessionEvent::Moved { trial, to, why } => {
                self.line(&format!("{trial}: partial recording moved to {to} ({why})"));
            }
            SessionEvent::TrialStart {
                trial,
                index,
                of,
                species,
                sample,
                attempt,
            } => {
                self.campaign.set_position(index as u64 - 1);
                let again = if attempt > 1 {
                    format!(", attempt {attempt}")
                } else {
                    String::new()
                };
                self.current = format!("{trial} [{index}/{of}] {species} / {sample}{again}");
                self.trial.set_message(self.current.clone());
                self.gate.set_message("");
            }
            SessionEvent::Engine(p) => self.on_engine(p),
            SessionEvent::TrialEnd {
                trial,
                state,
                detail,
            } => {
                self.campaign.inc(1);
                self.line(&format!("{trial} {state}: {detail}"));
            }
        }
    }

    fn on_engine(&mut self, p: EngineEvent) {
        match p {
            EngineEvent::Phase { phase, .. } => {
                self.trial
                    .set_message(format!("{}  {}", self.current, phase.as_str()));
                if phase.as_str() != "baseline" {
                    self.gate.set_message("");
                }
            }
            EngineEvent::Tick { phase, phase_s, .. } => {
                self.trial.set_message(format!(
                    "{}  {} {}",
                    self.current,
                    phase.as_str(),
                    duration(phase_s)
                ));
                self.trial.tick();
            }
            EngineEvent::Gate { status, .. } => {
                let arrays: Vec<String> = status
                    .arrays
                    .iter()
                    .map(|a| {
                        if a.pass {
                            format!("a{} ok", a.id)
                        } else if a.worst_ratio.is_finite() {
                            format!("a{} {} {:.1}x", a.id, a.worst_channel, a.worst_ratio)
                        } else {
                            format!("a{} filling", a.id)
                        }
                    })
                    .collect();
                self.gate.set_message(format!(
                    "baseline gate: {}  held {:.0} s",
                    arrays.join("  "),
                    status.held_s
                ));
            }
            EngineEvent::Waypoint { index, of, .. } => {
                self.trial.set_message(format!(
                    "{}  present: waypoint {}/{of}",
                    self.current,
                    index + 1
                ));
            }
            EngineEvent::Operator { trial, prompt } => {
                if self.attended {
                    self.multi.suspend(|| {
                        tell!("{trial}: {prompt}\n  press Enter when done");
                        let mut line = String::new();
                        let _ = std::io::stdin().lock().read_line(&mut line);
                    });
                }
            }
            EngineEvent::Warning { trial, message } => {
                self.line(&format!("{trial}: warning: {message}"));
            }
        }
    }

    fn finish(&self) {
        self.trial.finish_and_clear();
        self.gate.finish_and_clear();
        self.campaign.finish_and_clear();
    }
}

/// Runs `plan` on the simulated testbed into `out`, drawing progress; Ctrl-C stops it safely.
pub(super) fn run_simulated(
    campaign: &Campaign,
    plan: &CampaignPlan,
    out: &Path,
    speed: Option<f64>,
    options: Options,
    attended: bool,
) -> Result<Summary> {
    let backend = Backend::Simulated { speed };
    run_session(campaign, plan, out, backend, options, attended, None)
}

/// One session on `backend`, with the terminal view, the gate on the live view if there is
/// one, and a Ctrl-C that stops it safely.
fn run_session(
    campaign: &Campaign,
    plan: &CampaignPlan,
    out: &Path,
    backend: Backend<'_>,
    options: Options,
    attended: bool,
    live: Option<&LiveServer>,
) -> Result<Summary> {
    // A second handler cannot be installed; a failure only means Ctrl-C kills at once.
    let _ = ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst));
    let mut view = View::new(attended);
    let result = session::collect(campaign, plan, out, backend, options, &STOP, &mut |e| {
        if let (Some(l), SessionEvent::Engine(EngineEvent::Gate { trial, status })) = (live, &e) {
            l.publish_json(GATE, &LiveGate { trial, status });
        }
        view.on(e)
    });
    view.finish();
    Ok(result?)
}

/// The exit outcome of a session.
pub(super) fn outcome(summary: &Summary) -> Outcome {
    match summary.ended {
        // The real rig with no day due today ran nothing.
        _ if summary.day.is_none() && summary.calendar.is_some() && summary.remaining > 0 => {
            Outcome::Refused
        }
        Ended::Finished | Ended::DayDone => Outcome::Done,
        Ended::Stopped | Ended::Aborted => Outcome::Incomplete,
    }
}

/// Runs `plan` on the real rig (the rig file's `[hardware]`) into `out`, in real time.
fn run_real(
    campaign: &Campaign,
    plan: &CampaignPlan,
    out: &Path,
    options: Options,
    attended: bool,
    live: Option<&LiveServer>,
) -> Result<Summary> {
    let hardware = Hardware::from_rig_toml(&campaign.rig_toml, &campaign.rig_file, &campaign.rig)?;
    let clock = SystemClock;
    tell!(
        "opening the rig: servo bus {}, {} arrays, fan",
        hardware.servos.port.display(),
        hardware.arrays.len()
    );
    let devices = hardware
        .open(Arc::new(SystemClock), Box::new(PromptedOperator))
        .context("opening the rig's devices")?;
    let backend = Backend::Devices {
        devices,
        clock: &clock,
    };
    run_session(campaign, plan, out, backend, options, attended, live)
}

pub fn run(args: CollectArgs) -> Result<Outcome> {
    let Some((campaign, plan)) = load_and_plan(&args.campaign, args.fill.as_deref())? else {
        return Ok(Outcome::Refused);
    };
    let server = live::start(&args.live)?;
    if let Some(s) = &server {
        s.publish_robot_description(scensory_arm::model::WX200_URDF);
    }
    let options = Options {
        resume: args.resume,
        day: args.day,
        mirror: live::mirror(server.as_ref()),
    };
    let attended = !args.unattended;
    let summary = if args.sim {
        let backend = Backend::Simulated { speed: args.speed };
        let view = server.as_ref();
        run_session(
            &campaign, &plan, &args.out, backend, options, attended, view,
        )
    } else {
        run_real(
            &campaign,
            &plan,
            &args.out,
            options,
            attended,
            server.as_ref(),
        )
    };
    live::stop(server);
    let summary = summary.map_err(|e| out_of_space(e, &args.out))?;
    if args.json {
        json(&summary)?;
    } else {
        print_summary(&summary)?;
    }
    Ok(outcome(&summary))
}

/// `e`, said plainly when the campaign folder's disk (or a file-size limit) ran out: what was
/// written is intact, and a resume re-runs the trial that was cut short.
fn out_of_space(e: anyhow::Error, out: &Path) -> anyhow::Error {
    use std::io::ErrorKind::{FileTooLarge, QuotaExceeded, StorageFull};
    let full = e
        .downcast_ref::<CollectorError>()
        .and_then(CollectorError::io_error)
        .is_some_and(|io| matches!(io.kind(), StorageFull | FileTooLarge | QuotaExceeded));
    if full {
        e.context(format!(
            "no space left on device for the campaign folder {} (the trials already recorded are intact): free space, then continue with --resume",
            out.display()
        ))
    } else {
        e
    }
}

/// Where the real rig's campaign stands on the calendar: the day done or nothing due today, the
/// next day, and the days missed.
fn print_calendar(s: &Summary, c: &calendar::Outlook) -> std::io::Result<()> {
    let next = c.next.as_ref().map_or(String::new(), |n| {
        format!(
            "; next: day {} on {} at {} ({})",
            n.day, n.date, n.start, c.time_zone
        )
    });
    match s.day {
        Some(d) if s.ended == Ended::DayDone || s.ended == Ended::Finished => {
            say!("day {d} done{next}")?
        }
        Some(_) => {}
        None => match c.planned_today {
            Some(d) => say!("today's day {d} is already done{next}")?,
            None => say!(
                "nothing planned for today ({}, {}){next}",
                c.today,
                c.time_zone
            )?,
        },
    }
    for o in &c.overdue {
        say!(
            "{} (its recordings will carry the date it runs on and that date's culture ages)",
            overdue(o)
        )?;
    }
    Ok(())
}

/// `day 2 (2026-12-21) was missed, 3 trials left: run it late with --day 2`.
pub(super) fn overdue(o: &calendar::DayRef) -> String {
    format!(
        "day {} ({}) was missed, {} trials left: run it late with --day {}",
        o.day, o.date, o.remaining, o.day
    )
}

pub(super) fn print_summary(s: &Summary) -> std::io::Result<()> {
    let ended = match s.ended {
        Ended::Finished => "campaign finished",
        Ended::DayDone => "day done",
        Ended::Stopped => "stopped",
        Ended::Aborted => "aborted",
    };
    say!(
        "{ended}: {} completed, {} skipped this run; {} trials remain",
        s.completed.len(),
        s.skipped.len(),
        s.remaining
    )?;
    if let Some(r) = &s.reason {
        say!("reason: {r}")?;
    }
    if let Some(c) = &s.calendar {
        print_calendar(s, c)?;
    }
    if s.remaining > 0 {
        say!(
            "continue with: scensory collect CAMPAIGN --out DIR --resume (and --sim, --fill as this run had them)"
        )?;
    }
    say!("recordings: {}", s.recordings.display())?;
    Ok(())
}
