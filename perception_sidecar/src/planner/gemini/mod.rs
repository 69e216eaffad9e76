//! The paper's planner (`--planner gemini`): Gemini 2.5 Pro decomposes the demonstration from
//! its frames at 1 fps and the gripper context at 1 Hz, then picks each subtask's keyframe from
//! its alignment phase at 5 fps; Gemini 2.5 Flash segments the target in the keyframe. Every
//! prompt and raw answer is kept in `answers/` for audit; an answer that is not what was asked
//! is sent back once with what is wrong.

pub mod answers;
pub mod client;
pub mod prompts;

use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use osil_shared::demo::Demo;
use osil_shared::file_error::FileError;
use osil_shared::frame::{Mask, RgbdFrame};
use osil_shared::plan::{
    replay, Keyframe, Plan, PlanDraft, PlanSubtask, CONVERGENCE_THRESHOLD, PLAN_VERSION,
};
use osil_shared::se3::isometry_to_rows;
use serde_json::{json, Value};

use super::PlanError;
use answers::{parse_decomposition, parse_keyframe, parse_segmentation, Call};
use client::{GeminiClient, Part, Turn};

/// The decomposition and keyframe model.
pub const REASONING_MODEL: &str = "gemini-2.5-pro";
/// The segmentation model (thinking off, as Google recommends for segmentation).
pub const SEGMENTATION_MODEL: &str = "gemini-2.5-flash";
/// Frames per second of the decomposition's video.
const DECOMPOSE_FPS: f64 = 1.0;
/// Frames per second of the keyframe selection's clip.
const KEYFRAME_FPS: f64 = 5.0;

/// The raw answers of a planning run, written to `answers/`.
struct Transcript {
    dir: PathBuf,
}

impl Transcript {
    fn new(out: &Path) -> Result<Self, FileError> {
        let dir = out.join("answers");
        std::fs::create_dir_all(&dir).map_err(|e| FileError::new(&dir, e))?;
        Ok(Self { dir })
    }

    fn keep(&self, name: &str, text: &str) -> Result<(), FileError> {
        let path = self.dir.join(name);
        std::fs::write(&path, text).map_err(|e| FileError::new(&path, e))
    }
}

/// Asks `model`, parses the answer with `parse`; an unusable answer is sent back once with
/// what is wrong. Every prompt text and answer goes to `transcript` as `<name>.*.txt`.
fn ask<T>(
    client: &GeminiClient,
    model: &str,
    mut turns: Vec<Turn>,
    config: &Value,
    transcript: &Transcript,
    name: &str,
    parse: impl Fn(&str) -> Result<T, String>,
) -> Result<T, PlanError> {
    let prompt: String = turns
        .iter()
        .flat_map(|t| &t.parts)
        .filter_map(|p| match p {
            Part::Text(t) => Some(t.as_str()),
            Part::Png(_) => None,
        })
        .collect::<Vec<_>>()
        .join("\n");
    transcript.keep(&format!("{name}.prompt.txt"), &prompt)?;
    let mut problem = String::new();
    for attempt in 0..2 {
        let answer = client.generate(model, &turns, config)?;
        transcript.keep(&format!("{name}.answer{attempt}.txt"), &answer)?;
        match parse(&answer) {
            Ok(value) => return Ok(value),
            Err(why) => {
                problem = why.clone();
                turns.push(Turn {
                    role: "model",
                    parts: vec![Part::Text(answer)],
                });
                turns.push(Turn::user(vec![Part::Text(format!(
                    "That answer could not be used: {why}. Please answer again, in the format asked."
                ))]));
            }
        }
    }
    Err(PlanError::NoUsableAnswer {
        model: model.into(),
        step: name.into(),
        problem,
    })
}

fn png_of(frame: &RgbdFrame) -> Vec<u8> {
    let mut bytes = Vec::new();
    frame
        .color
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .expect("an RGB image always encodes as PNG in memory");
    bytes
}

