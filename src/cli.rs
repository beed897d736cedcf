//! Command-line definitions (clap derive). Every command and flag says what it is for; numbers
//! that must be finite are checked here so NaN never reaches a library.

use clap::{Args, Parser, Subcommand, ValueEnum};
use scensory_train::device::Compute;
use std::path::PathBuf;

/// Scensory lab suite: plan, collect, build datasets and train for robotic olfaction.
///
/// A WidowX 200 carries a fungal culture through waypoints inside a sealed testbed while six
/// sensor arrays record. Start with `scensory demo` (a small campaign planned and collected on the
/// simulated rig), then `scensory plan` / `collect` / `campaign status` on your own campaign;
/// `scensory waypoints` shows where the dish can go, `arm ik` / `arm fk` ask the arm directly.
#[derive(Debug, Parser)]
#[command(
    name = "scensory",
    version,
    about,
    long_about,
    propagate_version = true
)]
pub struct Cli {
    /// The command to run.
    #[command(subcommand)]
    pub command: Command,
}

/// Top-level commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Ask the WidowX 200 model: forward and inverse kinematics.
    #[command(subcommand)]
    Arm(ArmCommand),
    /// Generate reachable, collision-free waypoints and show what each array would see
    ///
    /// Every waypoint holds the dish level, within joint limits, clear of the floor, walls,
    /// ceiling, the arrays' keep-out boxes and the arm's base; every move between them is
    /// checked along its whole path. Waypoints are ordered to keep joint travel short, starting
    /// and ending at the rig's park pose.
    ///
    /// Examples:
    ///   scensory waypoints --generator stratified --count 40 --seed 7
    ///   scensory waypoints --generator grid --spacing 0.1 --heights 0.15,0.3
    ///   scensory waypoints --generator list --point 0.95,0.55,0.25 --point 0.6,0.4,0.2
    #[command(verbatim_doc_comment)]
    Waypoints(WaypointsArgs),
    /// The simulated testbed: probe what the twin's arrays read.
    #[command(subcommand)]
    Sim(SimCommand),
    /// Expand a campaign into its seeded schedule and check everything before anything moves
    ///
    /// Prints every trial (day, slot, id, species, sample, waypoints, estimated duration), the
    /// duration per day and in total, and the counterbalancing tables (species x day, species x
    /// slot). Every waypoint is checked through the arm model: reachable with the dish level,
    /// within joint limits, clear of the testbed and every array along each routed move. All
    /// problems are listed at once (exit code 3).
    ///
    /// --fill STORE/NAME@vN plans a follow-up of a dataset version: the stratified waypoints go
    /// where the version's training windows are thin (per species, array bin and band slice,
    /// testbed quadrant), and the plan shows the cells before and expected after. Collect the
    /// follow-up with the same --fill, then build it with the version as parent: every old
    /// trial keeps its split.
    ///
    /// Examples:
    ///   scensory plan examples/campaign-sim.toml
    ///   scensory plan examples/campaign.toml --json > plan.json
    ///   scensory plan follow-up.toml --fill datasets/default@v1
    #[command(verbatim_doc_comment)]
    Plan(PlanArgs),
    /// Run a campaign: purge, baseline gate, load, present, unload, one MCAP file per trial
    ///
    /// Writes DIR/plan.json, DIR/journal.jsonl (every trial state change, fsynced, with each
    /// recording's blake3 hash) and DIR/recordings/<trial>.mcap. Ctrl-C stops motion, parks the
    /// arm, leaves the fan in its safe state and finalizes the open recording (moved to
    /// recordings/aborted/); `--resume` then continues at the exact trial, as it does after a
    /// crash. Exit code 4 when the run stopped or aborted before the campaign was done.
    ///
    /// Without --sim it drives the real rig through the rig file's [hardware] section: the
    /// WidowX on its servo bus, one serial link per array, the fan relay; the operator is
    /// prompted to mount and remove each sample (press Enter when done). Rehearse with the
    /// emulators: `scensory emulate rig --links /tmp/scensory-rig` in another terminal, then
    /// collect examples/campaign-emulated.toml (its rig, examples/rig-emulated.toml, points
    /// there). A link that drops is reconnected and the gap recorded.
    ///
    /// The real rig keeps the campaign's calendar ([campaign] time_zone, UTC by default):
    /// without --day it runs the day whose date is today there and stops when that day is done,
    /// naming the next ("day 2 done; next: day 3 on 2026-12-21 at 09:00"); with no day due today
    /// it runs nothing (exit 3) and names the next day and any missed one. `--day N` runs day N
    /// whatever the date, a missed day late or a future day early: its journal and recordings
    /// carry the date it ran on and that date's culture ages, not the plan's. The simulated rig
    /// runs every remaining day back to back in simulated time.
    ///
    /// Examples:
    ///   scensory collect examples/campaign-emulated.toml --out runs/rehearsal --day 1
    ///   scensory collect examples/campaign-sim.toml --out runs/demo --sim --unattended
    ///   scensory collect examples/campaign-sim.toml --out runs/demo --sim --speed 60
    ///   scensory collect examples/campaign-sim.toml --out runs/demo --sim --resume
    #[command(verbatim_doc_comment)]
    Collect(CollectArgs),
    /// Inspect a campaign directory.
    #[command(subcommand)]
    Campaign(CampaignCommand),
    /// Datasets: build versions from recordings; list, show, diff and verify them.
    #[command(subcommand)]
    Dataset(DatasetCommand),
    /// Plan and collect the small simulated campaign (examples/campaign-sim.toml), then say
    /// where the recordings are
    ///
    /// Runs in simulated time, as fast as the machine allows. Run it again on the same --out to
    /// finish an interrupted demo.
    ///
    /// Example: cargo run --release -- demo --out demo-campaign
    #[command(verbatim_doc_comment)]
    Demo(DemoArgs),
    /// Byte-level emulators of the rig's devices on pseudo-terminals, to rehearse without
    /// hardware
    ///
    /// Each prints the device path it created and runs until Ctrl-C. Point a rig file's
    /// [hardware] section at the paths (examples/rig-emulated.toml points at /tmp/scensory-rig/).
    ///
    /// Examples:
    ///   scensory emulate rig --links /tmp/scensory-rig
    ///   scensory emulate array --id 3 --link /tmp/rfcomm3 --drop-after 20 --garbage-rate 0.01
    ///   scensory emulate servos --link /tmp/ttyDXL --overload 4
    #[command(subcommand, verbatim_doc_comment)]
    Emulate(EmulateCommand),
    /// The real rig: bring-up checks.
    #[command(subcommand)]
    Rig(RigCommand),
    /// Train one of the paper's models or baselines on a dataset version, one run per seed
    ///
    /// Reads the version's training and validation windows (standard-scaled with the manifest's
    /// scaler), trains each seed with early stopping on validation accuracy (best weights
    /// restored), then scores the held-out test split once per seed. Writes OUT/run.json
    /// (dataset, version, manifest hash, resolved config, seeds, test trials),
    /// OUT/seed-N/history.csv and model.bpk, OUT/metrics.json and OUT/report.md (the paper's
    /// Table 1 layout, per class, confusion matrix). OUT must not hold a run already.
    ///
    /// species, direction and distance read the single-array windows (one array's window,
    /// labelled in its frame); multi-species and multi-direction read the multi-array windows
    /// (all six arrays at once, labelled about the testbed centre) with the paper's task-1
    /// models and recipes. A version without the table a task reads is refused, naming it.
    ///
    /// `scensory train compare RUN_A RUN_B` puts two finished runs side by side (see its --help).
    ///
    /// Examples:
    ///   scensory train --dataset demo-campaign/datasets/demo@v1 --task species --model scensory --out runs/species
    ///   scensory train --dataset datasets/fungi@latest --task direction --model rf --seeds 860 --out runs/rf
    ///   scensory train --dataset datasets/fungi@v2 --task species --model mlp --epochs 50 --out runs/mlp --json
    ///   scensory train --dataset datasets/fungi@v2 --task multi-species --seeds 860 --out runs/multi
    ///   scensory train compare runs/species-v1 runs/species-v2
    #[command(verbatim_doc_comment)]
    Train(TrainArgs),
    /// Apply a trained run's model to windows from a Parquet file or a trial recording
    ///
    /// Loads RUN's run.json (model, task, classes), inputs.json (the scaler, the window shape and
    /// how its dataset cut recordings, so the run folder alone is enough) and one seed's weights
    /// (seed-N/model.bpk, or seed-N/model.rf.json for the random forest; default: the run's
    /// first seed). The input is a Parquet file in the layout of the table the run trained on
    /// (e.g. a file under a version's windows_single/split=test/; labels in it are ignored), or
    /// a trial recording (.mcap) for a single-array run: preprocessed and cut as the dataset build
    /// did, every presenting window of every usable array, with no label filter (a legacy bag
    /// with --topic-map). Prints per window its trial, array, window id (its dataset row's id;
    /// for a recording, the id the build gives the windows it keeps) and start time after the
    /// first window, the predicted class with its softmax probability and the two most probable
    /// classes (the forest gives the class only). A Parquet file from another dataset version
    /// than the run's, with another shift, is scored with a warning.
    ///
    /// Examples:
    ///   scensory predict --model runs/species-v2 --input datasets/fungi/v0002/windows_single/split=test/part-0.parquet
    ///   scensory predict --model runs/species-v2 --input recordings/d03-s02.mcap
    ///   scensory predict --model runs/paper --input old-bags/black_trial03.mcap --topic-map examples/topic-map-paper.toml
    ///   scensory predict --model runs/species-v2 --input windows.parquet --seed 6265 --json
    #[command(verbatim_doc_comment)]
    Predict(PredictArgs),
    /// Run trained models on a live array, a replayed recording or the twin: one prediction
    /// per sample
    ///
    /// Loads a run set (--species, --direction, --distance run folders, or one --models file
    /// naming them) and preprocesses each array's stream causally with its dataset's settings:
    /// the trailing mean and the Savitzky-Golay filter evaluated at the newest sample, the
    /// baseline from the first --startup seconds (clean air; nothing is predicted then) with
    /// slow drift tracking after. From then on every 100 ms sample completes a 3 s window and
    /// gets the species (with its probability), the direction bin and the distance from the
    /// predicted species' regressor. Prints one line per update (--json: one JSON object per
    /// line, then a summary object), with --out logs the samples and the predictions
    /// (/scensory/perception/prediction, scensory_msgs/msg/Prediction) to an MCAP file, and
    /// ends with the latency per update on one thread against the 10 ms that 10 Hz allows.
    ///
    /// Sources (one):
    ///   --hardware --rig FILE --array N  the array's link in the rig file's [hardware] section
    ///   --recording FILE              a trial recording replayed (--speed 1 paces it in real time)
    ///   --sim --culture ID --at X,Y,Z the twin: clean air for the start-up, then a culture on
    ///                                 a stand at the point (bed frame, m) for --duration s
    ///
    /// Examples:
    ///   scensory perceive --models runs/perceive.toml --hardware --rig examples/rig-emulated.toml --array 3
    ///   scensory perceive --models runs/perceive.toml --sim --culture p513 --at 0.6,0.5,0.25 --out p.mcap --live
    ///   scensory perceive --species runs/species --direction runs/dir --recording rec/d01-s03.mcap --array 2
    ///   scensory perceive --species runs/species --sim --culture p513 --at 0.6,0.5,0.25 --duration 60 --out p.mcap
    ///   scensory perceive --models runs/perceive.toml --sim --culture x510 --at 0.4,0.3,0.2 --json
    #[command(verbatim_doc_comment)]
    Perceive(PerceiveArgs),
    /// Closed-loop source localization on the mobile twin: the paper's controller on the
    /// models' predictions, beside hill climbing and an oracle-direction controller
    ///
    /// Runs --episodes randomized episodes in the room of --world (its map, air, base and patrol
    /// route): the culture of the room file's species at a random free spot the base can reach,
    /// the patrol one way round or the other in turn. Each episode is driven by each controller
    /// on the same placement and twin seed: `learned` (the run set's predictions into the
    /// world-frame evidence map, then verify, approach, confirm), `hill` (gas-concentration hill
    /// climbing, no models) and `oracle` (the learned controller told the true direction bin).
    /// Per episode: the outcome, the endpoint error (the array's final position to the source),
    /// the time to the first candidate, the path driven; per controller the mean +/- std error
    /// and the success rate (error < 0.5 m). Writes OUT/results.json (each episode with the
    /// controller's decisions, `events`: candidates, verifications, refinements, suppressions,
    /// each with its time) and per episode and
    /// controller a PNG (the evidence over the map with the trajectory, source and endpoint)
    /// and an MCAP for Foxglove: /map and /scensory/perception/evidence (nav_msgs/OccupancyGrid),
    /// /scensory/robot/pose and /tf (map -> base_link), /scensory/perception/prediction.
    ///
    /// Examples:
    ///   scensory localize --world examples/room-lab.toml --models perceive.toml --out loc
    ///   scensory localize --world examples/room-lab.toml --models perceive.toml --controller examples/controller-ours.toml --out loc-ours
    ///   scensory localize --world examples/room-lab.toml --species sp --direction dir --distance dist --episodes 8 --out loc --json
    ///   scensory localize --world examples/room-lab.toml --only hill --out loc-hill   (no models needed)
    #[command(verbatim_doc_comment)]
    Localize(LocalizeArgs),
}

