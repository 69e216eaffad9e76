//! Reading Gemini's answers: the decomposition's calls with their `MM:SS-MM:SS` phase ranges
//! (free text, as the paper's prompt asks for reasoning), the keyframe's `MM:SS`, and the
//! segmentation's JSON list of `box_2d` + base64 PNG `mask`. An answer that is not what was
//! asked gets an error saying what is wrong, which the planner sends back once.

use base64::Engine;
use serde_json::Value;

use osil_shared::frame::Mask;

/// A time range in seconds.
pub type Range = [f64; 2];

/// One `do_task` call of the decomposition.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Call {
    /// `visual_target`.
    pub target: String,
    /// The verb of the primitive ("pick", "place", …) where the answer names one.
    pub verb: Option<String>,
    /// `align_gripper_to` phase (s).
    pub align: Range,
    /// `execute_stored_waypoints` phase (s).
    pub execute: Range,
    /// `pullback` phase (s); where the answer gives none, empty at the execution's end.
    pub pullback: Range,
}

/// The phase a range belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Align,
    Execute,
    Pullback,
}

const PHASE_NAMES: [&str; 3] = ["align_gripper_to", "execute_stored_waypoints", "pullback"];
const VERBS: [&str; 10] = [
    "pick", "place", "press", "push", "wipe", "pour", "insert", "open", "close", "turn",
];

/// `MM:SS` or `MM:SS.s` at the start of `s`, with the length it takes.
fn time_at(s: &str) -> Option<(f64, usize)> {
    let b = s.as_bytes();
    let digits = |from: usize| b[from..].iter().take_while(|c| c.is_ascii_digit()).count();
    let m = digits(0);
    if !(1..=2).contains(&m) || b.get(m) != Some(&b':') {
        return None;
    }
    let sec = digits(m + 1);
    if sec != 2 {
        return None;
    }
    let mut end = m + 1 + sec;
    let mut value = s[..m].parse::<f64>().ok()? * 60.0 + s[m + 1..end].parse::<f64>().ok()?;
    if b.get(end) == Some(&b'.') && digits(end + 1) > 0 {
        let frac = digits(end + 1);
        value += format!("0.{}", &s[end + 1..end + 1 + frac])
            .parse::<f64>()
            .ok()?;
        end += 1 + frac;
    }
    value.is_finite().then_some((value, end))
}

/// Every time (`MM:SS`) in `line` with its byte offset, and whether it starts a range.
fn times(line: &str) -> Vec<(usize, f64, Option<f64>)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < line.len() {
        let prev_digit = i > 0 && line.as_bytes()[i - 1].is_ascii_digit();
        if !line.is_char_boundary(i) || prev_digit {
            i += 1;
            continue;
        }
        if let Some((start, len)) = time_at(&line[i..]) {
            let rest = &line[i + len..];
            let trimmed = rest.trim_start_matches([' ', '-', '–', '—', 't', 'o']);
            let dash = rest.len() - trimmed.len();
            let end = (dash > 0)
                .then(|| time_at(trimmed))
                .flatten()
                .map(|(e, l)| (e, dash + l));
            out.push((i, start, end.map(|(e, _)| e)));
            i += len + end.map_or(0, |(_, l)| l);
        } else {
            i += 1;
        }
    }
    out
}

/// The phase named last in `text` (by byte offset), if any.
fn phase_named(text: &str) -> Option<(usize, Phase)> {
    let lower = text.to_lowercase();
    let mut best: Option<(usize, Phase)> = None;
    for (names, phase) in [
        (&["align"][..], Phase::Align),
        (&["execute", "waypoints"][..], Phase::Execute),
        (&["pullback", "pull back", "pull-back"][..], Phase::Pullback),
    ] {
        for n in names {
            if let Some(at) = lower.rfind(n) {
                if best.is_none_or(|(b, _)| at > b) {
                    best = Some((at, phase));
                }
            }
        }
    }
    best
}

/// The value of `visual_target = '…'` / `visual_target: …` on `line`.
fn target_on(line: &str) -> Option<String> {
    let lower = line.to_lowercase();
    let at = lower
        .find("visual_target")
        .or_else(|| lower.find("visual target"))?;
    let rest = line[at + "visual_target".len()..].trim_start();
    let rest = rest.strip_prefix(['=', ':'])?.trim();
    let value = rest
        .trim_matches(|c: char| {
            matches!(
                c,
                '\'' | '"' | '`' | '“' | '”' | '‘' | '’' | '*' | ',' | '.'
            )
        })
        .trim();
    (!value.is_empty() && !value.starts_with('{')).then(|| value.to_string())
}