/// The sample nearest `t` seconds into the demo.
fn sample_at(demo: &Demo, t: f64) -> usize {
    let t0 = demo.samples[0].t_s;
    let i = demo.samples.partition_point(|s| s.t_s - t0 < t);
    match i {
        0 => 0,
        i if i >= demo.samples.len() => demo.samples.len() - 1,
        i => {
            let (a, b) = (demo.samples[i - 1].t_s - t0, demo.samples[i].t_s - t0);
            if t - a <= b - t {
                i - 1
            } else {
                i
            }
        }
    }
}

/// The frames of samples `first..=last` at `fps`, each after a text part with its time
/// (`MM:SS`, or `MM:SS.s` when `tenths`); returns the parts and the samples sent.
fn frames_as_parts(
    demo: &Demo,
    first: usize,
    last: usize,
    fps: f64,
    tenths: bool,
) -> Result<(Vec<Part>, Vec<usize>), PlanError> {
    let t0 = demo.samples[0].t_s;
    let (mut parts, mut sent) = (Vec::new(), Vec::new());
    let mut t = demo.samples[first].t_s - t0;
    while t <= demo.samples[last].t_s - t0 + 1e-9 {
        let i = sample_at(demo, t);
        if sent.last() != Some(&i) {
            let label = if tenths {
                format!(
                    "{}.{}",
                    prompts::mm_ss(t.trunc()),
                    ((t.fract()) * 10.0).round() as u32 % 10
                )
            } else {
                prompts::mm_ss(t)
            };
            parts.push(Part::Text(label));
            parts.push(Part::Png(png_of(&demo.frame(i)?)));
            sent.push(i);
        }
        t += 1.0 / fps;
    }
    Ok((parts, sent))
}

/// Plans `demo_dir` with Gemini through `client`, keeping every prompt and answer in
/// `out/answers/`.
///
/// Long because it is the paper's decomposition prompt (the video and gripper context, asked and
/// parsed) followed by the per-subtask loop and the draft, in the order the paper's appendix gives
/// them.
pub fn plan_gemini(
    demo_dir: &Path,
    out: &Path,
    client: &GeminiClient,
    progress: &ProgressBar,
) -> Result<PlanDraft, PlanError> {
    let demo = Demo::open(demo_dir)?;
    let transcript = Transcript::new(out)?;
    let t0 = demo.samples[0].t_s;
    let duration = demo.samples[demo.samples.len() - 1].t_s - t0;
    progress.set_message("decomposing");
    let (video, _) = frames_as_parts(&demo, 0, demo.samples.len() - 1, DECOMPOSE_FPS, false)?;
    let mut parts = vec![Part::Text(
        prompts::DECOMPOSE.replace("{gripper_states}", &prompts::gripper_states(&demo.samples)),
    )];
    parts.extend(video);
    let calls: Vec<Call> = ask(
        client,
        REASONING_MODEL,
        vec![Turn::user(parts)],
        &json!({}),
        &transcript,
        "decompose",
        |text| parse_decomposition(text, duration),
    )?;
    progress.set_length(1 + 2 * calls.len() as u64);
    progress.inc(1);
    let asking = Asking {
        client,
        transcript: &transcript,
        progress,
    };
    let (mut subtasks, mut evidence, mut keyframes) = (Vec::new(), Vec::new(), Vec::new());
    for (k, call) in calls.iter().enumerate() {
        let (subtask, keyframe, said) = plan_subtask(&demo, k, call, &asking)?;
        subtasks.push(subtask);
        keyframes.push(keyframe);
        evidence.push(said);
    }
    let plan = Plan {
        version: PLAN_VERSION,
        task: demo.task(),
        demo: demo.dir.display().to_string(),
        planner: "gemini".into(),
        subtasks,
    };
    let evidence = json!({
        "planner": "gemini",
        "models": { "reasoning": REASONING_MODEL, "segmentation": SEGMENTATION_MODEL },
        "demo": demo.dir.display().to_string(),
        "warnings": demo.truncated_tail.iter().collect::<Vec<_>>(),
        "answers": "answers/<step>.prompt.txt and answers/<step>.answer<attempt>.txt",
        "subtasks": evidence,
    });
    Ok(PlanDraft {
        plan,
        camera: demo.camera,
        hand_eye: demo.t_ee_cam,
        keyframes,
        evidence,
    })
}

