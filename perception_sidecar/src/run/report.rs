//! The trials' figures and summary statistics: a success table (trial × subtask), a
//! histogram of alignment iterations, and one trial's TCP path seen from above.

use std::path::Path;

use osil_shared::figure::register_font;
use osil_shared::ipc::ControllerMode;
use plotters::prelude::*;
use serde::Serialize;

use super::trials::Report;

/// Order statistics of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    /// Sample size.
    pub count: usize,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl Percentiles {
    /// The percentiles of `values` (nearest rank; zeros when empty).
    pub fn of(values: &[f64]) -> Self {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            if v.is_empty() {
                0.0
            } else {
                v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
            }
        };
        Self {
            count: v.len(),
            p50: at(0.5),
            p90: at(0.9),
            p99: at(0.99),
            max: v.last().copied().unwrap_or(0.0),
        }
    }
}

/// One point of a traced TCP path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceSample {
    /// Rig time (s).
    pub t_s: f64,
    /// TCP position in the base frame (m).
    pub position: [f64; 3],
    /// The controller's mode code.
    pub mode: u32,
}

/// Writes `success.png`, `iterations.png` and, if `trace` is not empty, `trajectory.png`.
pub fn write_figures(out: &Path, report: &Report, trace: &[TraceSample]) -> anyhow::Result<()> {
    register_font();
    let fail = |what: &str, e: String| anyhow::anyhow!("drawing {}: {e}", out.join(what).display());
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
            super::Update::Incremental => "incremental",
            super::Update::FullStep => "full step",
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
