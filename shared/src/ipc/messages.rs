//! The payloads the two processes exchange: fixed-size, `#[repr(C)]`, plain numbers only.
//!
//! Enumerations travel as `u32` codes and are decoded with `from_code`, so a corrupt or
//! hostile peer can never place an invalid enum discriminant in our memory. Poses are
//! Franka's column-major `[f64; 16]`.

use iceoryx2::prelude::ZeroCopySend;

/// Waypoints one `command` payload carries; longer replays travel in chunks.
pub const REPLAY_CHUNK_LEN: usize = 64;

/// Most waypoints one replay may have (chunks × [`REPLAY_CHUNK_LEN`]).
pub const MAX_REPLAY_WAYPOINTS: usize = 128 * REPLAY_CHUNK_LEN;

/// Bytes of human-readable detail a `status` carries (UTF-8, zero-padded).
pub const STATUS_DETAIL_LEN: usize = 120;
/// Slots of a status's refusal counters, one per [`Reason`] code.
pub const REASON_SLOTS: usize = 16;

/// Defines a `u32`-coded enum with `code()`, `from_code()` and `name()`.
macro_rules! coded_enum {
    ($(#[$meta:meta])* $name:ident { $($(#[$vmeta:meta])* $variant:ident = $code:literal => $text:literal,)+ }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vmeta])* $variant,)+
        }

        impl $name {
            /// Every variant, in code order.
            pub const ALL: &'static [$name] = &[$($name::$variant,)+];

            /// The wire code.
            pub const fn code(self) -> u32 {
                match self { $($name::$variant => $code,)+ }
            }

            /// Decodes a wire code (None for codes this build does not know).
            pub const fn from_code(code: u32) -> Option<Self> {
                match code { $($code => Some($name::$variant),)+ _ => None }
            }

            /// A short lowercase name for logs and JSON.
            pub const fn name(self) -> &'static str {
                match self { $($name::$variant => $text,)+ }
            }
        }
    };
}

coded_enum! {
    /// What the controller is doing.
    ControllerMode {
        /// Holding still, waiting for a command.
        Idle = 0 => "idle",
        /// Moving to a commanded pose.
        Moving = 1 => "moving",
        /// Following ΔT corrections for a subtask.
        Aligning = 2 => "aligning",
        /// Replaying a subtask's demonstrated motion.
        Executing = 3 => "executing",
        /// Braking to rest after a stop command or a silent sidecar; then holding until a new command.
        Stopped = 4 => "stopped",
        /// The arm failed (reflex, lost connection); see the status reason.
        Fault = 5 => "fault",
        /// Record mode: the arm is only read while the user guides it by hand.
        Guided = 6 => "guided",
    }
}

coded_enum! {
    /// Where a subtask (or a command) stands, as the controller reports it.
    Phase {
        /// Nothing running.
        Idle = 0 => "idle",
        /// Accepting corrections.
        Aligning = 1 => "aligning",
        /// Moving or replaying.
        Executing = 2 => "executing",
        /// The command finished: the arm is at rest at its end.
        Done = 3 => "done",
        /// The command could not be carried out; see the reason.
        Fault = 4 => "fault",
    }
}

coded_enum! {
    /// Why the controller refused a correction or a command, or why it faulted.
    Reason {
        /// No problem.
        None = 0 => "none",
        /// A number in the payload is NaN or infinite.
        NonFinite = 1 => "non-finite",
        /// The rotation part is not a rotation (not orthonormal, or a reflection).
        NotRigid = 2 => "not-rigid",
        /// The correction's step exceeds the configured maximum.
        StepTooLarge = 3 => "step-too-large",
        /// The resulting target lies outside the workspace box.
        OutsideWorkspace = 4 => "outside-workspace",
        /// The image the correction came from is older than the configured age (or from the future).
        Stale = 5 => "stale",
        /// The controller is not aligning this subtask (send an `align` command first).
        NotAligning = 6 => "not-aligning",
        /// No sidecar heartbeat within the watchdog time: braked and holding.
        Watchdog = 7 => "watchdog",
        /// The arm stopped with a reflex.
        Reflex = 8 => "reflex",
        /// A replay's chunks were missing, out of order, or the replay could not be planned.
        BadReplay = 9 => "bad-replay",
        /// A command field had an unknown code or value.
        BadCommand = 10 => "bad-command",
        /// A stop command.
        StopRequested = 11 => "stop-requested",
        /// The gripper could not do what was asked.
        GripperFailed = 12 => "gripper-failed",
        /// The connection to the arm failed (or the arm reported another error).
        ArmFailed = 13 => "arm-failed",
        /// A newer command replaced this one before it finished.
        Superseded = 14 => "superseded",
    }
}