#[derive(Default)]
struct Partial {
    target: Option<String>,
    verb: Option<String>,
    ranges: [Option<Range>; 3],
}

impl Partial {
    fn is_empty(&self) -> bool {
        self.target.is_none() && self.ranges.iter().all(Option::is_none)
    }
}

fn finish(p: Partial, k: usize) -> Result<Call, String> {
    let call = k + 1;
    let target = p
        .target
        .ok_or_else(|| format!("call {call}: no visual_target"))?;
    let align = p.ranges[0].ok_or_else(|| format!("call {call}: no align_gripper_to range"))?;
    let execute =
        p.ranges[1].ok_or_else(|| format!("call {call}: no execute_stored_waypoints range"))?;
    let pullback = p.ranges[2].unwrap_or([execute[1], execute[1]]);
    Ok(Call {
        target,
        verb: p.verb,
        align,
        execute,
        pullback,
    })
}

/// The calls of a decomposition answer, checked against the prompt's constraints (each
/// range ordered, the phases in order without overlap, calls in order, all within the video
/// of `duration_s` seconds).
pub fn parse_decomposition(text: &str, duration_s: f64) -> Result<Vec<Call>, String> {
    let mut calls = Vec::new();
    let mut current = Partial::default();
    let mut last_phase: Option<Phase> = None;
    for raw in text.lines() {
        let line = raw.replace(['*', '`', '#'], "");
        if let Some(target) = target_on(&line) {
            if current.target.is_some() || current.ranges.iter().any(Option::is_some) {
                calls.push(std::mem::take(&mut current));
            }
            current.target = Some(target);
        }
        let lower = line.to_lowercase();
        if current.verb.is_none() {
            current.verb = VERBS
                .iter()
                .find(|v| {
                    lower
                        .split(|c: char| !c.is_alphanumeric())
                        .any(|w| w == **v)
                })
                .map(|v| v.to_string());
        }
        for (at, start, end) in times(&line) {
            let Some(end) = end else { continue };
            let phase = phase_named(&line[..at]).map(|(_, p)| p).or(last_phase);
            let Some(phase) = phase else { continue };
            let slot = phase as usize;
            if current.ranges[slot].is_some() {
                calls.push(std::mem::take(&mut current));
            }
            current.ranges[slot] = Some([start, end]);
        }
        if let Some((_, p)) = phase_named(&line) {
            last_phase = Some(p);
        }
    }
    if !current.is_empty() {
        calls.push(current);
    }
    // A stray visual_target line with no ranges (a summary) joins nothing.
    calls.retain(|c| c.ranges.iter().any(Option::is_some));
    if calls.is_empty() {
        return Err(format!(
            "no do_task call with {} ranges in the format 'MM:SS-MM:SS'",
            PHASE_NAMES.join(" / ")
        ));
    }
    let calls: Vec<Call> = calls
        .into_iter()
        .enumerate()
        .map(|(k, p)| finish(p, k))
        .collect::<Result<_, _>>()?;
    check_calls(&calls, duration_s)?;
    Ok(calls)
}

fn check_calls(calls: &[Call], duration_s: f64) -> Result<(), String> {
    let mm = super::prompts::mm_ss;
    let mut previous_end = 0.0f64;
    for (k, c) in calls.iter().enumerate() {
        let call = k + 1;
        let phases = [c.align, c.execute, c.pullback];
        for (name, r) in PHASE_NAMES.iter().zip(&phases) {
            if r[0] > r[1] {
                return Err(format!(
                    "call {call}: {name} {}-{} ends before it starts",
                    mm(r[0]),
                    mm(r[1])
                ));
            }
            // Timestamps are whole seconds: allow the video's last second.
            if duration_s.is_nan() || r[1] > duration_s.ceil() {
                return Err(format!(
                    "call {call}: {name} ends at {}, after the video ({})",
                    mm(r[1]),
                    mm(duration_s)
                ));
            }
        }
        for w in 0..2 {
            if phases[w + 1][0] < phases[w][1] {
                return Err(format!(
                    "call {call}: {} starts at {}, before {} ends ({}): the ranges must not overlap",
                    PHASE_NAMES[w + 1],
                    mm(phases[w + 1][0]),
                    PHASE_NAMES[w],
                    mm(phases[w][1])
                ));
            }
        }
        if c.align[0] < previous_end {
            return Err(format!(
                "call {call}: starts at {}, before call {k} ends ({}): the ranges must not overlap",
                mm(c.align[0]),
                mm(previous_end)
            ));
        }
        previous_end = c.pullback[1];
    }
    Ok(())
}

