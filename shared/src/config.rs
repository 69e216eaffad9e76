//! Configuration files: a TOML loader whose errors name the file and the field, and the
//! controller's configuration types with their validation.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::field::FieldError;
use crate::limits::{CartesianLimits, PANDA_LIMITS};

/// The major version of the configuration schema this build reads.
pub const CONFIG_VERSION: u32 = 1;

/// A configuration problem, always tied to a file and, where known, a field.
#[derive(Debug, thiserror::Error)]
#[error("{}: {}{}", file.display(), field.as_ref().map(|f| format!("field `{f}`: ")).unwrap_or_default(), message)]
pub struct ConfigError {
    /// The file that was being read.
    pub file: PathBuf,
    /// Dotted path of the offending field (e.g. `limits.translation.velocity`), if known.
    pub field: Option<String>,
    /// What is wrong with it.
    pub message: String,
}

impl ConfigError {
    /// An error about `field` in `file`.
    pub fn field(file: &Path, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            file: file.to_path_buf(),
            field: Some(field.into()),
            message: message.into(),
        }
    }
}

/// A configuration type that can check its own values after parsing.
pub trait Validate {
    /// The first invalid field.
    fn validate(&self) -> Result<(), FieldError>;
}

/// Reads and validates a TOML file; every error names the file and the field.
pub fn load_toml<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
    let text = read_text(path, crate::bounded::MAX_SMALL_FILE_BYTES)?;
    parse_toml(path, &text)
}

/// The text of the configuration file `path`, refused unread beyond `max_bytes`.
pub(crate) fn read_text(path: &Path, max_bytes: u64) -> Result<String, ConfigError> {
    crate::bounded::read_text(path, max_bytes).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        field: None,
        message: format!("cannot read: {e}"),
    })
}

/// Parses and validates TOML text that came from `path` (used by [`load_toml`] and tests).
pub fn parse_toml<T: DeserializeOwned + Validate>(
    path: &Path,
    text: &str,
) -> Result<T, ConfigError> {
    let deserializer = toml::Deserializer::new(text);
    let value: T = serde_path_to_error::deserialize(deserializer).map_err(|e| {
        let field = e.path().to_string();
        let inner = e.into_inner();
        ConfigError {
            file: path.to_path_buf(),
            field: (field != ".").then_some(field),
            message: inner.message().to_string(),
        }
    })?;
    value
        .validate()
        .map_err(|e| ConfigError::field(path, e.field, e.problem))?;
    Ok(value)
}

/// Which arm the controller drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// The in-process simulated Panda.
    Mock,
    /// A real Franka through libfranka-rs.
    Franka,
    /// libfranka-rs against the in-process wire-level fake Franka.
    FakeFranka,
}

impl Backend {
    /// Its name in the config file (`[arm] backend`).
    pub fn name(self) -> &'static str {
        match self {
            Backend::Mock => "mock",
            Backend::Franka => "franka",
            Backend::FakeFranka => "fake-franka",
        }
    }
}

/// The FCI client library the `franka` and `fake-franka` backends drive the arm through.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FrankaClient {
    /// libfranka-rs 0.9: FCI protocol 5 only (Panda, system ≥ 4.2.1).
    #[default]
    LibfrankaRs,
    /// franka-rs 0.4: protocol 10 (FR3, system ≥ 5.9), falling back to 5 (Panda).
    FrankaRs,
}

impl FrankaClient {
    /// Its name in the config file (`[arm] client`).
    pub fn name(self) -> &'static str {
        match self {
            FrankaClient::LibfrankaRs => "libfranka-rs",
            FrankaClient::FrankaRs => "franka-rs",
        }
    }
}

/// How the mock arm paces its cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Pacing {
    /// One cycle per millisecond of wall-clock time (absolute deadlines).
    #[default]
    Realtime,
    /// Cycles back to back, simulated time still advancing 1 ms per cycle (tests, batch runs).
    Fast,
    /// Served only: cycles back to back up to the virtual time the sidecar grants over the
    /// link (`sim/clock`), so a simulated session runs faster than real time, deterministically.
    Virtual,
}

