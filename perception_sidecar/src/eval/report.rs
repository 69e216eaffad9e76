//! The trials' report: `report.json`'s data (per trial, per subtask, the latency profile),
//! its summary statistics, and its figures — a success table (trial × subtask), a histogram
//! of alignment iterations, and one trial's TCP path seen from above.

use std::path::Path;

use osil_shared::figure::register_font;
use osil_shared::file_error::FileError;
use osil_shared::ipc::ControllerMode;
use osil_shared::se3::isometry_to_rows;
use osil_sim::teacher::Mount;
use plotters::prelude::*;
use std::path::PathBuf;

use serde::Serialize;

use super::judged::TraceSample;
use super::options::{
    ArmChoice, ClockChoice, PlannerChoice, RigChoice, TrialsOptions, WorldChoice,
};
use super::sim_rig::LatencyModel;
use crate::localize::config::LocalizerKind;
use crate::run::latency::{photon_to_motion, Percentiles, StageLatency};
use crate::run::{Iteration, SubtaskOutcome, Update};

/// One subtask of one trial, as `report.json` has it.
#[derive(Debug, Clone, Serialize)]
pub struct SubtaskReport {
    /// The plan's name.
    pub name: String,
    /// ΔT estimates made.
    pub iterations: usize,
    /// Distance of the aligned TCP from where the ground truth puts it (m).
    pub final_error_m: Option<f64>,
    /// Its rotation error (degrees).
    pub final_error_deg: Option<f64>,
    /// Whether the ALIGN loop converged.
    pub converged: bool,
    /// `‖ΔT_cam − I‖_F` per iteration.
    pub frobenius: Vec<f64>,
    /// The registration's inlier share per iteration.
    pub fitness: Vec<f64>,
    /// Corrections the controller refused, by reason.
    pub refused: Vec<&'static str>,
    /// Per estimate, whether the target was cut off by the image border (a centring step).
    pub cut_off: Vec<bool>,
    /// Each ΔT estimate's error against the simulation's truth: [mm, degrees].
    pub estimate_errors: Vec<[f64; 2]>,
    /// Rig time aligning (s).
    pub align_s: f64,
    /// Rig time executing (s).
    pub execute_s: f64,
    /// Why it failed.
    pub failure: Option<String>,
}

/// One trial.
#[derive(Debug, Clone, Serialize)]
pub struct TrialReport {
    /// Its number (0-based) on its demonstration.
    pub index: usize,
    /// The seed of the demonstration it ran the plan of.
    pub demo_seed: u64,
    /// Why it failed, by name: `<subtask>: <failure kind>`, or `task-check` when every
    /// subtask finished but the task's check did not pass.
    pub failure: Option<String>,
    /// The task's own check.
    pub success: bool,
    /// What the check measured.
    pub verdict: String,
    /// Subtasks attempted.
    pub subtasks: Vec<SubtaskReport>,
    /// Rig time of the trial (s).
    pub time_s: f64,
    /// Wall time of the trial (s).
    pub wall_s: f64,
    /// Its MCAP log, when it keeps one.
    pub log: Option<PathBuf>,
    /// The physical parameters drawn for it (the MuJoCo world): per object its mass, size
    /// factor and friction, the button's spring, the seed.
    pub physics: Option<serde_json::Value>,
}

/// How the trials on one demonstration went.
#[derive(Debug, Clone, Serialize)]
pub struct DemoReport {
    /// The seed the teacher demonstrated with.
    pub seed: u64,
    /// Trials run on its plan (0 when planning refused it).
    pub trials: usize,
    /// Successful trials / trials (0 when refused).
    pub success_rate: f64,
    /// ΔT estimates per subtask attempted.
    pub mean_iterations: f64,
    /// Failed trials by failure name.
    pub failures: std::collections::BTreeMap<String, usize>,
    /// Why the demonstration could not be planned, if it could not.
    pub refused: Option<String>,
}

/// Failed trials counted by why they failed.
fn failure_counts(trials: &[TrialReport]) -> std::collections::BTreeMap<String, usize> {
    let mut failures = std::collections::BTreeMap::new();
    for why in trials.iter().filter_map(|t| t.failure.clone()) {
        *failures.entry(why).or_insert(0) += 1;
    }
    failures
}

