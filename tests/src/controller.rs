//! A `rt_controller serve` process with its own link instance and a temporary config.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use crate::binary;

static STARTED: AtomicU32 = AtomicU32::new(0);

/// A serving controller; stopped with SIGINT (then SIGKILL) when dropped.
pub struct ControllerProcess {
    child: Child,
    /// Its link instance.
    pub instance: String,
    /// The config file it runs with.
    pub config: PathBuf,
    /// Where its stdout and stderr go.
    pub log: PathBuf,
}

/// `config/mock.toml` with `edits` applied to the TOML tree, a fresh link instance, written
/// to a temporary directory.
pub fn write_config(edits: impl FnOnce(&mut toml::Table)) -> (PathBuf, String) {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let text = std::fs::read_to_string(repo.join("config/mock.toml")).unwrap();
    let mut table: toml::Table = text.parse().unwrap();
    let n = STARTED.fetch_add(1, Ordering::Relaxed);
    let instance = format!("test-{}-{n}", std::process::id());
    set(&mut table, &["link"], "instance", instance.clone().into());
    edits(&mut table);
    let dir = std::env::temp_dir().join(format!("osil-{instance}"));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("controller.toml");
    std::fs::write(&path, toml::to_string(&table).unwrap()).unwrap();
    (path, instance)
}

/// Sets `section.key = value` in a TOML tree (creating the section).
pub fn set(table: &mut toml::Table, section: &[&str], key: &str, value: toml::Value) {
    let mut t = table;
    for name in section {
        t = t
            .entry(name.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()))
            .as_table_mut()
            .unwrap();
    }
    t.insert(key.into(), value);
}

impl ControllerProcess {
    /// Starts `rt_controller --config <config> serve`.
    pub fn start(edits: impl FnOnce(&mut toml::Table)) -> Self {
        let (config, instance) = write_config(edits);
        let log = config.with_file_name("controller.log");
        let out = std::fs::File::create(&log).unwrap();
        let child = Command::new(binary("rt_controller"))
            .arg("--config")
            .arg(&config)
            .arg("serve")
            .stdout(Stdio::from(out.try_clone().unwrap()))
            .stderr(Stdio::from(out))
            .spawn()
            .unwrap();
        Self {
            child,
            instance,
            config,
            log,
        }
    }

    /// Its log so far (for failure messages).
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Asks it to stop (SIGINT, as Ctrl-C) and waits; returns its exit code and log.
    pub fn stop(mut self) -> (Option<i32>, String) {
        let code = self.interrupt();
        (code, self.log_text())
    }

    fn interrupt(&mut self) -> Option<i32> {
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGINT) };
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        None
    }
}

impl Drop for ControllerProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.interrupt();
        }
    }
}
