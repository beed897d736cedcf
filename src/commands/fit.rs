//! `scensory sim fit`: the twin's marginal knobs fitted to a lab's dataset version. A fixed
//! point: the calibration campaign runs on the version's rig, its marginals are measured as the
//! version's are, each knob moves by what its own marginal says, and the campaign runs again.
//! Each knob has one marginal it sets almost alone (the HCHO cell is linear in concentration
//! and blind to the MOx gain; the MOx p99 is the gain times a response the emission sets), so
//! the steps converge in a few iterations without a joint optimiser.

use super::calibrate::{self, Lab, Ran, Spec, shown, side_by_side};
use crate::Outcome;
use crate::cli::FitArgs;
use crate::output::json;
use anyhow::{Context, Result, anyhow};
use scensory_sim::SimConfig;
use scensory_train::calibration::{self, Marginals};
use serde::Serialize;

/// The most one step scales a knob by, either way: a noisy marginal on a small campaign cannot
/// throw a knob far in one step.
const MAX_FACTOR: f64 = 2.0;

/// How close the twin must come to the lab on a fitted marginal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", content = "value", rename_all = "snake_case")]
pub(crate) enum Tolerance {
    /// A fraction of the lab's value.
    Relative(f64),
    /// In the marginal's own unit.
    Absolute(f64),
}

impl Tolerance {
    fn holds(self, lab: f64, twin: f64) -> bool {
        match self {
            Self::Relative(f) => (twin - lab).abs() <= f * lab.abs(),
            Self::Absolute(a) => (twin - lab).abs() <= a,
        }
    }
}

/// The marginals a fit matches ([`Marginals::entries`] keys) and their tolerances; the
/// autocorrelation and decay times are shown, not fitted (the sensors' time constants, which
/// no knob here moves, set most of them).
pub(crate) const FITTED: [(&str, Tolerance); 8] = [
    ("mox_p99", Tolerance::Relative(0.05)),
    ("hcho_max", Tolerance::Relative(0.05)),
    ("mox_noise", Tolerance::Relative(0.10)),
    ("rh_min", Tolerance::Absolute(0.5)),
    ("rh_max", Tolerance::Absolute(0.5)),
    ("t_min", Tolerance::Absolute(0.3)),
    ("t_max", Tolerance::Absolute(0.3)),
    ("rise_s", Tolerance::Relative(0.15)),
];

fn get(m: &Marginals, key: &str) -> Option<f64> {
    m.entries()
        .into_iter()
        .find(|(k, _)| *k == key)
        .and_then(|(_, v)| v)
}

/// The knobs a fit moves, as a campaign's `[sim]` spells them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct Knobs {
    pub scale_ug_min: f64,
    pub mox_output_gain: f64,
    pub mox_white_mv: f64,
    pub room_c: [f64; 2],
    pub rh_pct: [f64; 2],
    pub d_eff_m2_s: [f64; 2],
}

impl Knobs {
    pub(crate) fn of(c: &SimConfig) -> Self {
        Self {
            scale_ug_min: c.emission.scale_ug_min,
            mox_output_gain: c.sensors.mox_output_gain,
            mox_white_mv: c.mox_white_v() * 1e3,
            room_c: c.env.room_c,
            rh_pct: c.env.rh_pct,
            d_eff_m2_s: c.transport.d_eff_m2_s,
        }
    }