/// Emulators.
#[derive(Debug, Subcommand)]
pub enum EmulateCommand {
    /// A WidowX 200 servo bus (Protocol 2.0): control tables, time-based profiles that move the
    /// joints over time, and an injectable hardware error.
    Servos(EmulateServosArgs),
    /// One sensor array streaming `$SCN` sentences at 10 Hz, in real time, from the simulated
    /// testbed (clean air, or a culture on a stand with --species and --at).
    Array(EmulateArrayArgs),
    /// A whole rig: the servo bus at DIR/ttyDXL, every array at DIR/array0..., a serial fan
    /// relay at DIR/fan and a load station at DIR/operator. The arrays share one twin air that
    /// follows the servos (the dish rides on the arm by forward kinematics), the relay (the
    /// fan) and the station (the culture, from LOAD to UNLOAD): a rehearsal smells the dish.
    Rig(EmulateRigArgs),
}

/// `emulate servos` arguments.
#[derive(Debug, Args)]
pub struct EmulateServosArgs {
    /// A stable name for the device (a symlink to the pseudo-terminal).
    #[arg(long, value_name = "PATH")]
    pub link: Option<PathBuf>,
    /// Servo IDs that overload at their first goal position (Hardware Error Status bit 5).
    #[arg(long, value_name = "ID", value_delimiter = ',')]
    pub overload: Vec<u8>,
    /// Servo IDs that never answer (unplugged).
    #[arg(long, value_name = "ID", value_delimiter = ',')]
    pub missing: Vec<u8>,
}