/// Faults the simulated arm can inject.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// Probability that a cycle's command never reaches the arm (mock) or that a state packet is
    /// lost (fake-franka).
    pub lost_cycle_probability: f64,
    /// Probability that the controller's cycle is delayed by `late_cycle_us`.
    pub late_cycle_probability: f64,
    /// Extra delay of a late cycle, in microseconds.
    pub late_cycle_us: u64,
    /// Simulated time (s since the motion started) at which the arm raises a Cartesian reflex.
    pub reflex_at_s: Option<f64>,
    /// Seed of the fault generator, so runs are reproducible.
    pub seed: u64,
}

/// Parameters of the simulated Panda (used by `mock` and `fake-franka`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimArmConfig {
    /// Time constant of the measured pose following the commanded pose (s).
    pub measured_lag_s: f64,
    /// Cycle pacing of the mock backend.
    pub pacing: Pacing,
    /// Initial `O_T_EE`, row-major.
    pub initial_pose: [[f64; 4]; 4],
    /// Initial gripper opening (m).
    pub gripper_width_m: f64,
    /// Gripper maximum opening (m).
    pub gripper_max_width_m: f64,
    /// Gripper maximum finger speed, as rate of change of the width (m/s).
    pub gripper_max_speed_m_s: f64,
    /// Injected faults.
    pub faults: FaultConfig,
    /// The arm in MuJoCo's physics instead of the lag (`[arm.sim.mujoco]`; needs a build
    /// with the `mujoco` feature).
    pub mujoco: Option<MujocoConfig>,
}

/// The simulated Panda as a body in MuJoCo's contact physics: the Menagerie Panda of a scene
/// file, its joints driven by the robot's joint controller, its contacts raising the robot's
/// collision reflexes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MujocoConfig {
    /// The MJCF scene (the Panda, the table, the objects) as `osil-mujoco` writes it.
    pub scene: std::path::PathBuf,
    /// Contact force on the end effector above which the robot raises `cartesian_reflex`
    /// (N, per axis; libfranka's `setDefaultBehavior` sets 20).
    #[serde(default = "default_collision_force_n")]
    pub collision_force_n: f64,
    /// External joint torque above which it raises `joint_reflex` (N·m, joints 1–7; libfranka's
    /// `setDefaultBehavior` sets 20, 20, 18, 18, 16, 14, 12).
    #[serde(default = "default_collision_torque_nm")]
    pub collision_torque_nm: [f64; 7],
}

fn default_collision_force_n() -> f64 {
    20.0
}

fn default_collision_torque_nm() -> [f64; 7] {
    [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0]
}

impl MujocoConfig {
    /// The thresholds are positive forces and torques.
    fn check(&self) -> Result<(), FieldError> {
        use crate::field::in_range;
        in_range(
            "collision_force_n",
            self.collision_force_n,
            0.1,
            1000.0,
            " N",
        )?;
        for t in self.collision_torque_nm {
            in_range("collision_torque_nm", t, 0.1, 1000.0, " N·m")?;
        }
        Ok(())
    }
}

impl Default for SimArmConfig {
    fn default() -> Self {
        Self {
            measured_lag_s: 0.003,
            pacing: Pacing::Realtime,
            // The Panda's usual ready pose: TCP 0.3 m ahead, 0.48 m up, pointing down.
            initial_pose: [
                [1.0, 0.0, 0.0, 0.307],
                [0.0, -1.0, 0.0, 0.0],
                [0.0, 0.0, -1.0, 0.487],
                [0.0, 0.0, 0.0, 1.0],
            ],
            gripper_width_m: 0.08,
            gripper_max_width_m: 0.08,
            gripper_max_speed_m_s: 0.1,
            faults: FaultConfig::default(),
            mujoco: None,
        }
    }
}

/// Whether libfranka-rs insists on a real-time kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RealtimePolicy {
    /// Refuse to run without `/sys/kernel/realtime` (the safe default on the workstation).
    #[default]
    Enforce,
    /// Run anyway (bench tests, fake-franka).
    Ignore,
}

/// The real arm through libfranka-rs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrankaConfig {
    /// Hostname or IP of the Franka Control (FCI); libfranka-rs uses port 1337.
    pub address: String,
    /// Real-time kernel policy.
    #[serde(default)]
    pub realtime: RealtimePolicy,
    /// Whether a Franka Hand is attached and driven.
    #[serde(default = "default_true")]
    pub gripper: bool,
    /// libfranka's command low-pass cutoff (Hz); 1000 disables it.
    #[serde(default = "default_cutoff")]
    pub cutoff_frequency_hz: f64,
}