/// How far the demonstrations' success rates spread.
#[derive(Debug, Clone, Serialize)]
pub struct DemoSpread {
    /// The lowest success rate of a demonstration.
    pub min_success_rate: f64,
    /// The highest.
    pub max_success_rate: f64,
    /// The seed of the worst demonstration (the first of equals).
    pub worst_seed: u64,
}

/// A demonstration the planner refused, with why; its trials count as failed.
#[derive(Debug, Clone)]
pub struct RefusedDemo {
    /// Its seed.
    pub seed: u64,
    /// The planner's (or the plan check's) error.
    pub why: String,
}

/// Per-demonstration results of `trials` (planning refusals included) and their spread.
pub fn demo_reports(
    trials: &[TrialReport],
    refused: &[RefusedDemo],
    seeds: impl Iterator<Item = u64>,
) -> (Vec<DemoReport>, DemoSpread) {
    let demos: Vec<DemoReport> = seeds
        .map(|seed| {
            if let Some(r) = refused.iter().find(|r| r.seed == seed) {
                return DemoReport {
                    seed,
                    trials: 0,
                    success_rate: 0.0,
                    mean_iterations: 0.0,
                    failures: Default::default(),
                    refused: Some(r.why.clone()),
                };
            }
            let own: Vec<TrialReport> = trials
                .iter()
                .filter(|t| t.demo_seed == seed)
                .cloned()
                .collect();
            let failures = failure_counts(&own);
            let counts: Vec<usize> = own
                .iter()
                .flat_map(|t| t.subtasks.iter().map(|s| s.iterations))
                .collect();
            DemoReport {
                seed,
                trials: own.len(),
                success_rate: own.iter().filter(|t| t.success).count() as f64
                    / own.len().max(1) as f64,
                mean_iterations: counts.iter().sum::<usize>() as f64 / counts.len().max(1) as f64,
                failures,
                refused: None,
            }
        })
        .collect();
    let worst = demos
        .iter()
        .min_by(|a, b| a.success_rate.total_cmp(&b.success_rate));
    let spread = DemoSpread {
        min_success_rate: worst.map_or(0.0, |d| d.success_rate),
        max_success_rate: demos.iter().map(|d| d.success_rate).fold(0.0, f64::max),
        worst_seed: worst.map_or(0, |d| d.seed),
    };
    (demos, spread)
}

/// The loop's latencies.
#[derive(Debug, Clone, Serialize)]
pub struct LatencyProfile {
    /// Which clock; on the virtual clock photon → motion is the modelled latency.
    pub clock: ClockChoice,
    /// The modelled latencies (virtual clock).
    pub modelled: Option<LatencyModel>,
    /// Wall time per perception stage (ms).
    pub stages_ms: StageLatency,
    /// Exposure → first cycle commanding toward the correction (ms).
    pub photon_to_motion_ms: Option<Percentiles>,
    /// Correction sent → first cycle commanding toward it, as the controller measured it
    /// (its `latency.json`, µs; wall clock only).
    pub correction_to_command_us: Option<serde_json::Value>,
    /// How far a live frame's exposure, its camera's system-clock stamp mapped onto the
    /// controller's clock, lay from its true exposure (|µs|; the live rig only).
    pub camera_clock_error_us: Option<Percentiles>,
}

/// Where the camera truly was on the hand and how far the calibration the runs mapped
/// `ΔT_cam` through lay from it.
#[derive(Debug, Clone, Serialize)]
pub struct HandEyeReport {
    /// The true `T_ee_cam`, row-major.
    pub truth: [[f64; 4]; 4],
    /// The calibration used, row-major.
    pub calibration: [[f64; 4]; 4],
    /// The calibration's distance from the truth (mm).
    pub calibration_error_mm: f64,
    /// … (degrees).
    pub calibration_error_deg: f64,
}

impl HandEyeReport {
    /// The report of `mount`.
    pub fn of(mount: &Mount) -> Self {
        let off = mount.truth.inverse() * mount.calibration;
        Self {
            truth: isometry_to_rows(&mount.truth),
            calibration: isometry_to_rows(&mount.calibration),
            calibration_error_mm: off.translation.vector.norm() * 1e3,
            calibration_error_deg: off.rotation.angle().to_degrees(),
        }
    }
}