/// How emulated arrays misbehave.
#[derive(Debug, Args)]
pub struct ArrayFaultArgs {
    /// Drop off (as a Bluetooth link does) after this many seconds connected, and again after
    /// every return.
    #[arg(long, value_name = "S", value_parser = positive)]
    pub drop_after: Option<f64>,
    /// Seconds away after a drop.
    #[arg(long, value_name = "S", value_parser = positive, default_value_t = 2.0)]
    pub away_for: f64,
    /// Share of lines sent corrupted (half bad checksums, half garbage), 0..=1.
    #[arg(long, value_name = "P", value_parser = fraction, default_value_t = 0.0)]
    pub garbage_rate: f64,
    /// Seeds the simulated readings and the corruption.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
}

/// `emulate array` arguments.
#[derive(Debug, Args)]
pub struct EmulateArrayArgs {
    /// Which of the rig's arrays it plays.
    #[arg(long, value_name = "N")]
    pub id: u8,
    /// A culture of this species (DESIGN section 3) in the box from the start (default: clean
    /// air).
    #[arg(long, value_name = "ID", requires = "at")]
    pub species: Option<String>,
    /// Where its dish stands, `x,y,z` in the bed frame (m).
    #[arg(long, value_name = "X,Y,Z", value_parser = point, allow_hyphen_values = true, requires = "species")]
    pub at: Option<[f64; 3]>,
    /// A stable name for the device (default /tmp/scensory-array<N>).
    #[arg(long, value_name = "PATH")]
    pub link: Option<PathBuf>,
    /// Faults.
    #[command(flatten)]
    pub faults: ArrayFaultArgs,
    /// The rig (array placement).
    #[command(flatten)]
    pub rig: RigArg,
}

/// `emulate rig` arguments.
#[derive(Debug, Args)]
pub struct EmulateRigArgs {
    /// The folder of device names (created): ttyDXL, array0..array5, fan, operator.
    #[arg(long, value_name = "DIR")]
    pub links: PathBuf,
    /// Arrays not to start (to rehearse an absent one).
    #[arg(long, value_name = "ID", value_delimiter = ',')]
    pub without: Vec<u8>,
    /// Servo IDs that overload at their first goal position (Hardware Error Status bit 5).
    #[arg(long, value_name = "ID", value_delimiter = ',')]
    pub overload: Vec<u8>,
    /// Faults of every array.
    #[command(flatten)]
    pub faults: ArrayFaultArgs,
    /// The rig (array placement).
    #[command(flatten)]
    pub rig: RigArg,
    /// Print the device paths as JSON (one line) once everything is up.
    #[arg(long)]
    pub json: bool,
}

/// Real rig commands.
#[derive(Debug, Subcommand)]
pub enum RigCommand {
    /// The technician's bring-up check: ping and identify every servo, bring the arm up and
    /// read its joints, read every array for 5 s (rate, value ranges, bad lines), switch the fan
    /// on and off
    ///
    /// One line per item with PASS or FAIL; exit code 5 when any item fails.
    ///
    /// Examples:
    ///   scensory rig check examples/rig-emulated.toml
    ///   scensory rig check /etc/scensory/rig.toml --json
    #[command(verbatim_doc_comment)]
    Check(RigCheckArgs),
}

/// `rig check` arguments.
#[derive(Debug, Args)]
pub struct RigCheckArgs {
    /// The rig file (TOML) with its [hardware] section.
    #[arg(value_name = "RIG")]
    pub rig: PathBuf,
    /// Seconds of array data to read.
    #[arg(long, value_name = "S", value_parser = positive, default_value_t = 5.0)]
    pub read_s: f64,
    /// Print the items as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `plan` arguments.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The campaign file (TOML); it names its rig file.
    #[arg(value_name = "CAMPAIGN")]
    pub campaign: PathBuf,
    /// Print the whole plan as JSON (the same document `collect` writes to plan.json).
    #[arg(long)]
    pub json: bool,
    /// Plan a follow-up that fills what this dataset version lacks.
    #[arg(long, value_name = "STORE/NAME@vN")]
    pub fill: Option<String>,
}

/// `collect` arguments.
#[derive(Debug, Args)]
pub struct CollectArgs {
    /// The campaign file (TOML).
    #[arg(value_name = "CAMPAIGN")]
    pub campaign: PathBuf,
    /// The campaign directory (created; with --resume, the one to continue).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Run on the simulated testbed.
    #[arg(long)]
    pub sim: bool,
    /// Continue the run in --out at the exact next trial.
    #[arg(long)]
    pub resume: bool,
    /// Run only this day's remaining trials, whatever today's date (on the real rig the
    /// default is the day due today).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub day: Option<u32>,
    /// Nobody at the rig: no prompts (the simulated operator mounts the samples).
    #[arg(long)]
    pub unattended: bool,
    /// Simulated seconds per wall second (--sim only; default: as fast as possible).
    #[arg(long, value_name = "X", value_parser = positive, requires = "sim")]
    pub speed: Option<f64>,
    /// Print the session summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Run the follow-up plan that fills what this dataset version lacks (as `plan --fill`;
    /// a resume needs it again, the plan's hash pins it).
    #[arg(long, value_name = "STORE/NAME@vN")]
    pub fill: Option<String>,
    /// The live view.
    #[command(flatten)]
    pub live: LiveArgs,
}

/// The live view, on `collect`, `perceive` and `localize`.
#[derive(Debug, Args)]
pub struct LiveArgs {
    /// Stream what is recorded to Foxglove as it is written, with the baseline gate per array:
    /// a WebSocket server on ADDR (default 127.0.0.1:8765, this machine only; --live=0.0.0.0:8765
    /// lets others connect). In Foxglove: Open connection, Foxglove WebSocket, ws://ADDR;
    /// import examples/foxglove-layout.json for the panels. A slow or absent viewer never
    /// slows the run or costs the files a message.
    #[arg(
        long,
        value_name = "ADDR",
        num_args = 0..=1,
        require_equals = true,
        default_missing_value = scensory_live::DEFAULT_ADDR
    )]
    pub live: Option<std::net::SocketAddr>,
}

