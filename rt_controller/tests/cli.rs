//! The binary refuses bad configuration with a message naming the file and the field, and
//! exits non-zero without moving anything; its help explains each subcommand.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rt_controller"))
}

fn mock_toml() -> String {
    std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/mock.toml"))
        .unwrap()
}

/// Writes `text` as a config file and runs `goto` with it; returns (exit code, stdout, stderr).
fn goto_with(name: &str, text: &str) -> (i32, String, String) {
    let dir = std::env::temp_dir().join(format!("osil-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    let out = bin()
        .arg("--config")
        .arg(&path)
        .args(["goto", "--relative", "0.01", "0", "0"])
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn assert_refused(name: &str, text: &str, field: &str) {
    let (code, stdout, stderr) = goto_with(name, text);
    assert_eq!(code, 2, "stderr: {stderr}");
    assert!(stderr.contains(name), "the error names the file: {stderr}");
    assert!(
        stderr.contains(field),
        "the error names `{field}`: {stderr}"
    );
    assert!(!stdout.contains("cycles"), "nothing ran: {stdout}");
}

#[test]
fn a_missing_field_is_named() {
    let text = mock_toml().replace(
        "backend = \"mock\"          # mock | franka | fake-franka\n",
        "",
    );
    assert_refused("missing.toml", &text, "backend");
}

#[test]
fn a_limit_above_the_pandas_is_named() {
    let text = mock_toml().replace("velocity = 0.25", "velocity = 2.5");
    assert_refused("too-fast.toml", &text, "limits.translation.velocity");
}

#[test]
fn an_unknown_backend_is_named() {
    let text = mock_toml().replace("backend = \"mock\"", "backend = \"kuka\"");
    assert_refused("kuka.toml", &text, "arm.backend");
}

#[test]
fn a_missing_config_file_is_named() {
    let out = bin()
        .args(["--config", "/nonexistent/osil.toml", "hold"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/osil.toml"));
}

#[test]
fn help_explains_every_subcommand() {
    let out = bin().arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for sub in [
        "replay",
        "goto",
        "hold",
        "profile",
        "fake-franka",
        "check-config",
        "serve",
    ] {
        assert!(help.contains(sub), "--help lists {sub}:\n{help}");
    }
}

#[test]
fn serving_refuses_a_fast_paced_mock_and_a_bad_link_instance() {
    let dir = std::env::temp_dir().join(format!("osil-cli-serve-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |name: &str, text: String| {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let out = bin()
            .arg("--config")
            .arg(&path)
            .arg("serve")
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, stderr) = run(
        "fast.toml",
        mock_toml().replace("pacing = \"realtime\"", "pacing = \"fast\""),
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("pacing"), "{stderr}");
    let (code, stderr) = run(
        "instance.toml",
        mock_toml().replace("instance = \"default\"", "instance = \"two words\""),
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("instance.toml") && stderr.contains("link.instance"),
        "{stderr}"
    );
}
