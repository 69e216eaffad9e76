//! The official Franka client as the fake Franka's judge: pylibfranka 0.21.3 (libfranka 0.21.3,
//! FCI protocol 10, from its PyPI wheel; `OSIL_FRANKA_PYTHON` is a Python that has it, set by
//! `scripts/with_onnxruntime.sh`) runs `scripts/judge_fake_franka.py` against
//! `rt_controller fake-franka --protocol 10`: the state's pose against its joints through the
//! FR3's URDF, the Hand, libfranka's Cartesian and joint examples to where they should end.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

use osil_tests::binary;
use osil_tests::controller::{mock_config, set};
use serde_json::Value;

const ADDRESS: &str = "127.0.0.52";

/// Kills the fake when the test ends, however it ends.
struct Running(std::process::Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn pylibfranka_on_protocol_10_finds_the_fake_franka_as_a_robot_is() {
    let python = std::env::var("OSIL_FRANKA_PYTHON").expect(
        "set OSIL_FRANKA_PYTHON (run through scripts/with_onnxruntime.sh, which installs pylibfranka)",
    );
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::temp_dir().join(format!("osil-official-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Lock-step: the tests share a busy machine, and a Python client at 1 kHz is not real-time.
    let table = mock_config(|t| set(t, &["arm", "fake_franka"], "lockstep", true.into()));
    let config = dir.join("fake.toml");
    std::fs::write(&config, toml::to_string(&table).unwrap()).unwrap();
    let mut fake = Command::new(binary("rt_controller"))
        .args([
            "--config",
            config.to_str().unwrap(),
            "fake-franka",
            "--bind",
            ADDRESS,
        ])
        .args(["--protocol", "10"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut banner = String::new();
    BufReader::new(fake.stdout.take().unwrap())
        .read_line(&mut banner)
        .unwrap();
    let _fake = Running(fake);
    assert!(banner.contains("protocol 10"), "{banner}");

    let judge = Command::new(python)
        .arg(repo.join("scripts/judge_fake_franka.py"))
        .arg(ADDRESS)
        .arg(repo.join("fake_robot/data/fr3.urdf"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&judge.stdout);
    let stderr = String::from_utf8_lossy(&judge.stderr);
    assert!(judge.status.success(), "{stdout}\n{stderr}");
    let figures: Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    eprintln!("pylibfranka on the fake: {figures}");
    assert!(figures["cartesian_end_error_mm"].as_f64().unwrap() < 1.0);
    assert!(
        figures["cycles"].as_u64().unwrap() > 7000,
        "two motions ran: {figures}"
    );
}