/// Campaign directory commands.
#[derive(Debug, Subcommand)]
pub enum CampaignCommand {
    /// Done and remaining trials, per-trial QC, and where a resume would start
    ///
    /// Example: scensory campaign status runs/demo --json
    #[command(verbatim_doc_comment)]
    Status(StatusArgs),
    /// Pictures of every trial and of the campaign: one HTML page that opens offline, and its
    /// PNGs beside it
    ///
    /// Writes OUT/report.html (every figure embedded, so the one file can be mailed), the
    /// campaign figures OUT/recovery.png, qc.png, species-by-day.png and coverage.png, and
    /// OUT/trials/<trial>.png: each array's gas channels against its clean air with the phases
    /// shaded, the gate's window and pass, waypoint arrivals and gaps marked. A recording that
    /// cannot be read is left out and listed; the page is written last, so a report that
    /// failed is never a finished-looking one. Reads the campaign folder only: it may run
    /// beside a collect session.
    ///
    /// Example: scensory campaign report runs/demo --out runs/demo/report
    #[command(verbatim_doc_comment)]
    Report(ReportArgs),
}

/// `campaign report` arguments.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The campaign directory.
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// Where the report goes (created) [default: DIR/report]
    #[arg(long, value_name = "OUT")]
    pub out: Option<PathBuf>,
    /// Print what was written as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `campaign status` arguments.
#[derive(Debug, Args)]
pub struct StatusArgs {
    /// The campaign directory.
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// Re-hash every completed trial's recording against the journal (exit 5 if one is
    /// missing or altered).
    #[arg(long)]
    pub verify: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Dataset commands.
#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Build the next version of a dataset from trial recordings
    ///
    /// Reads every recording (a campaign directory's recordings/, a folder searched for .mcap
    /// files at any depth, ROS 2 bag folders included, or files), puts each array on a 100 ms
    /// grid, smooths (trailing mean 10, Savitzky-Golay 41/2),
    /// subtracts the clean-air baseline before `present`, adds the positive shift fitted on the
    /// training trials, and cuts 30-sample windows: single-array ones labelled in each array's
    /// frame (stable-pose, distance-band and boundary filters) and multi-array ones labelled in
    /// `bed`. Whole trials are held out for test and, by default, for validation too, drawn
    /// per species (a fifth of its other trials, one at least when it has two); a trial whose
    /// recording the parent version (by default the latest) has keeps its split there, and the
    /// split rule is the parent's unless --config sets [split] (the split flags set parts of it
    /// either way). A trial is
    /// its id (CAMPAIGN.dDD-sSS) and its recording's content: two different recordings under
    /// one id stop the build naming both; a trial recorded again since the parent needs
    /// --keep-split or --redraw-split. Writes STORE/NAME/vNNNN/ (samples/, windows_single/,
    /// windows_multi/, splits.json, manifest.json), published atomically. Files that cannot be
    /// used are listed with the reason and skipped; warnings name splits `train` would refuse
    /// or that measure little (a class missing from a split, one test trial of a species).
    /// With --strict either publishes nothing. Flags override the --config file; its defaults
    /// are the paper's.
    ///
    /// Examples:
    ///   scensory dataset build --recordings demo-campaign --store datasets --name demo --test-days 2 --validate-by windows
    ///   scensory dataset build --recordings runs/a runs/b --store datasets --name fungi
    ///   scensory dataset build --recordings runs/a runs/b --store datasets --name fungi --config dataset.toml
    ///   scensory dataset build --recordings runs/c --store datasets --name fungi --splits edited-splits.json
    ///   scensory dataset build --recordings old-bags --store datasets --name paper --topic-map examples/topic-map-paper.toml
    #[command(verbatim_doc_comment)]
    Build(Box<DatasetBuildArgs>),
    /// List the datasets in a store and their versions
    List(StoreArgs),
    /// Show one version: trials per split, rows, classes, bins, filters, skipped files
    ///
    /// Example: scensory dataset show demo@latest --store demo-campaign/datasets
    /// Example: scensory dataset show demo@v1 --store demo-campaign/datasets --plots balance/
    #[command(verbatim_doc_comment)]
    Show(DatasetShowArgs),
    /// Compare two versions: trials added, removed and re-recorded (blake3 before and after),
    /// campaigns added, split and config changes and where the split rule came from, row deltas
    ///
    /// Example: scensory dataset diff fungi@v1 fungi@v2 --store datasets
    #[command(verbatim_doc_comment)]
    Diff(DiffArgs),
    /// Re-hash every file of a version against its manifest (exit 5 if any differs)
    ///
    /// Example: scensory dataset verify fungi@v2 --store datasets
    #[command(verbatim_doc_comment)]
    Verify(ShowArgs),
}

/// How validation is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ValidateBy {
    /// Whole trials.
    Trials,
    /// Windows of the training trials, stratified by species and bin.
    Windows,
}

/// `dataset build` arguments.
#[derive(Debug, Args)]
pub struct DatasetBuildArgs {
    /// Campaign directories, folders of .mcap files, or .mcap files.
    #[arg(long, value_name = "PATH", num_args = 1.., required = true)]
    pub recordings: Vec<PathBuf>,
    /// The store root.
    #[arg(long, value_name = "DIR")]
    pub store: PathBuf,
    /// Dataset name (the store folder).
    #[arg(long, value_name = "NAME")]
    pub name: String,
    /// Build parameters (TOML: [preprocess], [windows], [split]; a manifest's `config` in TOML).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Inherit trial splits from this version (default: the latest of --name).
    #[arg(long, value_name = "NAME@vN", conflicts_with = "no_parent")]
    pub parent: Option<scensory_dataset::store::DatasetRef>,
    /// Inherit nothing: assign every trial by the split rule.
    #[arg(long)]
    pub no_parent: bool,
    /// An edited splits.json: its trials take its splits (over the parent's).
    #[arg(long, value_name = "FILE")]
    pub splits: Option<PathBuf>,
    /// A trial recorded again since the parent keeps the split its old recording had.
    #[arg(long, conflicts_with = "redraw_split")]
    pub keep_split: bool,
    /// A trial recorded again since the parent is assigned by the rule, as a new trial.
    #[arg(long)]
    pub redraw_split: bool,
    /// Publish nothing if any file is skipped, any array unusable, or any warning raised.
    #[arg(long)]
    pub strict: bool,
    /// Import legacy ROS 2 bags (one std_msgs/Float32 topic per channel, e.g. the paper's
    /// /A0_sensor_data ... /Temp_sensor_data) through this topic map; see
    /// examples/topic-map-paper.toml.
    #[arg(long, value_name = "FILE")]
    pub topic_map: Option<PathBuf>,
    /// With --topic-map: the rig file giving the array poses (default: examples/rig.toml).
    #[arg(long, value_name = "FILE", requires = "topic_map")]
    pub rig: Option<PathBuf>,
    /// Hold out every trial of these days for test (comma-separated; day 1 is the first).
    #[arg(long, value_name = "D,D", value_delimiter = ',', value_parser = clap::value_parser!(u32).range(1..), conflicts_with_all = ["test_trials", "test_fraction"])]
    pub test_days: Vec<u32>,
    /// Hold out these trials for test (comma-separated ids).
    #[arg(
        long,
        value_name = "ID,ID",
        value_delimiter = ',',
        conflicts_with = "test_fraction"
    )]
    pub test_trials: Vec<String>,
    /// Hold out each trial for test with this probability (seeded by its id) [default: the
    /// parent's rule, else 0.2].
    #[arg(long, value_name = "F", value_parser = fraction)]
    pub test_fraction: Option<f64>,
    /// Validation: whole trials, or windows stratified by species and bin [default: the
    /// parent's, else trials].
    #[arg(long, value_name = "BY")]
    pub validate_by: Option<ValidateBy>,
    /// Fraction of each species' non-test trials (at least one of two or more; or of each
    /// class's windows) for validation [default: the parent's, else 0.2].
    #[arg(long, value_name = "F", value_parser = fraction)]
    pub validation_fraction: Option<f64>,
    /// Seed of the split draws [default: the parent's, else 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Samples between window starts [default: 10].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub stride: Option<u32>,
    /// Print the manifest as JSON.
    #[arg(long)]
    pub json: bool,
}

