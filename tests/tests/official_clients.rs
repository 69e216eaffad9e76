//! Franka clients from the registry as the fake Franka's judges (`OSIL_FRANKA_PYTHON` is a
//! Python that has them, set by `scripts/with_onnxruntime.sh` through
//! `scripts/install_franka_clients.sh`): `scripts/judge_fake_franka.py` drives
//! `rt_controller fake-franka` with the official pylibfranka 0.21.3 (libfranka 0.21.3, FCI
//! protocol 10) and with franka-rs 0.4.0's Python wheel on protocol 5 (a Panda) — the state's
//! pose against its joints through the URDF, the Hand, a 0.3 m Cartesian motion and a joint
//! motion with each client's defaults, to where they should end.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

use osil_tests::binary;
use osil_tests::controller::{mock_config, set};
use serde_json::Value;

/// Kills the fake when the test ends, however it ends.
struct Running(std::process::Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs the judge with `client` against a fake Franka on `protocol` at `address`; its figures.
fn judged(client: &str, protocol: &str, address: &str) -> Value {
    let python = std::env::var("OSIL_FRANKA_PYTHON").expect(
        "set OSIL_FRANKA_PYTHON (run through scripts/with_onnxruntime.sh, which installs the clients)",
    );
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::temp_dir().join(format!("osil-official-{client}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Lock-step: the tests share a busy machine, and a Python client is not real-time.
    let table = mock_config(|t| set(t, &["arm", "fake_franka"], "lockstep", true.into()));
    let config = dir.join("fake.toml");
    std::fs::write(&config, toml::to_string(&table).unwrap()).unwrap();
    let mut fake = Command::new(binary("rt_controller"))
        .args(["--config", config.to_str().unwrap(), "fake-franka"])
        .args(["--bind", address, "--protocol", protocol])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut banner = String::new();
    BufReader::new(fake.stdout.take().unwrap())
        .read_line(&mut banner)
        .unwrap();
    let _fake = Running(fake);
    assert!(banner.contains(&format!("protocol {protocol}")), "{banner}");

    let judge = Command::new(python)
        .arg(repo.join("scripts/judge_fake_franka.py"))
        .arg(address)
        .arg(repo.join("fake_robot/data/fr3.urdf"))
        .arg(client)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&judge.stdout);
    let stderr = String::from_utf8_lossy(&judge.stderr);
    assert!(judge.status.success(), "{stdout}\n{stderr}");
    let figures: Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    eprintln!("{client} on the fake: {figures}");
    let _ = std::fs::remove_dir_all(&dir);
    figures
}

#[test]
fn pylibfranka_on_protocol_10_finds_the_fake_franka_as_a_robot_is() {
    let figures = judged("pylibfranka", "10", "127.0.0.52");
    assert!(figures["cartesian_end_error_mm"].as_f64().unwrap() < 1.0);
    assert!(
        figures["states_checked"].as_u64().unwrap() > 7000,
        "two motions ran: {figures}"
    );
}

#[test]
fn franka_rs_python_on_protocol_5_finds_the_fake_panda_as_a_robot_is() {
    let figures = judged("franka-rs", "5", "127.0.0.53");
    assert!(
        figures["client"].as_str().unwrap().contains("protocol 5"),
        "{figures}"
    );
    assert!(figures["cartesian_end_error_mm"].as_f64().unwrap() < 1.0);
    assert!(figures["joint_end_error_rad"].as_f64().unwrap() < 1e-4);
}