fn default_true() -> bool {
    true
}

fn default_cutoff() -> f64 {
    1000.0
}

/// The wire-level fake Franka that the `fake-franka` backend starts in-process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FakeFrankaConfig {
    /// Loopback address the fake binds (the arm on TCP 1337, the Hand on 1338, as libfranka
    /// expects).
    pub bind: String,
    /// FCI protocol version the fake speaks: 5 (Panda, libfranka 0.9 and libfranka-rs 0.9) or
    /// 10 (FR3 on system ≥ 5.9, libfranka 0.18–0.21). Also spelled `protocol`.
    #[serde(alias = "protocol")]
    pub server_version: u16,
    /// Lock-step: during a motion the fake sends its next state only once the client answered
    /// the last (or 50 ms passed: then the command counts as lost), so a client descheduled on
    /// a busy, non-real-time machine slows the simulated robot down instead of breaking the
    /// 1 kHz contract. Off (the default), the fake keeps the robot's pace and a late client
    /// meets the robot's reflexes, as on a real arm.
    pub lockstep: bool,
}

impl Default for FakeFrankaConfig {
    fn default() -> Self {
        Self {
            bind: "127.0.0.1".into(),
            server_version: 5,
            lockstep: false,
        }
    }
}

/// The arm section: which backend, and each backend's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// Which backend drives the arm.
    pub backend: Backend,
    /// The FCI client of the `franka` and `fake-franka` backends.
    #[serde(default)]
    pub client: FrankaClient,
    /// Simulated arm parameters (mock, and the fake Franka's arm model).
    #[serde(default)]
    pub sim: SimArmConfig,
    /// Real arm settings; required when `backend = "franka"`.
    pub franka: Option<FrankaConfig>,
    /// Fake Franka settings.
    #[serde(default, alias = "fake")]
    pub fake_franka: FakeFrankaConfig,
}

/// What the controller does when the arm raises a reflex.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ReflexPolicy {
    /// Report the reflex and stop; the user recovers the arm by hand (Desk).
    #[default]
    Stop,
    /// Run Franka's automatic error recovery, then hold at the pose reached.
    Recover,
}

/// Reflex handling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecoveryConfig {
    /// Policy on a reflex.
    pub on_reflex: ReflexPolicy,
    /// How many automatic recoveries one run may perform before it gives up.
    pub max_recoveries: u32,
}

impl Default for RecoveryConfig {
    fn default() -> Self {
        Self {
            on_reflex: ReflexPolicy::Stop,
            max_recoveries: 3,
        }
    }
}

/// Axis-aligned box in the base frame that the TCP must never leave.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceBox {
    /// Lower corner (m, base frame).
    pub min: [f64; 3],
    /// Upper corner (m, base frame).
    pub max: [f64; 3],
}

/// How far from the base a workspace bound may lie (m): twice the Panda's 0.855 m reach.
pub const MAX_WORKSPACE_M: f64 = 2.0;

impl WorkspaceBox {
    /// Whether the point lies inside the box (boundary included).
    pub fn contains(&self, p: &[f64; 3]) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

/// Real-time thread settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    /// SCHED_FIFO priority of the control thread (1–99).
    pub priority: i32,
    /// CPU the control thread is pinned to, if any.
    pub cpu: Option<usize>,
    /// Lock all memory (`mlockall`) before the loop starts.
    pub lock_memory: bool,
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            priority: 80,
            cpu: None,
            lock_memory: true,
        }
    }
}

/// Latency profiling settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProfileConfig {
    /// Capacity of the preallocated per-cycle sample ring.
    pub ring_capacity: usize,
}

impl Default for ProfileConfig {
    fn default() -> Self {
        Self {
            ring_capacity: 1 << 16,
        }
    }
}