/// A store.
#[derive(Debug, Args)]
pub struct StoreArgs {
    /// The store root.
    #[arg(long, value_name = "DIR")]
    pub store: PathBuf,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// One version of a store.
#[derive(Debug, Args)]
pub struct ShowArgs {
    /// NAME@vN, NAME@latest or NAME.
    #[arg(value_name = "NAME@vN")]
    pub dataset: scensory_dataset::store::DatasetRef,
    #[command(flatten)]
    pub store: StoreArgs,
}

/// `dataset show` arguments.
#[derive(Debug, Args)]
pub struct DatasetShowArgs {
    /// The version.
    #[command(flatten)]
    pub version: ShowArgs,
    /// Also draw the version's balance into DIR (created): classes.png, the windows per
    /// species and split; bins.png, per split and array the windows per direction bin and
    /// distance slice, and the multi-array windows per testbed quadrant.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
}

/// Two versions of a store.
#[derive(Debug, Args)]
pub struct DiffArgs {
    /// The older version.
    #[arg(value_name = "NAME@vA")]
    pub from: scensory_dataset::store::DatasetRef,
    /// The newer version.
    #[arg(value_name = "NAME@vB")]
    pub to: scensory_dataset::store::DatasetRef,
    #[command(flatten)]
    pub store: StoreArgs,
}

/// `train` arguments: a training run, or a subcommand on finished runs.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct TrainArgs {
    /// Work on finished runs, or run the ablation, instead of training once.
    #[command(subcommand)]
    pub command: Option<TrainCommand>,
    #[command(flatten)]
    pub run: RunArgs,
}

/// What a training run is: the dataset, task, model, seeds and the folder it writes.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The dataset version: STORE/NAME@vN, STORE/NAME@latest or STORE/NAME (the part before the
    /// last `/` is the store folder).
    #[arg(long, value_name = "STORE/NAME@vN", required = true)]
    pub dataset: Option<String>,
    /// What to predict.
    #[arg(long, value_enum, required = true)]
    pub task: Option<TaskArg>,
    /// Which model: the paper's (`scensory`) or a static-feature baseline.
    #[arg(long, value_enum, default_value = "scensory")]
    pub model: ModelArg,
    /// Seeds, one training each.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "860,6265,15795,54886,76820"
    )]
    pub seeds: Vec<u64>,
    /// Most epochs per seed (early stopping usually ends sooner; at most 100000).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..=MAX_EPOCHS))]
    pub epochs: u64,
    /// The run folder (created; must not hold a run).
    #[arg(long, value_name = "DIR", required = true)]
    pub out: Option<PathBuf>,
    /// Where burn models train: `cpu` (burn's flex backend, deterministic for a seed) or `cuda`,
    /// `cuda:N` (a GPU; needs a build with `--features cuda`). The forest always uses the CPU.
    #[arg(long, default_value = "cpu", value_name = "cpu|cuda[:N]")]
    pub device: Compute,
    /// Train without first checking the version's files against its manifest (set, sizes,
    /// BLAKE3 hashes); run.json records that the check was skipped.
    #[arg(long)]
    pub no_verify: bool,
    /// Print run.json and metrics.json as one JSON document instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// `predict` arguments.
#[derive(Debug, Args)]
pub struct PredictArgs {
    /// The run folder (what `scensory train --out` wrote).
    #[arg(long, value_name = "RUN")]
    pub model: PathBuf,
    /// A Parquet file of window rows, or a trial recording (.mcap).
    #[arg(long, value_name = "FILE")]
    pub input: PathBuf,
    /// Whose weights to use (one of the run's seeds; default: the first).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Read --input as a legacy ROS 2 bag through this topic map (as `dataset build` does).
    #[arg(long, value_name = "FILE")]
    pub topic_map: Option<PathBuf>,
    /// With --topic-map: the rig file giving the array poses (default: examples/rig.toml).
    #[arg(long, value_name = "FILE", requires = "topic_map")]
    pub rig: Option<PathBuf>,
    /// Print one JSON document (the run, the seed and one object per window).
    #[arg(long)]
    pub json: bool,
}

/// The run set `perceive` and `localize` apply.
#[derive(Debug, Args)]
pub struct RunSetArgs {
    /// The species run folder.
    #[arg(long, value_name = "RUN", conflicts_with = "models")]
    pub species: Option<PathBuf>,
    /// The direction run folder.
    #[arg(long, value_name = "RUN", conflicts_with = "models")]
    pub direction: Option<PathBuf>,
    /// The distance run folder (needs --species: its regressor is the predicted species').
    #[arg(long, value_name = "RUN", conflicts_with = "models")]
    pub distance: Option<PathBuf>,
    /// A TOML file naming the runs: species, direction, distance (paths relative to it), seed.
    #[arg(long, value_name = "FILE")]
    pub models: Option<PathBuf>,
    /// Whose weights to use (a seed every run has; default: each run's first).
    #[arg(long)]
    pub seed: Option<u64>,
}