/// What the trials of every demonstration gave.
#[derive(Debug, Default)]
pub struct Collected {
    /// Every trial.
    pub trials: Vec<TrialReport>,
    /// The demonstrations the planner refused.
    pub refused: Vec<RefusedDemo>,
    /// Every alignment iteration.
    pub iterations: Vec<Iteration>,
    /// How far every live frame's mapped exposure lay from its true one (|µs|; the live rig
    /// only).
    pub camera_clock_error_us: Vec<f64>,
    /// The TCP path of the first trial.
    pub trace: Vec<TraceSample>,
}

/// `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The task.
    pub task: String,
    /// Successful trials / trials.
    pub success_rate: f64,
    /// ΔT estimates per subtask, over all subtasks attempted.
    pub mean_iterations: f64,
    /// Mean final alignment error (m) over scored subtasks.
    pub mean_final_error_m: f64,
    /// Mean final alignment error (degrees).
    pub mean_final_error_deg: f64,
    /// Largest final alignment error (m).
    pub max_final_error_m: f64,
    /// Largest final alignment error (degrees).
    pub max_final_error_deg: f64,
    /// The world: `"sim"` (osil-sim) or `"mujoco"`.
    pub world: WorldChoice,
    /// Failed trials by why they failed, over every demonstration.
    pub failures: std::collections::BTreeMap<String, usize>,
    /// The arm.
    pub arm: ArmChoice,
    /// The rig the sequencer ran on: `"sim"` or `"live"`.
    pub rig: RigChoice,
    /// The camera's true mount and the calibration the runs used.
    pub hand_eye: HandEyeReport,
    /// The planner.
    pub planner: PlannerChoice,
    /// Which localiser found the targets in live frames.
    pub localizer: LocalizerKind,
    /// The correction update.
    pub update: Update,
    /// The controller's tracking gain.
    pub gain: f64,
    /// The seed.
    pub seed: u64,
    /// Wall time of all trials (s).
    pub wall_s: f64,
    /// Latencies.
    pub latency: LatencyProfile,
    /// Every trial.
    pub trials: Vec<TrialReport>,
    /// Each demonstration's results.
    pub demos: Vec<DemoReport>,
    /// How far they spread.
    pub demo_spread: DemoSpread,
}

/// Subtask `o` as the report has it, with its final alignment's error `score` and its
/// estimates' errors `estimates` against the truth ((m, degrees) each).
pub fn subtask_report(
    o: &SubtaskOutcome,
    score: Option<(f64, f64)>,
    estimates: &[(f64, f64)],
) -> SubtaskReport {
    SubtaskReport {
        name: o.name.clone(),
        iterations: o.iterations.len(),
        final_error_m: score.map(|s| s.0),
        final_error_deg: score.map(|s| s.1),
        converged: o.converged,
        frobenius: o.iterations.iter().map(|i| i.frobenius).collect(),
        fitness: o.iterations.iter().map(|i| i.fitness).collect(),
        refused: o.iterations.iter().filter_map(|i| i.refused).collect(),
        cut_off: o.iterations.iter().map(|i| i.cut_off).collect(),
        estimate_errors: estimates.iter().map(|&(m, deg)| [m * 1e3, deg]).collect(),
        align_s: o.align_s,
        execute_s: o.execute_s,
        failure: o.failure.as_ref().map(|f| f.to_string()),
    }
}

/// The controller's own correction → command latency from its `latency.json`.
pub fn read_correction_to_command(path: &Path) -> Option<serde_json::Value> {
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    report.get("ipc")?.get("correction_to_command_us").cloned()
}