    fn rows(&self) -> [(&'static str, String); 6] {
        let pair = |p: [f64; 2]| format!("{}-{}", shown(Some(p[0])), shown(Some(p[1])));
        let d = self.d_eff_m2_s;
        [
            ("emission.scale_ug_min", shown(Some(self.scale_ug_min))),
            ("sensors.mox_output_gain", shown(Some(self.mox_output_gain))),
            ("sensors.mox_white_mv", shown(Some(self.mox_white_mv))),
            ("env.room_c", pair(self.room_c)),
            ("env.rh_pct", pair(self.rh_pct)),
            ("transport.d_eff_m2_s", format!("{:.4}-{:.4}", d[0], d[1])),
        ]
    }
}

/// `lab / twin`, within [`MAX_FACTOR`] either way; 1 where either is missing or not positive.
fn ratio(lab: Option<f64>, twin: Option<f64>) -> f64 {
    match (lab, twin) {
        (Some(l), Some(t)) if l > 0.0 && t > 0.0 => (l / t).clamp(1.0 / MAX_FACTOR, MAX_FACTOR),
        _ => 1.0,
    }
}

/// A range moved end by end by how far the twin's measured ends are from the lab's, kept
/// inside `bounds` and in order (crossed ends meet at their midpoint).
fn shifted(
    range: [f64; 2],
    lab: [Option<f64>; 2],
    twin: [Option<f64>; 2],
    bounds: [f64; 2],
) -> [f64; 2] {
    let moved: [f64; 2] = std::array::from_fn(|i| match (lab[i], twin[i]) {
        (Some(l), Some(t)) => (range[i] + l - t).clamp(bounds[0], bounds[1]),
        _ => range[i],
    });
    if moved[0] <= moved[1] {
        moved
    } else {
        let mid = 0.5 * (moved[0] + moved[1]);
        [mid, mid]
    }
}

/// One fixed-point step: `sim`'s knobs moved by how far the twin it gave (`twin`) is from the
/// lab's marginals (`lab`).
pub(crate) fn step(sim: &SimConfig, twin: &Marginals, lab: &Marginals) -> SimConfig {
    let at = |m: &Marginals, k| get(m, k);
    let mut next = sim.clone();
    // The HCHO cell reads concentration linearly, whatever the MOx gain.
    next.emission.scale_ug_min = (sim.emission.scale_ug_min
        * ratio(at(lab, "hcho_max"), at(twin, "hcho_max")))
    .clamp(1e-6, 1e6);
    // A baseline-corrected MOx reading is the output gain times the divider's response.
    next.sensors.mox_output_gain = (sim.sensors.mox_output_gain
        * ratio(at(lab, "mox_p99"), at(twin, "mox_p99")))
    .clamp(1e-3, 1e3);
    // The clean-air noise is the white noise in quadrature with what else the divider adds
    // (flicker, ripple, the ADC step), all times the gain: keep the rest, move the white part.
    if let (Some(l), Some(t)) = (lab.mox_noise, twin.mox_noise) {
        let white = sim.mox_white_v() * 1e3;
        let lab_mv = 1e3 * l / next.sensors.mox_output_gain;
        let twin_mv = 1e3 * t / sim.sensors.mox_output_gain;
        let squared = white * white + lab_mv * lab_mv - twin_mv * twin_mv;
        next.sensors.mox_white_mv = Some(squared.max(0.0).sqrt().min(100.0));
    }
    // The boards read the box air a board's self-heating above it: the ranges move end by end.
    next.env.room_c = shifted(
        sim.env.room_c,
        [at(lab, "t_min"), at(lab, "t_max")],
        [at(twin, "t_min"), at(twin, "t_max")],
        [-10.0, 50.0],
    );
    next.env.rh_pct = shifted(
        sim.env.rh_pct,
        [at(lab, "rh_min"), at(lab, "rh_max")],
        [at(twin, "rh_min"), at(twin, "rh_max")],
        [0.5, 95.0],
    );
    // A plume spreads to a board in about r^2 / D: a slower rise wants a larger diffusivity.
    let d = ratio(at(twin, "rise_s"), at(lab, "rise_s"));
    next.transport.d_eff_m2_s = sim.transport.d_eff_m2_s.map(|v| (v * d).clamp(1e-5, 0.1));
    next
}

/// Whether every fitted marginal of `twin` is within its tolerance of `lab`'s (one missing on
/// either side is not judged).
fn matched(twin: &Marginals, lab: &Marginals) -> bool {
    FITTED
        .iter()
        .all(|(key, tol)| match (get(lab, key), get(twin, key)) {
            (Some(l), Some(t)) => tol.holds(l, t),
            _ => true,
        })
}

/// The `[sim]` table of `config`, to paste into a campaign.
fn sim_table(config: &SimConfig) -> Result<String> {
    let mut doc = toml::Table::new();
    doc.insert("sim".into(), toml::Value::try_from(config)?);
    Ok(toml::to_string(&doc)?)
}

pub fn run(args: FitArgs) -> Result<Outcome> {
    let lab = Lab::open(&args.against)?;
    // The scratch folder lives as long as this function unless --out keeps it.
    let (out, _scratch) = calibrate::out_folder(args.out.as_deref())?;
    // Step i measures the knobs the previous step chose (step 0: the campaign's own).
    let mut chosen: Option<SimConfig> = None;
    let mut measured: Vec<(SimConfig, Marginals)> = Vec::new();
    for i in 0..=args.iterations {
        let spec = Spec {
            campaign: args.campaign.as_deref(),
            trials: args.trials,
            seed: args.seed,
            rig: Some(&lab.rig_toml),
            sim: chosen.as_ref(),
        };
        let dir = out.join(format!("step-{i}"));
        let twin = match calibrate::collect_and_build(&spec, &dir, args.out.is_some())? {
            Ran::Built(twin) => twin,
            Ran::Stopped(outcome) => return Ok(outcome),
        };
        let m = calibration::set::read_marginals(&twin.version, &twin.manifest)?
            .ok_or_else(|| anyhow!("step {i}: the twin's campaign presented nothing"))?;
        tell!(
            "step {i}: MOx p99 {} (lab {}), HCHO max {} (lab {}), noise {} (lab {})",
            shown(get(&m, "mox_p99")),
            shown(get(&lab.marginals, "mox_p99")),
            shown(get(&m, "hcho_max")),
            shown(get(&lab.marginals, "hcho_max")),
            shown(m.mox_noise),
            shown(lab.marginals.mox_noise)
        );
        if i < args.iterations {
            chosen = Some(step(&twin.campaign.sim, &m, &lab.marginals));
        }
        measured.push((twin.campaign.sim.clone(), m));
        if super::collect::stop_requested() {
            return Ok(Outcome::Incomplete);
        }
    }
    let (Some((first, before)), Some((last, after))) = (measured.first(), measured.last()) else {
        return Err(anyhow!("no step was measured"));
    };
    let table = sim_table(last)?;
    let file = out.join("sim.toml");
    std::fs::write(&file, &table).with_context(|| format!("writing {}", file.display()))?;
    let passed = matched(after, &lab.marginals);
    if args.json {
        json(&serde_json::json!({
            "passed": passed,
            "lab": { "dataset": lab.id, "marginals": lab.marginals },
            "tolerances": FITTED.map(|(k, t)| serde_json::json!({ "key": k, "tolerance": t })),
            "before": { "marginals": before, "knobs": Knobs::of(first) },
            "after": { "marginals": after, "knobs": Knobs::of(last) },
            "sim_toml": table,
        }))?;
    } else {
        side_by_side(
            &lab.id,
            &lab.marginals,
            &[("before", Some(before)), ("after", Some(after))],
        )?;
        say!()?;
        say!("{:<26} {:>16} {:>16}", "knob", "before", "after")?;
        for ((name, b), (_, a)) in Knobs::of(first)
            .rows()
            .into_iter()
            .zip(Knobs::of(last).rows())
        {
            say!("{name:<26} {b:>16} {a:>16}")?;
        }
        say!()?;
        let verdict = if passed {
            "every fitted marginal is within its tolerance"
        } else {
            "some fitted marginals are still outside their tolerance (more --trials or --iterations?)"
        };
        say!(
            "{verdict}; paste into a campaign (also in {}):",
            file.display()
        )?;
        say!()?;
        say!("{}", table.trim_end())?;
    }
    Ok(if passed {
        Outcome::Done
    } else {
        Outcome::Failed
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn marginals(
        p99: f64,
        hcho: f64,
        noise: f64,
        t: [f64; 2],
        rh: [f64; 2],
        rise: f64,
    ) -> Marginals {
        Marginals {
            mox_p99: p99,
            hcho_max: hcho,
            mox_noise: Some(noise),
            rh_pct: rh,
            t_c: t,
            autocorr_s: Some(20.0),
            rise_s: Some(rise),
            decay_s: Some(100.0),
            series: 10,
        }
    }

    #[test]
    fn a_step_moves_each_knob_by_its_own_marginal() {
        // Pinned here, so that the twin's defaults can move without this test.
        let mut sim = SimConfig::default();
        sim.emission.scale_ug_min = 12.0;
        sim.sensors.mox_output_gain = 3.0;
        sim.transport.d_eff_m2_s = [0.002, 0.010];
        let twin = marginals(4.0, 20.0, 0.010, [28.0, 32.0], [12.0, 18.0], 40.0);
        let lab = marginals(6.0, 30.0, 0.010, [27.0, 34.0], [11.0, 19.0], 20.0);
        let next = step(&sim, &twin, &lab);
        // 12 ug/min x 30 / 20; gain 3 x 6 / 4.
        assert!((next.emission.scale_ug_min - 18.0).abs() < 1e-9);
        assert!((next.sensors.mox_output_gain - 4.5).abs() < 1e-9);
        // Room 26-28 shifted by -1 and +2; RH 12.5-17 by -1 and +1.
        assert_eq!(next.env.room_c, [25.0, 30.0]);
        assert_eq!(next.env.rh_pct, [11.5, 18.0]);
        // Rising twice as slowly as the lab: twice the diffusivity.
        assert!((next.transport.d_eff_m2_s[0] - 0.004).abs() < 1e-12);
        // Same reported noise at 1.5x the gain: the divider's noise must fall to 2/3, the
        // rest staying: white^2 = w0^2 + (2/3 n)^2 - n^2, n = 10 mV / 3 in divider volts.
        let w0 = sim.mox_white_v() * 1e3;
        let n = 10.0 / 3.0;
        let want = (w0 * w0 + (n / 1.5) * (n / 1.5) - n * n).max(0.0).sqrt();
        assert!((next.sensors.mox_white_mv.unwrap_or(-1.0) - want).abs() < 1e-9);
        assert!(next.validate().is_ok());
    }

    #[test]
    fn a_step_is_bounded_and_a_match_is_a_fixed_point() {
        let sim = SimConfig::default();
        let twin = marginals(4.0, 20.0, 0.010, [28.0, 32.0], [12.0, 18.0], 40.0);
        // Nothing to move: the knobs stay (the white noise pinned at its current value).
        let same = step(&sim, &twin, &twin);
        assert_eq!(Knobs::of(&same), Knobs::of(&sim));
        assert!(matched(&twin, &twin));
        // A lab a hundred times hotter in HCHO moves the emission by MAX_FACTOR only.
        let far = marginals(4.0, 2000.0, 0.010, [28.0, 32.0], [12.0, 18.0], 40.0);
        let next = step(&sim, &twin, &far);
        let start = sim.emission.scale_ug_min;
        assert!((next.emission.scale_ug_min - start * MAX_FACTOR).abs() < 1e-9);
        assert!(!matched(&twin, &far));
        // Crossed climate ends meet in the middle: 26 + 40 - 28 = 38 and 28 + 20 - 30 = 18.
        assert_eq!(
            shifted(
                [26.0, 28.0],
                [Some(40.0), Some(20.0)],
                [Some(28.0), Some(30.0)],
                [-10.0, 50.0]
            ),
            [28.0, 28.0]
        );
    }

    #[test]
    fn tolerances_are_relative_or_absolute() {
        assert!(Tolerance::Relative(0.05).holds(6.0, 6.29));
        assert!(!Tolerance::Relative(0.05).holds(6.0, 6.31));
        assert!(Tolerance::Absolute(0.3).holds(27.7, 27.45));
        assert!(!Tolerance::Absolute(0.3).holds(27.7, 27.3));
    }
}
