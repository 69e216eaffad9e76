//! The Gemini planner against a loopback mock of the REST API serving canned answers — good,
//! malformed, truncated, 429, 5xx, too slow, segmentation tokens — so the whole client path
//! runs with no network; and the API key never shows in output or files.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

use common::segmentation_answer;
use indicatif::ProgressBar;
use osil_shared::frame::load_mask;
use osil_shared::plan::Plan;
use osil_sim::teacher::demonstrate;
use osil_sim::Task;
use perception_sidecar::plan_dir;
use perception_sidecar::planner::gemini::client::{ApiKey, ClientConfig, GeminiClient};
use perception_sidecar::planner::gemini::plan_gemini as draft_with_gemini;

const KEY: &str = "test-key-5ecret-0123456789";

/// What the mock answers a request with.
#[derive(Clone)]
enum Reply {
    /// 200 with a generateContent response holding this text.
    Answer(String),
    /// This status with this body.
    Status(u16, String),
    /// Waits this long, then answers.
    Slow(Duration, Box<Reply>),
}

/// A request the mock received.
#[derive(Debug, Clone)]
struct Received {
    url: String,
    key: Option<String>,
    body: String,
}

struct Mock {
    endpoint: String,
    received: Arc<Mutex<Vec<Received>>>,
}

/// Serves `script` in order (then 500s) on a loopback port.
fn serve(script: Vec<Reply>) -> Mock {
    let server = tiny_http::Server::http("127.0.0.1:0").unwrap();
    let endpoint = format!("http://{}/v1beta", server.server_addr().to_ip().unwrap());
    let received = Arc::new(Mutex::new(Vec::new()));
    let log = received.clone();
    std::thread::spawn(move || {
        let mut script = script.into_iter();
        for mut request in server.incoming_requests() {
            let mut body = String::new();
            let _ = request.as_reader().read_to_string(&mut body);
            log.lock().unwrap().push(Received {
                url: request.url().to_string(),
                key: request
                    .headers()
                    .iter()
                    .find(|h| h.field.equiv("x-goog-api-key"))
                    .map(|h| h.value.to_string()),
                body,
            });
            let mut reply = script
                .next()
                .unwrap_or(Reply::Status(500, "script exhausted".into()));
            if let Reply::Slow(wait, then) = reply {
                std::thread::sleep(wait);
                reply = *then;
            }
            let (status, body) = match reply {
                Reply::Answer(text) => (
                    200,
                    serde_json::json!({"candidates": [{"content": {"role": "model", "parts": [{"text": text}]}}]})
                        .to_string(),
                ),
                Reply::Status(status, body) => (status, body),
                Reply::Slow(..) => unreachable!("a slow reply wraps an answer"),
            };
            let _ =
                request.respond(tiny_http::Response::from_string(body).with_status_code(status));
        }
    });
    Mock { endpoint, received }
}

/// The press-button demonstration all cases plan (taught once).
fn demo() -> &'static Path {
    static DEMO: OnceLock<PathBuf> = OnceLock::new();
    DEMO.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("osil-gemini-demo-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        demonstrate(Task::PressButton, &Task::PressButton.scene(), &dir, 3).unwrap();
        dir
    })
}

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("osil-gemini-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn client(mock: &Mock) -> GeminiClient {
    GeminiClient::new(
        ApiKey::new(KEY),
        ClientConfig {
            endpoint: mock.endpoint.clone(),
            timeout: Duration::from_millis(400),
            retries: 2,
            backoff: Duration::from_millis(10),
        },
    )
}

const DECOMPOSITION: &str = "The robot presses the button once; nothing is picked.\n\n\
**Call 1** (press)\n\
visual_target = 'red button on a dark grey base'\n\
The sensor readings show the gripper closed throughout.\n\
- align_gripper_to: 00:00-00:01\n\
- execute_stored_waypoints: 00:01-00:03\n\
- pullback: 00:03-00:03\n";

const KEYFRAME: &str =
    "The button is whole with margin from 00:00.4 on; the best view is at\n00:01";

fn good_script() -> Vec<Reply> {
    vec![
        Reply::Answer(DECOMPOSITION.into()),
        Reply::Answer(KEYFRAME.into()),
        Reply::Answer(segmentation_answer([400, 400, 600, 600], "red button")),
    ]
}