// Every reason has its counter slot in a status (checked when this compiles).
const _: () = assert!(Reason::ALL.len() <= REASON_SLOTS);

coded_enum! {
    /// What a `command` asks for.
    CommandKind {
        /// Hold the current pose (clears a stop).
        Hold = 0 => "hold",
        /// Move to `pose` and stop there.
        GoTo = 1 => "goto",
        /// Start accepting ΔT corrections for `subtask`, from the current pose.
        Align = 2 => "align",
        /// One chunk of a replay; the replay starts when its last chunk arrives.
        ReplayChunk = 3 => "replay-chunk",
        /// Move the gripper to `gripper_width_m` (grasp when `gripper_grasp` is 1).
        Gripper = 4 => "gripper",
        /// Brake to rest and hold.
        Stop = 5 => "stop",
        /// Scale the configured velocity, acceleration and jerk limits by `speed_scale` for the
        /// motions that follow (a session's `--speed-scale`; never above the config).
        SpeedScale = 6 => "speed-scale",
    }
}

/// Error bits in `robot_state`.
pub mod error_bits {
    /// The watchdog tripped since the last command.
    pub const WATCHDOG: u32 = 1 << 0;
    /// The arm reported a reflex.
    pub const REFLEX: u32 = 1 << 1;
    /// The last correction was rejected.
    pub const CORRECTION_REJECTED: u32 = 1 << 2;
    /// The last command was rejected.
    pub const COMMAND_REJECTED: u32 = 1 << 3;
    /// The trajectory generator failed at least once (the controller braked).
    pub const GENERATOR_FAILED: u32 = 1 << 4;
}

/// The controller's state, published every cycle (`robot_state`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("osil::RobotState")]
#[repr(C)]
pub struct RobotState {
    /// Cycle counter.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` time of the cycle (ns), comparable across processes on one host.
    pub time_ns: u64,
    /// The arm's own clock (s): advances by the control period per cycle, lost cycles included.
    pub arm_time_s: f64,
    /// Measured `O_T_EE`, column-major.
    pub o_t_ee: [f64; 16],
    /// Commanded `O_T_EE_c`, column-major.
    pub o_t_ee_c: [f64; 16],
    /// Gripper opening (m).
    pub gripper_width_m: f64,
    /// [`ControllerMode`] code.
    pub mode: u32,
    /// The subtask the controller is working on.
    pub subtask: u32,
    /// [`error_bits`].
    pub error_bits: u32,
    /// [`Reason`] code of the last rejected correction or command.
    pub last_rejection: u32,
    /// Sequence number of the last command the controller took.
    pub command_seq: u64,
    /// Corrections applied so far.
    pub corrections_accepted: u64,
    /// Corrections refused so far.
    pub corrections_rejected: u64,
    /// Sequence number of the last correction applied.
    pub correction_seq: u64,
    /// Time of the cycle that first commanded a pose toward that correction's target (ns).
    pub correction_applied_ns: u64,
}

impl RobotState {
    /// A state carrying only the arm's reading — cycle `seq` at `time_ns` (the arm's own
    /// clock at `arm_time_s`), measured and commanded `O_T_EE` (column-major), the gripper
    /// width, the [`ControllerMode`] code — with every command and correction counter zero:
    /// what a controller that takes no commands publishes.
    pub fn reading(
        seq: u64,
        time_ns: u64,
        arm_time_s: f64,
        o_t_ee: [f64; 16],
        o_t_ee_c: [f64; 16],
        gripper_width_m: f64,
        mode: u32,
    ) -> Self {
        Self {
            seq,
            time_ns,
            arm_time_s,
            o_t_ee,
            o_t_ee_c,
            gripper_width_m,
            mode,
            subtask: 0,
            error_bits: 0,
            last_rejection: 0,
            command_seq: 0,
            corrections_accepted: 0,
            corrections_rejected: 0,
            correction_seq: 0,
            correction_applied_ns: 0,
        }
    }
}