/// The keyframe time of a keyframe answer: its last `MM:SS` (the conclusion follows the
/// reasoning).
pub fn parse_keyframe(text: &str) -> Result<f64, String> {
    text.lines()
        .flat_map(|l| times(l).into_iter().map(|(_, t, _)| t).collect::<Vec<_>>())
        .next_back()
        .ok_or_else(|| "no timestamp in the format 'MM:SS'".to_string())
}

/// The JSON list in `text` (which may be fenced or surrounded by prose).
fn json_list(text: &str) -> Result<Vec<Value>, String> {
    if text.contains("<seg_") || text.contains("<loc") {
        return Err("the answer gives segmentation tokens instead of a mask PNG: give a JSON list of objects with \"box_2d\" and \"mask\" (a base64 PNG)".into());
    }
    let (Some(a), Some(b)) = (text.find('['), text.rfind(']')) else {
        return Err("no JSON list in the answer (it may be cut off)".into());
    };
    if b < a {
        return Err("no JSON list in the answer (it may be cut off)".into());
    }
    match serde_json::from_str::<Value>(&text[a..=b]) {
        Ok(Value::Array(items)) => Ok(items),
        Ok(_) => Err("the answer's JSON is not a list".into()),
        Err(e) => Err(format!(
            "the answer's JSON list does not parse ({e}); it may be cut off"
        )),
    }
}

/// The mask of a segmentation answer on an image of `width`×`height` (as it was sent): the
/// first object's PNG probability map resized to its `box_2d` and thresholded at 127.
pub fn parse_segmentation(text: &str, width: u32, height: u32) -> Result<Mask, String> {
    let items = json_list(text)?;
    let item = items
        .first()
        .ok_or("the answer's list is empty: no object segmented")?;
    if item.get("points").is_some() || item.get("polygon").is_some() || item["mask"].is_array() {
        return Err("the answer gives a polygon instead of a mask PNG: give \"mask\" as a base64 PNG covering \"box_2d\"".into());
    }
    let b = item["box_2d"]
        .as_array()
        .filter(|b| b.len() == 4)
        .and_then(|b| b.iter().map(Value::as_f64).collect::<Option<Vec<f64>>>())
        .ok_or("\"box_2d\" is not [ymin, xmin, ymax, xmax]")?;
    if b.iter().any(|v| !(0.0..=1000.0).contains(v)) || b[0] >= b[2] || b[1] >= b[3] {
        return Err(format!(
            "\"box_2d\" {b:?} is not an ordered box within 0–1000"
        ));
    }
    let (y0, x0, y1, x1) = (
        (b[0] / 1000.0 * f64::from(height)).floor() as u32,
        (b[1] / 1000.0 * f64::from(width)).floor() as u32,
        ((b[2] / 1000.0 * f64::from(height)).ceil() as u32).min(height),
        ((b[3] / 1000.0 * f64::from(width)).ceil() as u32).min(width),
    );
    let data = item["mask"].as_str().ok_or("\"mask\" is missing")?;
    let data = data.split_once("base64,").map_or(data, |(_, d)| d).trim();
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(data)
        .map_err(|e| format!("\"mask\" is not base64 ({e})"))?;
    let png = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
        .map_err(|e| format!("\"mask\" is not a PNG ({e})"))?
        .to_luma8();
    let (bw, bh) = ((x1 - x0).max(1), (y1 - y0).max(1));
    let fitted = image::imageops::resize(&png, bw, bh, image::imageops::FilterType::Triangle);
    let mut mask = Mask::empty(width, height);
    for (x, y, p) in fitted.enumerate_pixels() {
        if p[0] > 127 && x0 + x < width && y0 + y < height {
            mask.pixels[((y0 + y) * width + x0 + x) as usize] = true;
        }
    }
    if mask.count() == 0 {
        return Err("the mask is empty".into());
    }
    Ok(mask)
}

#[cfg(test)]
mod tests {
    use super::*;