/// Plans `demo` with Gemini into the plan directory `out`, as `plan --planner gemini` does.
fn plan_gemini(
    demo: &Path,
    out: &Path,
    client: &GeminiClient,
    progress: &ProgressBar,
) -> anyhow::Result<Plan> {
    let draft = draft_with_gemini(demo, out, client, progress)?;
    plan_dir::write(out, &draft)?;
    Ok(draft.plan)
}

#[test]
fn a_good_conversation_makes_a_plan_from_the_answers() {
    let mock = serve(good_script());
    let out = out_dir("good");
    let plan: Plan = plan_gemini(demo(), &out, &client(&mock), &ProgressBar::hidden()).unwrap();
    assert_eq!(plan.planner, "gemini");
    assert_eq!(plan.subtasks.len(), 1);
    let s = &plan.subtasks[0];
    assert_eq!(s.name, "press red button on a dark grey base");
    // 00:00-00:01 at 30 fps: the alignment ends before frame 30, where execution starts.
    assert_eq!(s.align_frames[0], 0);
    assert_eq!(s.execute_frames[0], 30);
    // Keyframes are offered at 5 fps up to frame 29; 00:01 is nearest 0.8 s (frame 24).
    assert_eq!(s.keyframe, 24);
    // The mask is the box: rows and columns 40–60 % of 480 × 640.
    let mask = load_mask(&out.join("keyframes/0.mask.png"), 640, 480).unwrap();
    assert_eq!(mask.count(), 96 * 128);
    let received = mock.received.lock().unwrap().clone();
    assert_eq!(received.len(), 3);
    assert!(received[0]
        .url
        .ends_with("/models/gemini-2.5-pro:generateContent"));
    assert!(received[1]
        .url
        .ends_with("/models/gemini-2.5-pro:generateContent"));
    assert!(received[2]
        .url
        .ends_with("/models/gemini-2.5-flash:generateContent"));
    for r in &received {
        assert_eq!(r.key.as_deref(), Some(KEY));
        assert!(!r.url.contains(KEY));
    }
    // The paper's prompts, filled in; the video at 1 fps, the clip at 5 fps.
    assert!(received[0]
        .body
        .contains("Give timestamps range in the format start then finish 'MM:SS-MM:SS'"));
    assert!(received[0]
        .body
        .contains("time | gripper width (m) | velocity x, y, z (m/s) | speed (m/s)"));
    assert_eq!(received[0].body.matches("image/png").count(), 4);
    assert!(received[1]
        .body
        .contains("Visual Target: red button on a dark grey base"));
    assert_eq!(received[1].body.matches("image/png").count(), 5);
    assert!(received[2]
        .body
        .contains("Give the segmentation masks for the red button on a dark grey base"));
    assert!(received[2].body.contains("\"thinkingBudget\":0"));
    // Raw answers are kept for audit.
    let kept = std::fs::read_to_string(out.join("answers/decompose.answer0.txt")).unwrap();
    assert_eq!(kept, DECOMPOSITION);
}

#[test]
fn an_unusable_answer_is_sent_back_once_with_what_is_wrong() {
    let mut script = vec![Reply::Answer("The robot moves around a bit.".into())];
    script.extend(good_script());
    let mock = serve(script);
    let out = out_dir("malformed");
    plan_gemini(demo(), &out, &client(&mock), &ProgressBar::hidden()).unwrap();
    let received = mock.received.lock().unwrap().clone();
    assert_eq!(received.len(), 4);
    assert!(received[1]
        .body
        .contains("That answer could not be used: no do_task call"));
    assert!(received[1].body.contains("The robot moves around a bit."));
}

#[test]
fn answers_unusable_twice_give_a_named_error() {
    let cases: [(&str, Vec<Reply>, &str); 3] = [
        (
            "prose",
            vec![
                Reply::Answer("I am not sure.".into()),
                Reply::Answer("Still not sure.".into()),
            ],
            "gemini-2.5-pro (decompose): no usable answer after asking again: no do_task call",
        ),
        (
            "truncated",
            vec![
                Reply::Answer(DECOMPOSITION.into()),
                Reply::Answer(KEYFRAME.into()),
                Reply::Answer("[{\"box_2d\": [400, 400, 6".into()),
                Reply::Answer(
                    "[{\"box_2d\": [400, 400, 600, 600], \"mask\": \"data:image/png;base64,iVBO"
                        .into(),
                ),
            ],
            "gemini-2.5-flash (segment_0): no usable answer after asking again",
        ),
        (
            "tokens",
            vec![
                Reply::Answer(DECOMPOSITION.into()),
                Reply::Answer(KEYFRAME.into()),
                Reply::Answer("<seg_3><seg_77><seg_120>".into()),
                Reply::Answer("<seg_3><seg_77><seg_120>".into()),
            ],
            "segmentation tokens instead of a mask PNG",
        ),
    ];
    for (name, script, expected) in cases {
        let mock = serve(script);
        let e = plan_gemini(
            demo(),
            &out_dir(name),
            &client(&mock),
            &ProgressBar::hidden(),
        )
        .unwrap_err();
        let e = format!("{e:#}");
        assert!(e.contains(expected), "{name}: {e}");
    }
}