/// `localize` arguments.
#[derive(Debug, Args)]
pub struct LocalizeArgs {
    /// The room (TOML; its map beside it): see examples/room-lab.toml.
    #[arg(long, value_name = "FILE")]
    pub world: PathBuf,
    /// The runs (species, direction and distance: the learned and oracle controllers need all
    /// three; hill climbing alone needs none).
    #[command(flatten)]
    pub runs: RunSetArgs,
    /// Episodes (each run by every controller on the same culture placement).
    #[arg(long, value_name = "N", default_value_t = 40, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub episodes: u32,
    /// Seeds the placements, the twin and the odometry.
    #[arg(long = "episode-seed", value_name = "S", default_value_t = 1)]
    pub episode_seed: u64,
    /// The controller's parameters (TOML; default: the paper's where it gives them).
    #[arg(long, value_name = "FILE")]
    pub controller: Option<PathBuf>,
    /// Simulated seconds an episode may last (at most a day).
    #[arg(long, value_name = "S", value_parser = episode_seconds, default_value_t = 600.0)]
    pub max_s: f64,
    /// Clean air the array's stream starts with (s), before the base moves.
    #[arg(long, value_name = "S", value_parser = positive, default_value_t = 10.0)]
    pub startup: f64,
    /// Only these controllers (default all three: learned, hill, oracle).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub only: Vec<ControllerKind>,
    /// Where the per-episode pictures and results.json go (must not hold results already).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Print one JSON document (every episode and the summary) instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// The live view: every episode's log as it is written.
    #[command(flatten)]
    pub live: LiveArgs,
}

/// The controllers `localize` runs side by side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// The paper's controller on the models' predictions.
    Learned,
    /// Gas-concentration hill climbing (no models).
    Hill,
    /// The paper's controller told the true direction bin (the ceiling).
    Oracle,
}

/// `perceive` arguments.
#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["hardware", "recording", "sim"])))]
pub struct PerceiveArgs {
    /// The runs.
    #[command(flatten)]
    pub runs: RunSetArgs,
    /// Read a live array: the link --rig's [hardware] section gives array --array.
    #[arg(long, requires_all = ["rig", "array"])]
    pub hardware: bool,
    /// Replay a trial recording (.mcap).
    #[arg(long, value_name = "FILE")]
    pub recording: Option<PathBuf>,
    /// Run the twin with a culture on a stand (--culture, --at).
    #[arg(long, requires_all = ["culture", "at"])]
    pub sim: bool,
    /// With --sim: the culture's species id (DESIGN section 3), e.g. p513.
    #[arg(long, value_name = "ID", requires = "sim")]
    pub culture: Option<String>,
    /// With --sim: where its dish stands, `x,y,z` in the bed frame (m).
    #[arg(long, value_name = "X,Y,Z", value_parser = point, allow_hyphen_values = true, requires = "sim")]
    pub at: Option<[f64; 3]>,
    /// With --sim: the twin's seed.
    #[arg(long, value_name = "N", default_value_t = 0, requires = "sim")]
    pub sim_seed: u64,
    /// The rig file: the arrays' link with --hardware, the geometry with --sim (default: the
    /// built-in examples/rig.toml).
    #[arg(long, value_name = "FILE")]
    pub rig: Option<PathBuf>,
    /// Only this array (required with --hardware; default: every array of the source).
    #[arg(long, value_name = "N")]
    pub array: Option<u8>,
    /// Seconds to run after the start-up (--hardware: default until Ctrl-C; --sim: default 60).
    #[arg(long, value_name = "S", value_parser = positive)]
    pub duration: Option<f64>,
    /// Pace a replay or the twin at this multiple of real time (default: as fast as it goes).
    #[arg(long, value_name = "X", value_parser = positive, conflicts_with = "hardware")]
    pub speed: Option<f64>,
    /// Clean air at the start (s): filters warm up, the baseline is taken; no predictions.
    #[arg(long, value_name = "S", value_parser = positive, default_value_t = 10.0)]
    pub startup: f64,
    /// Log the samples and the predictions to this MCAP file.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// One JSON object per update (then one summary object) instead of the text lines.
    #[arg(long)]
    pub json: bool,
    /// The live view (it streams what --out logs, so it needs --out).
    #[command(flatten)]
    pub live: LiveArgs,
}

/// `train` subcommands.
#[derive(Debug, Subcommand)]
pub enum TrainCommand {
    /// Compare two finished runs on their common test trials (B is the candidate, A the reference)
    ///
    /// Reads RUN_A and RUN_B (run.json, metrics.json) and scores both on the test trials they
    /// share with the same recording (the blake3 each run recorded from its manifest); every
    /// other test trial is dropped and named with why (only in A, only in B, or recorded
    /// again). On that common set it prints accuracy and macro precision / recall / F1 (%,
    /// mean ± sample std over seeds) for A and B, the difference B - A, each seed pair's
    /// accuracies, and a verdict on accuracy paired by seed (A's i-th seed with B's i-th): B
    /// beats A when the mean paired difference exceeds its sample std, A beats B the other way
    /// round, anything closer is "no clear difference", fewer than two pairs no verdict. Runs
    /// on different dataset versions (the retraining case, v1 against v2) compare fine.
    ///
    /// Refused (exit code 3, every reason listed) when the tasks or the classes differ, no test
    /// trial is common with the same recording, or a run predates per-trial test results.
    ///
    /// Examples:
    ///   scensory train compare runs/species-v1 runs/species-v2
    ///   scensory train compare runs/rf runs/species-v2 --json
    #[command(verbatim_doc_comment)]
    Compare(CompareArgs),
    /// Leave-one-channel-out ablation: which channels the model relies on
    ///
    /// Trains the full run into OUT/all/, then one run per channel with that channel removed
    /// from every window (every array's, for the multi-array tasks) into OUT/without-<channel>/,
    /// with the same task, model, recipe and seeds. Writes OUT/ablation.json and OUT/ablation.md:
    /// per channel the test accuracy and macro F1 (mean ± std over seeds) and the drop from the
    /// full run, the largest drop first. That is ten runs: with the paper's model and five seeds
    /// it takes a while; the random forest takes minutes. Classification tasks only.
    ///
    /// Examples:
    ///   scensory train ablate --dataset datasets/fungi@v2 --task species --model rf --out runs/ablate-rf
    ///   scensory train ablate --dataset datasets/fungi@v2 --task multi-species --seeds 860 --out runs/ablate-multi --json
    #[command(verbatim_doc_comment)]
    Ablate(RunArgs),
}

/// `train compare` arguments.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The reference run folder.
    #[arg(value_name = "RUN_A")]
    pub a: PathBuf,
    /// The candidate run folder.
    #[arg(value_name = "RUN_B")]
    pub b: PathBuf,
    /// Print the comparison (or the reasons for refusing it) as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `train --task`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TaskArg {
    /// The species (classes from the dataset).
    Species,
    /// The direction bin (4 classes).
    Direction,
    /// The source distance (m): one regressor per species, scored on that species' test windows.
    Distance,
    /// The species from one synchronized window of all arrays (the `windows_multi` table).
    MultiSpecies,
    /// The direction bin about the testbed centre from all arrays at once (`windows_multi`).
    MultiDirection,
}

/// `train --model`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelArg {
    /// The paper's model for the task.
    Scensory,
    /// Static features (per-channel mean, std, max) into an MLP.
    Mlp,
    /// Static features into a random forest.
    Rf,
    /// Static features and the window's texture (the spread of its first and second
    /// differences, per channel) into a random forest: ours, not the paper's; it sees the
    /// twin's direction cues, which live in how rough a signal is.
    RfTextured,
    /// The Drosophila-inspired denoise (per-channel filter), aggregate (glomeruli with divisive
    /// normalisation), MLP (Kenyon-cell expansion) baseline; classification tasks only.
    Drosophila,
}