/// The iceoryx2 link to the sidecar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// Service names are `osil/<instance>/<topic>`: one instance per rig (or test run).
    pub instance: String,
    /// No sidecar heartbeat for this long (ms) → brake to rest and hold.
    pub heartbeat_timeout_ms: f64,
    /// Period of the controller's link thread (µs): how often it polls the sidecar's topics.
    pub poll_period_us: u64,
    /// The other host's tunnel endpoint (a Zenoh locator, `tcp/<address>:<port>`), when the
    /// controller and the sidecar run on two machines: each process then starts
    /// `osil_link_tunnel`, which bridges the link's services over iceoryx2's Zenoh tunnel.
    /// Unset: both on this host, over shared memory only.
    pub remote: Option<String>,
    /// Where this host's tunnel listens (with `remote`): a Zenoh locator.
    pub listen: String,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            instance: "default".into(),
            heartbeat_timeout_ms: 100.0,
            poll_period_us: 200,
            remote: None,
            listen: "tcp/0.0.0.0:7447".into(),
        }
    }
}

/// How ΔT corrections move the tracking target.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingConfig {
    /// Fraction of each ΔT applied (geodesically): 1.0 is the paper's full step; below 1
    /// the incremental strategy that damps overshoot and noise. A correction marked
    /// converged (the last, small residual) is always applied in full.
    pub gain: f64,
    /// Largest translation one correction may ask for (m); larger ones are rejected.
    pub max_step_m: f64,
    /// Largest rotation one correction may ask for (degrees).
    pub max_step_deg: f64,
    /// Corrections from images older than this (ms) are rejected.
    pub max_age_ms: f64,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        Self {
            gain: 0.5,
            max_step_m: 0.15,
            max_step_deg: 45.0,
            max_age_ms: 500.0,
        }
    }
}

/// How far back (ms) the controller keeps its pose history for corrections' capture times.
pub const POSE_HISTORY_MS: f64 = 2000.0;

/// The controller's whole configuration (`config/mock.toml`, `config/franka.toml`, …).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Schema version; must be [`CONFIG_VERSION`].
    pub version: u32,
    /// The arm and its backend.
    pub arm: ArmConfig,
    /// Cartesian limits the controller plans with (must not exceed the Panda's).
    pub limits: CartesianLimits,
    /// The box the TCP stays in.
    pub workspace: WorkspaceBox,
    /// Reflex handling.
    #[serde(default)]
    pub recovery: RecoveryConfig,
    /// Real-time thread settings.
    #[serde(default)]
    pub rt: RtConfig,
    /// Latency profiling.
    #[serde(default)]
    pub profile: ProfileConfig,
    /// The link to the sidecar.
    #[serde(default)]
    pub link: LinkConfig,
    /// ΔT correction tracking.
    #[serde(default)]
    pub tracking: TrackingConfig,
}

impl Validate for ControllerConfig {
    fn validate(&self) -> Result<(), FieldError> {
        if self.version != CONFIG_VERSION {
            let problem = format!(
                "unknown major version {}; this build reads {CONFIG_VERSION}",
                self.version
            );
            return Err(FieldError::new("version", problem));
        }
        self.limits
            .check_within(&PANDA_LIMITS)
            .map_err(|e| e.within("limits"))?;
        self.workspace.check().map_err(|e| e.within("workspace"))?;
        self.arm
            .check(&self.workspace)
            .map_err(|e| e.within("arm"))?;
        self.rt.check().map_err(|e| e.within("rt"))?;
        self.profile.check().map_err(|e| e.within("profile"))?;
        self.link.check().map_err(|e| e.within("link"))?;
        self.tracking.check().map_err(|e| e.within("tracking"))
    }
}

/// `Ok` when `holds`, else an error for `field` with the problem `problem` describes.
fn require(field: &str, holds: bool, problem: impl FnOnce() -> String) -> Result<(), FieldError> {
    if holds {
        Ok(())
    } else {
        Err(FieldError::new(field, problem()))
    }
}

impl WorkspaceBox {
    /// Each axis within [`MAX_WORKSPACE_M`] of the base and its minimum below its maximum.
    fn check(&self) -> Result<(), FieldError> {
        let reach = MAX_WORKSPACE_M;
        for i in 0..3 {
            let (lo, hi) = (self.min[i], self.max[i]);
            crate::field::in_range(&format!("min[{i}]"), lo, -reach, reach, " m")?;
            crate::field::in_range(&format!("max[{i}]"), hi, -reach, reach, " m")?;
            if lo >= hi {
                let problem = format!("must be below max[{i}] ({lo} vs {hi})");
                return Err(FieldError::new(format!("min[{i}]"), problem));
            }
        }
        Ok(())
    }
}