/// The whole report from the trials run with `options` and the controller's `gain`.
///
/// Long because it is one table: every field of `report.json` filled from the trials, the
/// iterations and the options, in the order the file shows them.
pub fn assemble(
    options: &TrialsOptions,
    gain: f64,
    collected: &Collected,
    correction_to_command_us: Option<serde_json::Value>,
    wall_s: f64,
) -> Report {
    let (trials, refused, iterations) = (
        collected.trials.clone(),
        &collected.refused,
        &collected.iterations,
    );
    let subtasks: Vec<&SubtaskReport> = trials.iter().flat_map(|t| &t.subtasks).collect();
    let mean = |v: &[f64]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let counts: Vec<f64> = subtasks.iter().map(|s| s.iterations as f64).collect();
    let errors_m: Vec<f64> = subtasks.iter().filter_map(|s| s.final_error_m).collect();
    let errors_deg: Vec<f64> = subtasks.iter().filter_map(|s| s.final_error_deg).collect();
    let seeds = (0..options.demos as u64).map(|d| options.seed + d);
    let (demos, demo_spread) = demo_reports(&trials, refused, seeds);
    // A refused demonstration's trials count as failed: the user would have had nothing.
    let attempted = trials.len() + refused.len() * options.trials;
    Report {
        task: options.task.name().into(),
        success_rate: trials.iter().filter(|t| t.success).count() as f64 / attempted.max(1) as f64,
        mean_iterations: mean(&counts),
        mean_final_error_m: mean(&errors_m),
        mean_final_error_deg: mean(&errors_deg),
        max_final_error_m: errors_m.iter().copied().fold(0.0, f64::max),
        max_final_error_deg: errors_deg.iter().copied().fold(0.0, f64::max),
        world: options.world,
        failures: failure_counts(&trials),
        arm: options.arm,
        rig: options.rig,
        hand_eye: HandEyeReport::of(&options.mount),
        planner: options.planner,
        localizer: options.sequencer.align.localizer.kind,
        update: options.sequencer.update,
        gain: if options.sequencer.update == Update::FullStep {
            1.0
        } else {
            gain
        },
        seed: options.seed,
        wall_s,
        latency: LatencyProfile {
            clock: options.clock,
            modelled: (options.clock == ClockChoice::Virtual).then_some(options.latency),
            stages_ms: StageLatency::of(iterations),
            photon_to_motion_ms: photon_to_motion(iterations),
            correction_to_command_us,
            camera_clock_error_us: (!collected.camera_clock_error_us.is_empty())
                .then(|| Percentiles::of(&collected.camera_clock_error_us)),
        },
        trials,
        demos,
        demo_spread,
    }
}