/// A ΔT correction from the sidecar (`correction`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("osil::Correction")]
#[repr(C)]
pub struct Correction {
    /// Sender's counter.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` capture time of the image it came from (ns).
    pub capture_time_ns: u64,
    /// `CLOCK_MONOTONIC` time it was published (ns).
    pub sent_ns: u64,
    /// The subtask it aligns.
    pub subtask: u32,
    /// 1 when the sidecar judges the alignment converged (this is the final step).
    pub converged: u32,
    /// `ΔT_ee`, column-major: the target is `T_O_ee(capture) · ΔT_ee`.
    pub delta_ee: [f64; 16],
}

/// One demonstration sample of a replay.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("osil::Waypoint")]
#[repr(C)]
pub struct Waypoint {
    /// Demo time (s).
    pub t_s: f64,
    /// Demonstrated `O_T_EE`, column-major (only the relative motions are replayed).
    pub o_t_ee: [f64; 16],
    /// Demonstrated gripper opening (m).
    pub gripper_width_m: f64,
}

impl Waypoint {
    /// The all-zero waypoint that pads a chunk.
    pub const ZERO: Waypoint = Waypoint {
        t_s: 0.0,
        o_t_ee: [0.0; 16],
        gripper_width_m: 0.0,
    };
}

/// A command from the sidecar (`command`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("osil::Command")]
#[repr(C)]
pub struct Command {
    /// Sender's counter; every chunk of one replay carries the same number.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` time it was published (ns).
    pub sent_ns: u64,
    /// The subtask it belongs to.
    pub subtask: u32,
    /// [`CommandKind`] code.
    pub kind: u32,
    /// `GoTo` target, column-major.
    pub pose: [f64; 16],
    /// `Gripper` target opening (m).
    pub gripper_width_m: f64,
    /// `Gripper`: 1 = grasp (close with force), 0 = move.
    pub gripper_grasp: u32,
    /// `ReplayChunk`: this chunk's index.
    pub chunk_index: u32,
    /// `ReplayChunk`: how many chunks the replay has.
    pub chunk_count: u32,
    /// `ReplayChunk`: valid entries in `waypoints`.
    pub waypoint_count: u32,
    /// `ReplayChunk`: the waypoints (the first `waypoint_count` are valid).
    pub waypoints: [Waypoint; REPLAY_CHUNK_LEN],
    /// The sender's session token (its heartbeats carry the same): while its command runs,
    /// the controller's watchdog trusts only heartbeats of this session.
    pub session: u32,
    /// Padding (zero).
    pub reserved: u32,
    /// `SpeedScale`: the factor in (0, 1] on the configured limits.
    pub speed_scale: f64,
}

impl Command {
    /// A command of `kind` with every other field zero (identity pose).
    pub fn new(seq: u64, subtask: u32, kind: CommandKind) -> Self {
        Self {
            seq,
            sent_ns: 0,
            subtask,
            kind: kind.code(),
            pose: crate::se3::IDENTITY_FRANKA,
            gripper_width_m: 0.0,
            gripper_grasp: 0,
            chunk_index: 0,
            chunk_count: 0,
            waypoint_count: 0,
            waypoints: [Waypoint::ZERO; REPLAY_CHUNK_LEN],
            session: 0,
            reserved: 0,
            speed_scale: 1.0,
        }
    }
}

/// Where the controller stands, published on every change (`status`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("osil::Status")]
#[repr(C)]
pub struct Status {
    /// Publisher's counter.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` time (ns).
    pub time_ns: u64,
    /// The command this is about.
    pub command_seq: u64,
    /// Its subtask.
    pub subtask: u32,
    /// [`Phase`] code.
    pub phase: u32,
    /// [`Reason`] code (faults and rejections).
    pub reason: u32,
    /// [`ControllerMode`] code.
    pub mode: u32,
    /// Corrections applied so far.
    pub corrections_accepted: u64,
    /// Corrections refused so far, per [`Reason`] code.
    pub corrections_rejected_by: [u64; REASON_SLOTS],
    /// UTF-8 detail, zero-padded.
    pub detail: [u8; STATUS_DETAIL_LEN],
}

impl Status {
    /// Total corrections refused.
    pub fn corrections_rejected(&self) -> u64 {
        self.corrections_rejected_by.iter().sum()
    }