impl ArmConfig {
    /// The backend's section present, the simulated arm's settings sane and its start
    /// inside `workspace`.
    fn check(&self, workspace: &WorkspaceBox) -> Result<(), FieldError> {
        if self.backend == Backend::Franka && self.franka.is_none() {
            let problem = "backend is \"franka\" but [arm.franka] is missing";
            return Err(FieldError::new("franka", problem));
        }
        if let Some(franka) = &self.franka {
            // libfranka accepts cutoffs from 10 Hz up to 1000 Hz (off).
            crate::field::in_range(
                "cutoff_frequency_hz",
                franka.cutoff_frequency_hz,
                10.0,
                1000.0,
                " Hz",
            )
            .map_err(|e| e.within("franka"))?;
        }
        self.fake_franka
            .check()
            .map_err(|e| e.within("fake_franka"))?;
        self.sim.check(workspace).map_err(|e| e.within("sim"))
    }
}

impl FakeFrankaConfig {
    /// A protocol generation the fake speaks.
    fn check(&self) -> Result<(), FieldError> {
        let protocol = self.server_version;
        require("server_version", matches!(protocol, 5 | 10), || {
            format!("the fake Franka speaks FCI protocol 5 or 10, not {protocol}")
        })
    }
}

impl SimArmConfig {
    /// The start pose: rigid, inside the workspace, reachable by the Panda.
    fn check_initial_pose(&self, workspace: &WorkspaceBox) -> Result<(), FieldError> {
        let Ok(start) = crate::se3::isometry_from_rows(&self.initial_pose) else {
            return Err(FieldError::new("initial_pose", "is not a rigid transform"));
        };
        let p = start.translation.vector;
        if !workspace.contains(&[p.x, p.y, p.z]) {
            let problem = format!(
                "translation {:?} lies outside the workspace",
                [p.x, p.y, p.z]
            );
            return Err(FieldError::new("initial_pose", problem));
        }
        if let Err(e) = crate::kinematics::start_joints(&start) {
            let problem = format!("the Panda cannot reach it from its ready pose: {e}");
            return Err(FieldError::new("initial_pose", problem));
        }
        Ok(())
    }

    /// Lag, start pose, hand and fault probabilities within what the simulation models.
    fn check(&self, workspace: &WorkspaceBox) -> Result<(), FieldError> {
        let lag = self.measured_lag_s;
        require("measured_lag_s", (0.0..1.0).contains(&lag), || {
            format!("must be in [0, 1) s, got {lag}")
        })?;
        self.check_initial_pose(workspace)?;
        use crate::field::in_range;
        in_range(
            "gripper_max_width_m",
            self.gripper_max_width_m,
            1e-3,
            0.3,
            " m",
        )?;
        in_range(
            "gripper_max_speed_m_s",
            self.gripper_max_speed_m_s,
            1e-3,
            1.0,
            " m/s",
        )?;
        in_range(
            "gripper_width_m",
            self.gripper_width_m,
            0.0,
            self.gripper_max_width_m,
            " m",
        )?;
        let faults = &self.faults;
        for (name, probability) in [
            ("lost_cycle_probability", faults.lost_cycle_probability),
            ("late_cycle_probability", faults.late_cycle_probability),
        ] {
            require(name, (0.0..=1.0).contains(&probability), || {
                format!("must be a probability, got {probability}")
            })
            .map_err(|e| e.within("faults"))?;
        }
        // A late cycle of more than a second is a hang, not a fault to simulate.
        crate::field::count_in_range("late_cycle_us", faults.late_cycle_us as usize, 0, 1_000_000)
            .map_err(|e| e.within("faults"))?;
        if let Some(at) = faults.reflex_at_s {
            crate::field::in_range("reflex_at_s", at, 0.0, 86_400.0, " s")
                .map_err(|e| e.within("faults"))?;
        }
        if let Some(mujoco) = &self.mujoco {
            mujoco.check().map_err(|e| e.within("mujoco"))?;
        }
        Ok(())
    }
}

