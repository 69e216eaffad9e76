//! `perception_sidecar plan`: a demonstration into a plan directory, or a plan directory
//! checked after a hand edit.

use std::path::{Path, PathBuf};

use osil_shared::config::{load_toml, ControllerConfig};
use osil_shared::plan::{Plan, PlanDraft};
use perception_sidecar::plan_dir;
use perception_sidecar::planner::gemini::client::{ApiKey, ClientConfig, GeminiClient};
use perception_sidecar::planner::gemini::plan_gemini;
use perception_sidecar::planner::offline::plan_offline;

/// The planners `plan --planner` offers.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum PlannerKind {
    /// From the motion, the gripper and the images alone: no network, no model.
    Offline,
    /// The paper's: Gemini 2.5 Pro and Flash (key in GEMINI_API_KEY).
    Gemini,
    /// The simulated teacher's ground truth (`ground_truth.json` beside the demo).
    #[cfg(feature = "sim")]
    GroundTruth,
}

/// `plan`'s arguments.
#[derive(clap::Args)]
pub struct PlanArgs {
    /// The demo directory.
    #[arg(required_unless_present = "check")]
    demo: Option<PathBuf>,
    /// The plan directory to write.
    #[arg(long, required_unless_present = "check")]
    out: Option<PathBuf>,
    /// Which planner.
    #[arg(long, value_enum, default_value_t = PlannerKind::Offline)]
    planner: PlannerKind,
    /// The Gemini API's base URL (a proxy, or a test server).
    #[arg(long, default_value = perception_sidecar::planner::gemini::client::DEFAULT_ENDPOINT)]
    gemini_endpoint: String,
    /// Limit on one Gemini request (s).
    #[arg(long, default_value_t = 180.0)]
    gemini_timeout_s: f64,
    /// Check this plan directory instead.
    #[arg(long, value_name = "PLAN_DIR", conflicts_with_all = ["demo", "out"])]
    check: Option<PathBuf>,
    /// The rig's controller config: every replay must stay inside its [workspace] (from the
    /// demo's keyframe poses) and within its hand's opening, or the plan is refused naming
    /// the subtask and waypoint.
    #[arg(long, value_name = "CONTROLLER_TOML")]
    config: Option<PathBuf>,
}

/// The controller config `--config` names, if any.
fn rig(args: &PlanArgs) -> anyhow::Result<Option<ControllerConfig>> {
    args.config
        .as_deref()
        .map(|path| Ok(load_toml::<ControllerConfig>(path)?))
        .transpose()
}

/// Plans, or checks; false when a checked plan has problems.
pub fn run(args: &PlanArgs) -> anyhow::Result<bool> {
    match (&args.check, &args.demo, &args.out) {
        (Some(dir), _, _) => check(dir, rig(args)?.as_ref()),
        (None, Some(demo), Some(out)) => make_plan(demo, out, args).map(|()| true),
        _ => unreachable!("clap requires DEMO_DIR and --out without --check"),
    }
}

fn make_plan(demo: &Path, out: &Path, args: &PlanArgs) -> anyhow::Result<()> {
    let progress = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}")
            .expect("a valid progress template"),
    );
    let draft: anyhow::Result<PlanDraft> = match args.planner {
        PlannerKind::Offline => plan_offline(demo, &progress).map_err(Into::into),
        PlannerKind::Gemini => gemini_client(args)
            .and_then(|client| plan_gemini(demo, out, &client, &progress).map_err(Into::into)),
        #[cfg(feature = "sim")]
        PlannerKind::GroundTruth => {
            osil_sim::ground_truth::plan_from_ground_truth(demo).map_err(Into::into)
        }
    };
    progress.finish_and_clear();
    let draft = draft?;
    if let Some(rig) = rig(args)? {
        draft.plan.check_rig(&rig).map_err(|e| {
            anyhow::anyhow!("{}: plan refused: {e}", out.join("plan.json").display())
        })?;
    }
    plan_dir::write(out, &draft)?;
    print_plan(&draft.plan, demo, out);
    Ok(())
}

fn gemini_client(args: &PlanArgs) -> anyhow::Result<GeminiClient> {
    anyhow::ensure!(
        args.gemini_timeout_s.is_finite() && args.gemini_timeout_s > 0.0,
        "--gemini-timeout-s must be positive"
    );
    Ok(GeminiClient::new(
        ApiKey::from_env()?,
        ClientConfig {
            endpoint: args.gemini_endpoint.clone(),
            timeout: std::time::Duration::from_secs_f64(args.gemini_timeout_s),
            ..ClientConfig::default()
        },
    ))
}

fn print_plan(plan: &Plan, demo: &Path, out: &Path) {
    println!(
        "{}: {} subtasks from {}",
        out.display(),
        plan.subtasks.len(),
        demo.display()
    );
    for s in &plan.subtasks {
        println!(
            "  {:<24} keyframe {:>4}  align {:?}  execute {:?}  replay {} samples",
            s.name,
            s.keyframe,
            s.align_frames,
            s.execute_frames,
            s.replay.len()
        );
    }
}

fn check(dir: &Path, rig: Option<&ControllerConfig>) -> anyhow::Result<bool> {
    let mut problems = plan_dir::check(dir);
    if let (Some(rig), Ok(plan)) = (rig, Plan::load(&dir.join("plan.json"))) {
        if let Err(e) = plan.check_rig(rig) {
            problems.push(format!("plan.json: {e}"));
        }
    }
    if problems.is_empty() {
        let plan = Plan::load(&dir.join("plan.json"))?;
        println!("{}: ok, {} subtasks", dir.display(), plan.subtasks.len());
        return Ok(true);
    }
    for p in &problems {
        eprintln!("{p}");
    }
    eprintln!("{}: {} problems", dir.display(), problems.len());
    Ok(false)
}