/// Gemini Flash's mask of `call`'s target in subtask `k`'s keyframe `frame`.
fn segment(frame: &RgbdFrame, k: usize, call: &Call, asking: &Asking) -> Result<Mask, PlanError> {
    let parts = vec![
        Part::Png(png_of(frame)),
        Part::Text(prompts::SEGMENT.replace("{source_object_description}", &call.target)),
    ];
    let (w, h) = frame.dimensions();
    ask(
        asking.client,
        SEGMENTATION_MODEL,
        vec![Turn::user(parts)],
        &json!({ "thinkingConfig": { "thinkingBudget": 0 } }),
        asking.transcript,
        &format!("segment_{k}"),
        |text| parse_segmentation(text, w, h),
    )
}

/// What a subtask's questions go through.
struct Asking<'a> {
    client: &'a GeminiClient,
    transcript: &'a Transcript,
    progress: &'a ProgressBar,
}

/// Subtask `k` of the decomposition `call`: the keyframe Gemini picks from its alignment
/// phase, the target it segments there, and the replay from the keyframe; with what was
/// decided, for the evidence.
fn plan_subtask(
    demo: &Demo,
    k: usize,
    call: &Call,
    asking: &Asking,
) -> Result<(PlanSubtask, Keyframe, Value), PlanError> {
    let t0 = demo.samples[0].t_s;
    let first = sample_at(demo, call.align[0]);
    let execute = sample_at(demo, call.execute[0]).max(first + 1);
    let end = sample_at(demo, call.pullback[1]).max(execute);
    asking
        .progress
        .set_message(format!("subtask {k}: keyframe"));
    let (clip, sent) = frames_as_parts(demo, first, execute - 1, KEYFRAME_FPS, true)?;
    let mut parts = vec![Part::Text(
        prompts::KEYFRAME.replace("{source_object_description}", &call.target),
    )];
    parts.extend(clip);
    let key_time = ask(
        asking.client,
        REASONING_MODEL,
        vec![Turn::user(parts)],
        &json!({}),
        asking.transcript,
        &format!("keyframe_{k}"),
        parse_keyframe,
    )?;
    let keyframe = *sent
        .iter()
        .min_by(|&&a, &&b| {
            let d = |i: usize| (demo.samples[i].t_s - t0 - key_time).abs();
            d(a).total_cmp(&d(b))
        })
        .expect("the alignment phase sends at least one frame");
    asking.progress.inc(1);
    asking
        .progress
        .set_message(format!("subtask {k}: segmentation"));
    let frame = demo.frame(keyframe)?;
    let mask = segment(&frame, k, call, asking)?;
    asking.progress.inc(1);
    let index = |i: usize| demo.samples[i].index;
    let key_pose = demo.samples[keyframe].pose;
    let name = match &call.verb {
        Some(verb) => format!("{verb} {}", call.target),
        None => call.target.clone(),
    };
    let subtask = PlanSubtask {
        name,
        target_description: call.target.clone(),
        align_frames: [index(first), index(execute - 1)],
        execute_frames: [index(execute), index(end)],
        keyframe: index(keyframe),
        convergence_threshold: CONVERGENCE_THRESHOLD,
        keyframe_pose: Some(isometry_to_rows(&key_pose)),
        replay: replay(&demo.samples[keyframe..=end], &key_pose),
    };
    let said = json!({ "call": call, "keyframe_time_s": key_time, "keyframe": index(keyframe) });
    Ok((subtask, Keyframe { frame, mask }, said))
}