impl RtConfig {
    /// A SCHED_FIFO priority Linux accepts.
    fn check(&self) -> Result<(), FieldError> {
        if !(1..=99).contains(&self.priority) {
            let problem = format!("SCHED_FIFO priority must be 1–99, got {}", self.priority);
            return Err(FieldError::new("priority", problem));
        }
        Ok(())
    }
}

/// The largest profile ring (samples; 2²⁴ × 32 bytes = 512 MiB, 4.6 hours of cycles).
pub const MAX_RING_CAPACITY: usize = 1 << 24;

impl ProfileConfig {
    /// A ring that holds at least a second of cycles and at most [`MAX_RING_CAPACITY`]
    /// (the folder thread drains it continuously; a bigger ring is only memory locked away).
    fn check(&self) -> Result<(), FieldError> {
        crate::field::count_in_range("ring_capacity", self.ring_capacity, 1024, MAX_RING_CAPACITY)
    }
}

impl LinkConfig {
    /// A valid service-name instance, a watchdog and a poll period in sane ranges.
    fn check(&self) -> Result<(), FieldError> {
        crate::ipc::check_instance(&self.instance)
            .map_err(|why| FieldError::new("instance", why))?;
        let timeout = self.heartbeat_timeout_ms;
        require(
            "heartbeat_timeout_ms",
            (10.0..=5000.0).contains(&timeout),
            || format!("must be 10–5000 ms, got {timeout}"),
        )?;
        if !(20..=10_000).contains(&self.poll_period_us) {
            let problem = format!("must be 20–10000 µs, got {}", self.poll_period_us);
            return Err(FieldError::new("poll_period_us", problem));
        }
        if let Some(remote) = &self.remote {
            check_locator(remote).map_err(|why| FieldError::new("remote", why))?;
        }
        check_locator(&self.listen).map_err(|why| FieldError::new("listen", why))
    }
}

/// A Zenoh locator of a stream transport, `tcp/<host>:<port>` (the tunnel carries replays
/// and statuses, which must all arrive: a datagram transport would lose them).
pub fn check_locator(locator: &str) -> Result<(), String> {
    let Some(address) = locator.strip_prefix("tcp/") else {
        return Err(format!("must be tcp/<host>:<port>, got {locator:?}"));
    };
    let port = address
        .rsplit_once(':')
        .map(|(host, port)| (host, port.parse::<u16>()));
    match port {
        Some((host, Ok(port))) if !host.is_empty() && port > 0 => Ok(()),
        _ => Err(format!(
            "must be tcp/<host>:<port> with a port in 1–65535, got {locator:?}"
        )),
    }
}