    const ANSWER: &str = "The robot picks a block and places it.\n\n\
**Call 1**\n\
visual_target = 'green block'\n\
Reasoning: the gripper width drops at 00:05 (sensor readings), a pick.\n\
- align_gripper_to: 00:00-00:03\n\
- execute_stored_waypoints: 00:03-00:05\n\
- pullback: 00:05-00:06\n\n\
**Call 2**\n\
visual_target: \"red block\"\n\
This is a place.\n\
align_gripper_to phase\n\
00:06 - 00:09\n\
execute_stored_waypoints phase: 00:09–00:11\n\
pullback: 00:11-00:12\n";

    #[test]
    fn a_free_text_decomposition_gives_its_calls() {
        let calls = parse_decomposition(ANSWER, 12.4).unwrap();
        assert_eq!(calls.len(), 2);
        assert_eq!(calls[0].target, "green block");
        assert_eq!(calls[0].verb.as_deref(), Some("pick"));
        assert_eq!(calls[0].align, [0.0, 3.0]);
        assert_eq!(calls[1].target, "red block");
        assert_eq!(calls[1].align, [6.0, 9.0]);
        assert_eq!(calls[1].execute, [9.0, 11.0]);
        assert_eq!(calls[1].pullback, [11.0, 12.0]);
    }

    #[test]
    fn decompositions_breaking_the_prompt_s_constraints_are_named() {
        let e = parse_decomposition(ANSWER, 8.0).unwrap_err();
        assert!(e.contains("after the video"), "{e}");
        let overlap = ANSWER.replace("00:06 - 00:09", "00:04 - 00:09");
        let e = parse_decomposition(&overlap, 12.4).unwrap_err();
        assert!(
            e.contains("call 2") && e.contains("must not overlap"),
            "{e}"
        );
        let e = parse_decomposition("I cannot tell what the robot does.", 12.0).unwrap_err();
        assert!(e.contains("MM:SS-MM:SS"), "{e}");
        let e = parse_decomposition(&ANSWER.replace("visual_target = 'green block'\n", ""), 12.4)
            .unwrap_err();
        assert!(e.contains("call 1: no visual_target"), "{e}");
    }

    #[test]
    fn keyframe_answers_give_their_last_timestamp() {
        assert_eq!(
            parse_keyframe("At 00:01 the block is cut off; at 00:02.4 it is whole.\nAnswer: 00:02")
                .unwrap(),
            2.0
        );
        assert!(parse_keyframe("The block is never visible.").is_err());
    }

    fn png(w: u32, h: u32, value: u8) -> String {
        let img = image::GrayImage::from_pixel(w, h, image::Luma([value]));
        let mut bytes = Vec::new();
        img.write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .unwrap();
        base64::engine::general_purpose::STANDARD.encode(bytes)
    }

    #[test]
    fn a_segmentation_answer_becomes_the_mask_of_its_box() {
        let text = format!(
            "Here you go:\n```json\n[{{\"box_2d\": [250, 500, 500, 750], \"mask\": \"data:image/png;base64,{}\", \"label\": \"red block\"}}]\n```",
            png(16, 16, 255)
        );
        let mask = parse_segmentation(&text, 640, 480).unwrap();
        // 0.25–0.5 of 480 rows, 0.5–0.75 of 640 columns.
        assert_eq!(mask.count(), 120 * 160);
        assert!(mask.get(400, 150) && !mask.get(300, 150));
    }

    #[test]
    fn segmentation_answers_that_are_not_masks_are_named() {
        let e = parse_segmentation("<seg_12><seg_40> red block", 640, 480).unwrap_err();
        assert!(e.contains("segmentation tokens"), "{e}");
        let e = parse_segmentation(
            "[{\"box_2d\": [1, 2, 3, 4], \"points\": [[1, 2], [3, 4]]}]",
            640,
            480,
        )
        .unwrap_err();
        assert!(e.contains("polygon"), "{e}");
        let e = parse_segmentation("[{\"box_2d\": [250, 500, 500", 640, 480).unwrap_err();
        assert!(e.contains("cut off"), "{e}");
        let e = parse_segmentation(
            &format!(
                "[{{\"box_2d\": [250, 500, 500, 750], \"mask\": \"{}\"}}]",
                png(4, 4, 0)
            ),
            640,
            480,
        )
        .unwrap_err();
        assert!(e.contains("empty"), "{e}");
    }
}