#[test]
fn rate_limits_and_server_errors_are_retried_and_a_slow_api_times_out() {
    let mut script = vec![
        Reply::Status(
            429,
            r#"{"error": {"message": "Resource has been exhausted"}}"#.into(),
        ),
        Reply::Status(503, "overloaded".into()),
    ];
    script.extend(good_script());
    let mock = serve(script);
    plan_gemini(
        demo(),
        &out_dir("retried"),
        &client(&mock),
        &ProgressBar::hidden(),
    )
    .unwrap();
    assert_eq!(mock.received.lock().unwrap().len(), 5);

    let slow = || {
        Reply::Slow(
            Duration::from_millis(1500),
            Box::new(Reply::Answer(DECOMPOSITION.into())),
        )
    };
    let mock = serve(vec![slow(), slow(), slow()]);
    let e = plan_gemini(
        demo(),
        &out_dir("slow"),
        &client(&mock),
        &ProgressBar::hidden(),
    )
    .unwrap_err();
    let e = format!("{e:#}");
    assert!(
        e.contains("gemini-2.5-pro: no answer after 3 attempts"),
        "{e}"
    );

    let mock = serve(vec![Reply::Status(
        400,
        r#"{"error": {"message": "API key not valid"}}"#.into(),
    )]);
    let e = plan_gemini(
        demo(),
        &out_dir("refused"),
        &client(&mock),
        &ProgressBar::hidden(),
    )
    .unwrap_err();
    assert!(
        format!("{e:#}").contains("HTTP 400: API key not valid"),
        "{e:#}"
    );
    // A refusal is not retried.
    assert_eq!(mock.received.lock().unwrap().len(), 1);
}

/// Every file under `dir`, read as bytes.
fn files_under(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(files_under(&path));
        } else {
            out.push((path.clone(), std::fs::read(&path).unwrap()));
        }
    }
    out
}

#[test]
fn the_key_never_shows_in_output_or_files() {
    let sidecar = || {
        let mut c = Command::new(env!("CARGO_BIN_EXE_perception_sidecar"));
        c.env("GEMINI_API_KEY", KEY);
        c
    };
    // A server that echoes the key in its error must not get it printed.
    let mock = serve(vec![Reply::Status(
        400,
        format!(r#"{{"error": {{"message": "API key {KEY} not valid"}}}}"#),
    )]);
    let refused = sidecar()
        .args([
            "plan",
            "--planner",
            "gemini",
            "--gemini-endpoint",
            &mock.endpoint,
            "--out",
        ])
        .arg(out_dir("cli-refused"))
        .arg(demo())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("API key <redacted> not valid"), "{stderr}");
    assert!(!stderr.contains(KEY) && !String::from_utf8_lossy(&refused.stdout).contains(KEY));

    let mock = serve(good_script());
    let out = out_dir("cli-good");
    let good = sidecar()
        .args([
            "plan",
            "--planner",
            "gemini",
            "--gemini-endpoint",
            &mock.endpoint,
            "--out",
        ])
        .arg(&out)
        .arg(demo())
        .output()
        .unwrap();
    assert!(
        good.status.success(),
        "{}",
        String::from_utf8_lossy(&good.stderr)
    );
    for text in [&good.stdout, &good.stderr] {
        assert!(!String::from_utf8_lossy(text).contains(KEY));
    }
    for (path, bytes) in files_under(&out) {
        assert!(
            !bytes.windows(KEY.len()).any(|w| w == KEY.as_bytes()),
            "{} holds the key",
            path.display()
        );
    }
    // Without a key, a clear message.
    let none = Command::new(env!("CARGO_BIN_EXE_perception_sidecar"))
        .env_remove("GEMINI_API_KEY")
        .args(["plan", "--planner", "gemini", "--out"])
        .arg(out_dir("cli-nokey"))
        .arg(demo())
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&none.stderr).contains("set GEMINI_API_KEY"));
}
