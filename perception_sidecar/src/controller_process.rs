//! A `rt_controller serve` (or `record`) child process with its own config file, link
//! instance and log: how the trials, the link benchmark and the end-to-end tests run the real
//! controller beside the sidecar.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use osil_shared::file_error::FileError;

/// Why the controller could not be started.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// The `rt_controller` binary is not where it was looked for.
    #[error("{} is missing: build it with `cargo build --release -p rt_controller` (or `cargo test --workspace`)", .0.display())]
    Missing(PathBuf),
    /// A file, its directory or the process itself (the binary) could not be created.
    #[error(transparent)]
    File(#[from] FileError),
}

/// What the controller runs as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// `serve`, with `--profile DIR/controller_profile` when `profile`, with the benchmark's
    /// echo port when `echo`.
    Serve {
        /// Write the latency profile.
        profile: bool,
        /// Run the busy-polling echo port (`serve --echo`).
        echo: bool,
    },
    /// `record`: the arm only read and published.
    Record,
}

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

/// The controller config at `path` as a TOML tree, to edit before a child runs with it.
pub fn read_table(path: &Path) -> Result<toml::Table, FileError> {
    let text = osil_shared::bounded::read_text(path, osil_shared::bounded::MAX_SMALL_FILE_BYTES)
        .map_err(|e| FileError::new(path, format!("cannot read: {e}")))?;
    text.parse()
        .map_err(|e| FileError::new(path, format!("not TOML: {e}")))
}

/// Sets `section.key = value` in a TOML tree (creating the sections).
pub fn set(table: &mut toml::Table, section: &[&str], key: &str, value: toml::Value) {
    let mut t = table;
    for name in section {
        let entry = t
            .entry(name.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()));
        if !entry.is_table() {
            *entry = toml::Value::Table(Default::default());
        }
        t = entry.as_table_mut().expect("made a table above");
    }
    t.insert(key.into(), value);
}

/// The `rt_controller` binary beside the running executable (cargo builds them into one
/// directory).
pub fn controller_binary() -> Result<PathBuf, ProcessError> {
    let exe =
        std::env::current_exe().map_err(|e| FileError::new(Path::new("this executable"), e))?;
    let mut dir = exe.parent().unwrap_or(Path::new("."));
    // Test executables live one level deeper, in target/<profile>/deps.
    if dir.ends_with("deps") {
        dir = dir.parent().unwrap_or(dir);
    }
    let path = dir.join("rt_controller");
    if !path.exists() {
        return Err(ProcessError::Missing(path));
    }
    Ok(path)
}

impl ControllerProcess {
    /// Writes `config` to `dir/controller.toml` and starts `binary --config … [--profile
    /// dir/controller_profile] serve|record`, logging to `dir/controller.log`.
    pub fn start(
        binary: &Path,
        config: &toml::Table,
        dir: &Path,
        role: Role,
    ) -> Result<Self, ProcessError> {
        let instance = config
            .get("link")
            .and_then(|l| l.get("instance"))
            .and_then(|i| i.as_str())
            .unwrap_or("default")
            .to_string();
        std::fs::create_dir_all(dir).map_err(|e| FileError::new(dir, e))?;
        let path = dir.join("controller.toml");
        let text = toml::to_string(config).map_err(|e| FileError::new(&path, e))?;
        std::fs::write(&path, text).map_err(|e| FileError::new(&path, e))?;
        let log = dir.join("controller.log");
        let out = std::fs::File::create(&log).map_err(|e| FileError::new(&log, e))?;
        let err = out.try_clone().map_err(|e| FileError::new(&log, e))?;
        let mut command = Command::new(binary);
        command.arg("--config").arg(&path);
        match role {
            Role::Serve { profile, echo } => {
                if profile {
                    command.arg("--profile").arg(dir.join("controller_profile"));
                }
                command.arg("serve");
                if echo {
                    command.arg("--echo");
                }
            }
            Role::Record => {
                command.arg("record");
            }
        }
        die_with_this_process(&mut command);
        let child = command
            .stdout(Stdio::from(out))
            .stderr(Stdio::from(err))
            .spawn()
            .map_err(|e| FileError::new(binary, e))?;
        Ok(Self {
            child,
            instance,
            config: path,
            log,
        })
    }

    /// Its log so far (for failure messages).
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether it is still running.
    pub fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// Asks it to stop (SIGINT, as Ctrl-C) and waits up to 10 s, then kills it; returns its
    /// exit code (None when killed).
    pub fn stop(mut self) -> Option<i32> {
        self.interrupt()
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

/// Makes `command`'s child this process's: it gets SIGTERM (a smooth stop) when this process
/// dies however it dies, rather than being left serving — and, on the virtual clock, waiting
/// for grants — with no sidecar. (Linux ties it to the thread that starts the child: callers
/// start it on the thread that owns it.) A parent that died before the prctl took effect
/// sends no signal: the child checks that its parent is still this process, and does not
/// start otherwise.
fn die_with_this_process(command: &mut Command) {
    let parent = std::process::id();
    // SAFETY: between fork and exec only prctl and getppid, which are async-signal-safe,
    // run; the errors are made without allocating.
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) == -1 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() as u32 != parent {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
}