/// Writes `success.png`, `iterations.png` and, if `trace` is not empty, `trajectory.png`.
pub fn write_figures(out: &Path, report: &Report, trace: &[TraceSample]) -> Result<(), FileError> {
    register_font();
    let fail = |what: &str, problem: String| {
        FileError::new(&out.join(what), format!("drawing: {problem}"))
    };
    success_table(&out.join("success.png"), report).map_err(|e| fail("success.png", e))?;
    iterations_histogram(&out.join("iterations.png"), report)
        .map_err(|e| fail("iterations.png", e))?;
    if !trace.is_empty() {
        trajectory(&out.join("trajectory.png"), report, trace)
            .map_err(|e| fail("trajectory.png", e))?;
    }
    Ok(())
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

// Long because it is one figure drawn cell by cell (axes, a coloured cell per trial and subtask, a
// caption per cell); split up, the plotters calls would only pass the drawing area around.
fn success_table(path: &Path, report: &Report) -> Result<(), String> {
    let columns = report
        .trials
        .iter()
        .map(|t| t.subtasks.len())
        .max()
        .unwrap_or(0)
        .max(1);
    let rows = report.trials.len().max(1);
    let (cell_w, cell_h, left, top) = (150i32, 26i32, 70i32, 60i32);
    let size = (
        (left + cell_w * (columns as i32 + 1) + 10) as u32,
        (top + cell_h * rows as i32 + 10) as u32,
    );
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let title = format!(
        "{}: {:.0} % success, {:.1} iterations per subtask ({})",
        report.task,
        report.success_rate * 100.0,
        report.mean_iterations,
        match report.update {
            Update::Incremental => "incremental",
            Update::FullStep => "full step",
        }
    );
    let text = |s: &str, x: i32, y: i32, size: i32| {
        root.draw(&Text::new(
            s.to_string(),
            (x, y),
            ("sans-serif", size).into_font(),
        ))
        .map_err(err)
    };
    text(&title, 10, 8, 18)?;
    text("trial", 10, top - 22, 14)?;
    if let Some(first) = report.trials.iter().max_by_key(|t| t.subtasks.len()) {
        for (c, s) in first.subtasks.iter().enumerate() {
            text(&s.name, left + cell_w * c as i32 + 4, top - 22, 13)?;
        }
    }
    text(
        "task check",
        left + cell_w * columns as i32 + 4,
        top - 22,
        13,
    )?;
    for (r, trial) in report.trials.iter().enumerate() {
        let y = top + cell_h * r as i32;
        text(&trial.index.to_string(), 10, y + 5, 14)?;
        let mut cells: Vec<(RGBColor, String)> = trial
            .subtasks
            .iter()
            .map(|s| {
                let colour = if s.failure.is_some() {
                    RGBColor(230, 120, 110)
                } else {
                    RGBColor(140, 200, 140)
                };
                let label = match s.final_error_m {
                    Some(e) => format!("{} it, {:.1} mm", s.iterations, e * 1e3),
                    None => format!("{} it", s.iterations),
                };
                (colour, label)
            })
            .collect();
        cells.resize(columns, (RGBColor(235, 235, 235), String::new()));
        cells.push(if trial.success {
            (RGBColor(90, 170, 90), "success".into())
        } else {
            (RGBColor(210, 80, 70), "failed".into())
        });
        for (c, (colour, label)) in cells.iter().enumerate() {
            let x = left + cell_w * c as i32;
            root.draw(&Rectangle::new(
                [(x, y), (x + cell_w - 2, y + cell_h - 2)],
                colour.filled(),
            ))
            .map_err(err)?;
            text(label, x + 4, y + 5, 13)?;
        }
    }
    root.present().map_err(err)
}

fn iterations_histogram(path: &Path, report: &Report) -> Result<(), String> {
    let counts: Vec<usize> = report
        .trials
        .iter()
        .flat_map(|t| t.subtasks.iter().map(|s| s.iterations))
        .collect();
    let max_it = counts.iter().copied().max().unwrap_or(1).max(1);
    let mut bins = vec![0u32; max_it + 1];
    for &c in &counts {
        bins[c] += 1;
    }
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "{}: ΔT estimates per subtask (mean {:.2})",
                report.task, report.mean_iterations
            ),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(
            (0u32..max_it as u32 + 1).into_segmented(),
            0u32..bins.iter().copied().max().unwrap_or(1) + 1,
        )
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("iterations")
        .y_desc("subtasks")
        .draw()
        .map_err(err)?;
    chart
        .draw_series(
            Histogram::vertical(&chart)
                .style(BLUE.mix(0.6).filled())
                .data(bins.iter().enumerate().map(|(i, &n)| (i as u32, n))),
        )
        .map_err(err)?;
    root.present().map_err(err)
}

fn trajectory(path: &Path, report: &Report, trace: &[TraceSample]) -> Result<(), String> {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for s in trace {
        for a in 0..2 {
            lo[a] = lo[a].min(s.position[a]);
            hi[a] = hi[a].max(s.position[a]);
        }
    }
    let pad = 0.02;
    let root = BitMapBackend::new(path, (900, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{}, trial 0: TCP path from above (base frame)", report.task),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(lo[1] - pad..hi[1] + pad, lo[0] - pad..hi[0] + pad)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("y (m)")
        .y_desc("x (m)")
        .draw()
        .map_err(err)?;
    let legend = [
        (ControllerMode::Aligning, RGBColor(40, 90, 200), "aligning"),
        (
            ControllerMode::Executing,
            RGBColor(220, 120, 30),
            "executing",
        ),
        (
            ControllerMode::Moving,
            RGBColor(120, 120, 120),
            "go-to (home, search)",
        ),
    ];
    for (mode, colour, name) in legend {
        let points: Vec<(f64, f64)> = trace
            .iter()
            .filter(|s| s.mode == mode.code())
            .map(|s| (s.position[1], s.position[0]))
            .collect();
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 2, colour.filled())))
            .map_err(err)?
            .label(name)
            .legend(move |(x, y)| Circle::new((x, y), 4, colour.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}