impl TrackingConfig {
    /// A gain in (0, 1], step limits the controller can honour, an age the pose history
    /// covers.
    fn check(&self) -> Result<(), FieldError> {
        let positive_up_to = |field: &str, value: f64, max: f64, unit: &str| {
            require(field, value > 0.0 && value <= max, || {
                format!("must be in (0, {max}]{unit}, got {value}")
            })
        };
        positive_up_to("gain", self.gain, 1.0, "")?;
        positive_up_to("max_step_m", self.max_step_m, 0.5, " m")?;
        positive_up_to("max_step_deg", self.max_step_deg, 90.0, " degrees")?;
        if !(self.max_age_ms > 0.0 && self.max_age_ms < POSE_HISTORY_MS) {
            let problem = format!(
                "must be in (0, {POSE_HISTORY_MS}) ms (the pose history's span), got {}",
                self.max_age_ms
            );
            return Err(FieldError::new("max_age_ms", problem));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
version = 1
[arm]
backend = "mock"
[limits]
translation = { velocity = 0.25, acceleration = 2.0, jerk = 100.0 }
rotation = { velocity = 0.5, acceleration = 4.0, jerk = 200.0 }
[workspace]
min = [0.1, -0.6, 0.0]
max = [0.8, 0.6, 0.8]
"#;

    fn parse(text: &str) -> Result<ControllerConfig, ConfigError> {
        parse_toml(Path::new("config/test.toml"), text)
    }

    #[test]
    fn good_config_parses_with_defaults() {
        let c = parse(GOOD).unwrap();
        assert_eq!(c.arm.backend, Backend::Mock);
        assert_eq!(c.recovery.on_reflex, ReflexPolicy::Stop);
    }

    #[test]
    fn missing_field_names_file_and_field() {
        let text = GOOD.replace(", jerk = 100.0", "");
        let e = parse(&text).unwrap_err().to_string();
        assert!(
            e.starts_with("config/test.toml: field `limits.translation`"),
            "{e}"
        );
        assert!(e.contains("missing field `jerk`"), "{e}");
    }

    #[test]
    fn limit_above_the_panda_is_named() {
        let text = GOOD.replace("velocity = 0.25", "velocity = 2.0");
        let e = parse(&text).unwrap_err().to_string();
        assert!(e.contains("field `limits.translation.velocity`"), "{e}");
        assert!(e.contains("1.7"), "{e}");
    }

    #[test]
    fn a_start_the_panda_cannot_reach_and_an_unknown_protocol_are_named() {
        // Inside the workspace box, but 1 m from the shoulder: out of the Panda's reach.
        let far = "[arm.sim]\ninitial_pose = [[1.0, 0.0, 0.0, 0.8], [0.0, -1.0, 0.0, 0.6], [0.0, 0.0, -1.0, 0.05], [0.0, 0.0, 0.0, 1.0]]\n";
        let e = parse(&format!("{GOOD}{far}")).unwrap_err().to_string();
        assert!(e.contains("field `arm.sim.initial_pose`"), "{e}");
        assert!(e.contains("cannot reach"), "{e}");
        let e = parse(&format!("{GOOD}[arm.fake]\nprotocol = 7\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("field `arm.fake_franka.server_version`"), "{e}");
        let c = parse(&format!("{GOOD}[arm.fake]\nprotocol = 10\n")).unwrap();
        assert_eq!(c.arm.fake_franka.server_version, 10);
    }

    #[test]
    fn unknown_backend_is_named() {
        let text = GOOD.replace("\"mock\"", "\"ur5\"");
        let e = parse(&text).unwrap_err().to_string();
        assert!(e.contains("field `arm.backend`"), "{e}");
        assert!(e.contains("ur5"), "{e}");
    }

    #[test]
    fn unknown_field_and_version_are_rejected() {
        let e = parse(&GOOD.replace("[workspace]", "[workspace]\nmargin = 1")).unwrap_err();
        assert!(e.to_string().contains("margin"), "{e}");
        let e = parse(&GOOD.replace("version = 1", "version = 2")).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("version"));
    }

    #[test]
    fn link_and_tracking_errors_are_named() {
        let text = format!("{GOOD}[link]\ninstance = \"rig a\"\n");
        assert_eq!(
            parse(&text).unwrap_err().field.as_deref(),
            Some("link.instance")
        );
        let text = format!("{GOOD}[tracking]\ngain = 1.5\n");
        assert_eq!(
            parse(&text).unwrap_err().field.as_deref(),
            Some("tracking.gain")
        );
        let text = format!("{GOOD}[tracking]\nmax_age_ms = 5000\n");
        assert_eq!(
            parse(&text).unwrap_err().field.as_deref(),
            Some("tracking.max_age_ms")
        );
        let c = parse(GOOD).unwrap();
        assert_eq!(c.link.instance, "default");
        assert_eq!(c.tracking.gain, 0.5);
        assert_eq!(c.link.remote, None);
    }

    #[test]
    fn a_remote_link_takes_tcp_locators_only() {
        let link = |lines: &str| parse(&format!("{GOOD}[link]\n{lines}\n"));
        let c = link("remote = \"tcp/10.0.0.2:7447\"\nlisten = \"tcp/10.0.0.1:7447\"").unwrap();
        assert_eq!(c.link.remote.as_deref(), Some("tcp/10.0.0.2:7447"));
        for (lines, field) in [
            ("remote = \"udp/10.0.0.2:7447\"", "link.remote"),
            ("remote = \"tcp/10.0.0.2\"", "link.remote"),
            ("remote = \"tcp/:7447\"", "link.remote"),
            ("listen = \"tcp/0.0.0.0:99999\"", "link.listen"),
        ] {
            let e = link(lines).unwrap_err();
            assert_eq!(e.field.as_deref(), Some(field), "{lines}: {e}");
        }
    }

    #[test]
    fn franka_backend_needs_its_section() {
        let e = parse(&GOOD.replace("\"mock\"", "\"franka\"")).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("arm.franka"));
    }
}