/// `demo` arguments.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Where to write the campaign directory.
    #[arg(long, value_name = "DIR", default_value = "demo-campaign")]
    pub out: PathBuf,
    /// The campaign to run.
    #[arg(
        long,
        value_name = "FILE",
        default_value = "examples/campaign-sim.toml"
    )]
    pub campaign: PathBuf,
    /// Most epochs of each quick training run at the end (one seed; the test split is day 2).
    #[arg(long, value_name = "N", default_value_t = 8, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=MAX_EPOCHS))]
    pub epochs: usize,
}

/// Simulator commands.
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Hold a source at a point (or none) and record all arrays' nine channels at 10 Hz
    ///
    /// Compare the twin with your own rig: the same placement gives the same readings for the
    /// same seed. Without --csv it prints, per array, the clean-air baseline (the last 5 s before
    /// the source is placed, else the first sample), the peak excursion of each gas channel and
    /// the humidity/temperature range. With --csv every sample goes to stdout, with a header.
    ///
    /// Species: x510, p_toxicarium, p513, t508, b_adusta (or `none`).
    ///
    /// Examples:
    ///   scensory sim probe --species p513 --at 0.95,0.55,0.25 --seconds 60 --purge-first
    ///   scensory sim probe --species none --seconds 600 --csv > clean-air.csv
    ///   scensory sim probe --script examples/probe.toml --csv > probe.csv
    #[command(verbatim_doc_comment)]
    Probe(ProbeArgs),
    /// Judge the twin's difficulty against the paper: collect a calibration campaign, build
    /// it, and score reference models on it
    ///
    /// The procedure of sim-physics.md section 7, in one command: the campaign (default: the
    /// built-in examples/campaign.toml) is collected on the twin for --trials trials (whole
    /// days of its trials_per_day; its pinned [[trials]] are dropped), built into a dataset,
    /// and judged with trial-grouped cross-validation over every trial: a random forest on
    /// static features, the same forest on the log-ratios of the gas channels (the window's
    /// composition), one on both and the window's texture (the spread of its differences:
    /// how smooth the signal is) and a logistic regression on section 7's features, the best
    /// scoring.
    ///
    /// Figures, each beside its band and floor: single-array species (60-80 %) and direction
    /// (50-70 %); six arrays (one array + 5 pts species, + 10 pts direction); how often the
    /// strongest-reading array is the nearest, each array's reading over its own median
    /// (>= 60 %; the raw readings' share beside it); distance forest MAE (the better of
    /// the static and textured forests, 15 % below the mean predictor); leakage guards that must stay near chance (species from the baseline,
    /// from T/RH, from the array id, from the time of day: <= 25 %; from total magnitude:
    /// <= 35 %); the species oracle given the true trial mixture (80-92 %); the confusion
    /// structure; the real data's marginals (MOx p99, HCHO max, RH and T ranges, response
    /// time shapes, clean-air noise). Each judged accuracy has its 95 % interval over the
    /// trials (whole trials resampled): how far another campaign of as many trials might
    /// move it. Exit code 5 when any figure is outside its band.
    ///
    /// With --against STORE/NAME@vN (a version built from a lab's real recordings), the twin
    /// runs on the rig file those recordings were made on, and the version's marginals are
    /// shown beside the twin's.
    ///
    /// Examples:
    ///   scensory sim calibrate                      the default campaign, 100 trials
    ///   scensory sim calibrate --trials 20 --json   quick and rough, for scripts
    ///   scensory sim calibrate --campaign mine.toml --out cal/   keep what it collected
    ///   scensory sim calibrate --against lab/datasets/rig-a@v3   the twin beside a real rig
    #[command(verbatim_doc_comment)]
    Calibrate(CalibrateArgs),
    /// Fit the twin's marginal knobs to a lab's real dataset version, and print the [sim]
    /// table that makes the twin match it
    ///
    /// Runs the calibration campaign (as `sim calibrate` writes it: --campaign, --trials,
    /// --seed) on the rig file of the version's recordings, measures the same marginals as the
    /// version's, and moves each knob by what its marginal says, --iterations times: the
    /// emission scale by the HCHO maximum (the HCHO cell is linear), the MOx output gain by
    /// the MOx p99 after baseline, the MOx white noise by the clean-air noise (in quadrature
    /// with the twin's other noise), the room temperature and humidity ranges by the T and RH
    /// ranges, and the eddy diffusivity range by the rise time. It starts from the campaign's
    /// own [sim] (the built-in twin if it has none) and prints the marginals before and after
    /// beside the lab's, the knobs before and after, and the [sim] table to paste into a
    /// campaign (also written to OUT/sim.toml). Exit code 5 when a fitted marginal is still
    /// more than its tolerance from the lab's after the last iteration.
    ///
    /// Examples:
    ///   scensory sim fit --against lab/datasets/rig-a@v3 --out fit/
    ///   scensory sim fit --against lab/datasets/rig-a@v3 --trials 50 --iterations 6 --json
    #[command(verbatim_doc_comment)]
    Fit(FitArgs),
}