    /// The detail text (up to the first zero byte; invalid UTF-8 is replaced).
    pub fn detail_text(&self) -> String {
        let end = self
            .detail
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(STATUS_DETAIL_LEN);
        String::from_utf8_lossy(&self.detail[..end]).into_owned()
    }

    /// Writes `text` into `detail` (cut at a character boundary to fit), without allocating.
    pub fn set_detail(&mut self, text: &str) {
        self.detail = [0; STATUS_DETAIL_LEN];
        let mut end = text.len().min(STATUS_DETAIL_LEN);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.detail[..end].copy_from_slice(&text.as_bytes()[..end]);
    }
}

/// Liveness, both ways (`heartbeat/controller`, `heartbeat/sidecar`), at ≥ 20 Hz.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("osil::Heartbeat")]
#[repr(C)]
pub struct Heartbeat {
    /// Sender's counter.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` time (ns).
    pub time_ns: u64,
    /// Sender's process id.
    pub pid: u32,
    /// The sender's session token, as its commands carry it (0 from the controller).
    pub session: u32,
    /// From the controller: the `time_ns` of the newest sidecar beat it had received (0
    /// before any) — with [`Heartbeat::echo_received_ns`], how the sidecar measures the
    /// offset between the two hosts' clocks (`host_clock`). 0 from the sidecar.
    pub echo_time_ns: u64,
    /// From the controller: when that sidecar beat arrived (its clock, ns). 0 from the
    /// sidecar.
    pub echo_received_ns: u64,
}

impl Heartbeat {
    /// This process's beat number `seq` at `time_ns`, for `session`, echoing nothing.
    pub fn new(seq: u64, time_ns: u64, session: u32) -> Self {
        Self {
            seq,
            time_ns,
            pid: std::process::id(),
            session,
            echo_time_ns: 0,
            echo_received_ns: 0,
        }
    }

    /// The beat echoing a sidecar beat sent at `time_ns` (its clock) that arrived at
    /// `received_ns` (ours); `None` echoes nothing.
    pub fn echoing(self, echo: Option<(u64, u64)>) -> Self {
        let (echo_time_ns, echo_received_ns) = echo.unwrap_or((0, 0));
        Self {
            echo_time_ns,
            echo_received_ns,
            ..self
        }
    }
}

/// Virtual time (`sim/clock`, sidecar → controller): a controller on the virtual clock may
/// run its cycles up to `until_ns`. The controller takes every command and correction sent
/// before a grant ahead of the cycles it grants, so a simulated session is deterministic.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("osil::ClockGrant")]
#[repr(C)]
pub struct ClockGrant {
    /// Sender's counter.
    pub seq: u64,
    /// Virtual time (ns) up to which cycles may run.
    pub until_ns: u64,
}

/// Joint positions and velocities a [`WorldSnapshot`] carries at most.
pub const WORLD_STATE_LEN: usize = 64;

/// The MuJoCo world's state after a physics cycle (`sim/world`, controller → sidecar, in
/// simulation only): everything the world's physics moved, so the sidecar's copy of the model
/// renders and judges the same scene the robot pushes against.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("osil::WorldSnapshot")]
#[repr(C)]
pub struct WorldSnapshot {
    /// Sender's counter.
    pub seq: u64,
    /// The arm's clock (s) at the end of the cycle: the robot state of the same `arm_time_s`
    /// shows the arm as this snapshot does.
    pub arm_time_s: f64,
    /// Valid entries of `qpos`.
    pub nq: u32,
    /// Valid entries of `qvel`.
    pub nv: u32,
    /// MuJoCo's `qpos` (the first `nq`).
    pub qpos: [f64; WORLD_STATE_LEN],
    /// MuJoCo's `qvel` (the first `nv`).
    pub qvel: [f64; WORLD_STATE_LEN],
    /// The smudge's cells wiped away so far (bit k: cell k).
    pub erased: u64,
}

/// A transport-benchmark probe (`echo/ping` out, `echo/pong` back).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("osil::Probe")]
#[repr(C)]
pub struct Probe {
    /// Probe number.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` time the ping was sent (ns).
    pub sent_ns: u64,
    /// `CLOCK_MONOTONIC` time the echo port received it (ns; 0 in the ping).
    pub echoed_ns: u64,
}