/// `sim fit` arguments.
#[derive(Debug, Args)]
pub struct FitArgs {
    /// The lab's version the twin is fitted to (STORE/NAME@vN).
    #[arg(long, value_name = "STORE/NAME@vN")]
    pub against: String,
    /// Campaign file whose species, trial template, gate and starting [sim] the fit runs
    /// (default: the built-in examples/campaign.toml); its rig is replaced by the version's.
    #[arg(long, value_name = "FILE")]
    pub campaign: Option<PathBuf>,
    /// Trials each iteration collects, rounded up to whole days.
    #[arg(long, value_name = "N", default_value_t = 20, value_parser = clap::builder::RangedU64ValueParser::<u32>::new().range(1..=2000))]
    pub trials: u32,
    /// Seeds the twin's campaigns.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Fixed-point steps (each collects --trials trials).
    #[arg(long, value_name = "K", default_value_t = 8, value_parser = clap::builder::RangedU64ValueParser::<u32>::new().range(1..=20))]
    pub iterations: u32,
    /// Keep every iteration's campaign and dataset, and sim.toml, in DIR (run again to resume);
    /// default: a temporary folder, removed at the end (the [sim] table is still printed).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `sim calibrate` arguments.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Campaign file whose rig, species, trial template, gate and [sim] are calibrated
    /// (default: the built-in examples/campaign.toml).
    #[arg(long, value_name = "FILE")]
    pub campaign: Option<PathBuf>,
    /// A lab's version (STORE/NAME@vN): run on the rig its recordings were made on and show
    /// its marginals beside the twin's.
    #[arg(long, value_name = "STORE/NAME@vN")]
    pub against: Option<String>,
    /// Trials to collect, rounded up to whole days.
    #[arg(long, value_name = "N", default_value_t = 100, value_parser = clap::builder::RangedU64ValueParser::<u32>::new().range(5..=2000))]
    pub trials: u32,
    /// Seeds the calibration campaign (its twin, order and waypoints) and the folds.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Folds of the trial-grouped cross-validation.
    #[arg(long, value_name = "K", default_value_t = 5, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(2..=20))]
    pub folds: usize,
    /// Keep the calibration campaign and its dataset in DIR (run again to resume collecting);
    /// default: a temporary folder, removed at the end.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `sim probe` arguments.
#[derive(Debug, Args)]
pub struct ProbeArgs {
    #[command(flatten)]
    pub rig: RigArg,
    /// A scripted run (TOML: purge_s, baseline_s, species, [[point]] at + dwell_s, [sim]);
    /// replaces --species/--at/--seconds/--purge-first.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["species", "at", "seconds", "purge_first"])]
    pub script: Option<PathBuf>,
    /// Species id of the source, or `none` for clean air.
    #[arg(long, value_name = "ID")]
    pub species: Option<String>,
    /// Source position X,Y,Z in `bed` (m).
    #[arg(long, value_name = "X,Y,Z", value_parser = point)]
    pub at: Option<[f64; 3]>,
    /// How long to hold the source (s).
    #[arg(long, default_value_t = 60.0, value_parser = finite)]
    pub seconds: f64,
    /// Purge with the fan for 5 min and wait 30 s of clean air before placing the source.
    #[arg(long)]
    pub purge_first: bool,
    /// Master seed (overrides the script's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Simulator config (TOML, a `[sim]` table); a script's own `[sim]` wins over it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Write every sample as CSV (header row first) to stdout.
    #[arg(long, conflicts_with = "json")]
    pub csv: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Where a rig file comes from.
#[derive(Debug, Args)]
pub struct RigArg {
    /// Rig geometry file (TOML). Without it, the built-in copy of `examples/rig.toml`.
    #[arg(long, value_name = "FILE")]
    pub rig: Option<PathBuf>,
}

/// Arm commands.
#[derive(Debug, Subcommand)]
pub enum ArmCommand {
    /// Forward kinematics: joint angles -> `ee_gripper_link` in the arm base frame and the dish
    /// centre in the testbed frame `bed`.
    ///
    /// Example: scensory arm fk 0 -1.88 1.5 0.8 0   (the sleep pose)
    #[command(allow_negative_numbers = true)]
    Fk(FkArgs),
    /// Inverse kinematics: a dish-centre position -> joint angles holding the dish level, or
    /// the reason it cannot be reached (out of reach, joint limit, collision; exit code 3).
    ///
    /// Example: scensory arm ik 0.95 0.55 0.25
    #[command(allow_negative_numbers = true)]
    Ik(IkArgs),
}

/// `arm fk` arguments.
#[derive(Debug, Args)]
pub struct FkArgs {
    /// Waist angle (rad, or deg with --deg).
    #[arg(value_parser = finite)]
    pub waist: f64,
    /// Shoulder angle.
    #[arg(value_parser = finite)]
    pub shoulder: f64,
    /// Elbow angle.
    #[arg(value_parser = finite)]
    pub elbow: f64,
    /// Wrist angle.
    #[arg(value_parser = finite)]
    pub wrist_angle: f64,
    /// Wrist rotation.
    #[arg(value_parser = finite)]
    pub wrist_rotate: f64,
    /// Read the angles as degrees.
    #[arg(long)]
    pub deg: bool,
    #[command(flatten)]
    pub rig: RigArg,
    /// Print JSON (metres, radians) instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Frames a target can be given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Frame {
    /// The testbed frame (origin at a floor corner).
    Bed,
    /// The arm's base_link frame.
    Base,
}

/// `arm ik` arguments.
#[derive(Debug, Args)]
pub struct IkArgs {
    /// Dish centre x (m).
    #[arg(value_parser = finite)]
    pub x: f64,
    /// Dish centre y (m).
    #[arg(value_parser = finite)]
    pub y: f64,
    /// Dish centre z (m).
    #[arg(value_parser = finite)]
    pub z: f64,
    /// Frame of the target.
    #[arg(long, value_enum, default_value_t = Frame::Bed)]
    pub frame: Frame,
    #[command(flatten)]
    pub rig: RigArg,
    /// Print JSON (metres, radians) instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Waypoint generators.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Generator {
    /// Explicit `bed` points (--point X,Y,Z, repeated).
    List,
    /// A lattice over the testbed (--spacing, --heights); unreachable points are skipped.
    Grid,
    /// Seeded draw that covers every array's four bins and distance band evenly.
    Stratified,
}

/// `waypoints` arguments.
#[derive(Debug, Args)]
pub struct WaypointsArgs {
    #[command(flatten)]
    pub rig: RigArg,
    /// How waypoints are generated.
    #[arg(long, value_enum, default_value_t = Generator::Stratified)]
    pub generator: Generator,
    /// Number of waypoints (stratified, 1 to 1000).
    #[arg(long, default_value_t = 40, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=scensory_arm::MAX_STRATIFIED as u64))]
    pub count: usize,
    /// Seed for the stratified draw (same seed, same plan).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A `bed` point X,Y,Z in metres (list generator; repeat the flag).
    #[arg(long = "point", value_name = "X,Y,Z", value_parser = point)]
    pub points: Vec<[f64; 3]>,
    /// Lattice spacing in x and y (m, grid generator; at least 0.01).
    #[arg(long, default_value_t = 0.1, value_parser = spacing)]
    pub spacing: f64,
    /// Comma-separated dish heights in `bed` (m, grid generator).
    #[arg(long, value_delimiter = ',', default_value = "0.15,0.3", value_parser = finite)]
    pub heights: Vec<f64>,
    /// Print JSON (metres, radians) instead of tables.
    #[arg(long)]
    pub json: bool,
}

fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("`{s}` is not a finite number"))
    }
}

/// A bound on `--epochs` so that no count a flag sets is unbounded (early stopping ends far
/// sooner in practice).
const MAX_EPOCHS: u64 = 100_000;

fn spacing(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v >= 0.01 {
        Ok(v)
    } else {
        Err(format!("`{s}` must be at least 0.01 m"))
    }
}

fn positive(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("`{s}` must be greater than 0"))
    }
}

fn episode_seconds(s: &str) -> Result<f64, String> {
    let v = positive(s)?;
    if v <= 86_400.0 {
        Ok(v)
    } else {
        Err(format!("`{s}` is more than a day of simulated time"))
    }
}

fn fraction(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("`{s}` must be between 0 and 1"))
    }
}

fn point(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    let [x, y, z] = parts.as_slice() else {
        return Err(format!(
            "`{s}` is not X,Y,Z (three comma-separated numbers)"
        ));
    };
    Ok([finite(x)?, finite(y)?, finite(z)?])
}

#[cfg(test)]
mod tests {
    use super::Cli;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_is_well_formed() {
        // Clap checks names, conflicts and defaults of every subcommand only when asked.
        Cli::command().debug_assert();
    }
}
