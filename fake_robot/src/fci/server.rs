//! The fake Franka's server: a TCP thread answering requests and a 1 kHz UDP thread that
//! streams the state, applies the client's commands to the simulated arm and measures the
//! wire-level round trip from each state sent to its command received.

use std::io::{ErrorKind, Write};
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam::queue::ArrayQueue;
use nalgebra::Isometry3;
use osil_shared::config::{FakeFrankaConfig, SimArmConfig};
use osil_shared::se3::{isometry_from_franka, isometry_to_franka};

use super::protocol::{MoveStatus, Protocol, Request};
use super::tcp::{self, CONNECT_TIMEOUT};
use super::wire::{
    self, command, robot_mode, CommandHeader, RobotCommandWire, RobotStateWire, StatusResponse,
    HEADER_SIZE,
};
use osil_shared::clock::now_ns;
use osil_shared::reflex::Reflex;

use crate::hand::SimGripper;
use crate::panda::{MotionCommand, SimPanda};

const PERIOD_NS: u64 = 1_000_000;
/// The 1 kHz beat's SCHED_FIFO priority, above a client controller's (80 by default).
const BEAT_PRIORITY: i32 = 90;
/// Lock-step: how long the fake waits for the client's answer before it counts it lost.
const LOCKSTEP_WAIT_NS: u64 = 50_000_000;
/// Round-trip samples kept until someone reads them.
const ROUND_TRIP_CAPACITY: usize = 1 << 17;
/// Send times remembered per message id (a command older than this is not timed).
const SENT_RING: usize = 256;

/// Counters of a fake Franka's run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FakeFrankaStats {
    /// States sent.
    pub states_sent: u64,
    /// States deliberately dropped (fault injection).
    pub states_dropped: u64,
    /// Commands received.
    pub commands_received: u64,
    /// Motions started.
    pub motions: u64,
    /// Reflexes raised.
    pub reflexes: u64,
    /// Automatic recoveries served.
    pub recoveries: u64,
    /// Lock-step only: states held back past their 1 ms because the client had not yet
    /// answered the last one.
    pub held_for_client: u64,
    /// Lock-step only: commands not received within the wait (counted lost by the arm).
    pub lockstep_timeouts: u64,
}

struct Shared {
    sim: SimPanda,
    /// The generation the fake speaks (a client of another is refused at Connect).
    protocol: Protocol,
    client_udp: Option<SocketAddr>,
    /// The client that connected and owns the arm: its stream and its number.
    owner: Option<(u64, TcpStream)>,
    state: RobotStateWire,
    move_command_id: Option<u32>,
    latest_command: Option<RobotCommandWire>,
    /// The newest message id a command answered.
    answered_id: u64,
    /// The message id when the running motion started: a client answers the states only once
    /// it sees its motion running (libfranka reads the first ones without answering).
    motion_started_id: u64,
    lockstep: bool,
    sent_at: [u64; SENT_RING],
    stats: FakeFrankaStats,
}

impl Shared {
    /// A robot idle at rest, no client yet.
    fn at_rest(sim: SimPanda, protocol: Protocol, lockstep: bool) -> Self {
        let state = RobotStateWire::idle_at(
            isometry_to_franka(&sim.measured()),
            isometry_to_franka(&sim.flange_to_tcp()),
        );
        let mut shared = Self {
            sim,
            protocol,
            client_udp: None,
            owner: None,
            state,
            move_command_id: None,
            latest_command: None,
            answered_id: 0,
            motion_started_id: 0,
            lockstep,
            sent_at: [0; SENT_RING],
            stats: FakeFrankaStats::default(),
        };
        report_arm(&mut shared);
        shared
    }

    /// Sends `response` to the owning client (whose request, or whose motion, it answers).
    fn respond<T: serde::Serialize>(&mut self, response: &T) {
        if let Some((_, tcp)) = self.owner.as_mut() {
            let _ = tcp.write_all(&wire::encode(response));
        }
    }

    fn status_response(&mut self, command: u32, command_id: u32, status: u8) {
        let header = CommandHeader {
            command,
            command_id,
            size: (HEADER_SIZE + 1) as u32,
        };
        self.respond(&StatusResponse { header, status });
    }

    /// Ends the motion, however it ends (finished, stopped, a reflex, the client gone): its
    /// status to the client, and neither its motion generator nor its controller reported
    /// running any more (a client takes a running controller for a motion not yet over).
    fn finish_move(&mut self, status: MoveStatus) {
        if let Some(id) = self.move_command_id.take() {
            let status = self.protocol.move_status(status);
            self.status_response(command::MOVE, id, status);
        }
        self.state.motion_generator_mode = wire::MOTION_GENERATOR_IDLE;
        self.state.controller_mode = wire::CONTROLLER_JOINT_IMPEDANCE;
    }

    fn raise_reflex(&mut self, reflex: Reflex) {
        let p = self.sim.measured().translation.vector;
        tracing::warn!(
            "fake Franka: reflex {} at [{:.4}, {:.4}, {:.4}] m, q = {:.3?}",
            reflex.name(),
            p.x,
            p.y,
            p.z,
            self.sim.joints().q
        );
        self.stats.reflexes += 1;
        self.state.robot_mode = robot_mode::REFLEX;
        self.state.errors = wire::ErrorFlags::default();
        self.state.errors.set(reflex.wire_index());
        self.finish_move(MoveStatus::ReflexAborted);
    }

    /// Starts the motion `body` asks for, or says why not.
    fn start_move(&mut self, body: &[u8], id: u32) -> MoveStatus {
        let request = match self.protocol.decode_move(body) {
            Ok(request) => request,
            Err(refused) => return refused,
        };
        // No dynamics are simulated: an external (torque) controller is refused, as the robot
        // refuses a motion it cannot run now, and nothing of it is left running.
        if request.controller_mode == wire::CONTROLLER_EXTERNAL
            || self.move_command_id.is_some()
            || self.sim.begin_motion().is_err()
        {
            return MoveStatus::CommandNotPossible;
        }
        self.stats.motions += 1;
        self.move_command_id = Some(id);
        self.motion_started_id = self.state.message_id;
        self.latest_command = None;
        self.state.robot_mode = robot_mode::MOVE;
        self.state.motion_generator_mode = (request.motion_generator_mode + 1) as u8;
        self.state.controller_mode = request.controller_mode as u8;
        MoveStatus::MotionStarted
    }
}

/// A running fake Franka; dropping it stops the server.
pub struct FakeFranka {
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    round_trips: Arc<ArrayQueue<u64>>,
    address: String,
    hand: Arc<SimGripper>,
}

fn lock(shared: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    shared.lock().unwrap_or_else(|p| p.into_inner())
}

impl FakeFranka {
    /// Starts a fake on `bind_ip` (the arm on TCP port 1337 and the Hand on 1338, as libfranka
    /// expects; use a distinct loopback address such as 127.0.0.7 per instance to run several
    /// at once).
    pub fn start(bind_ip: &str, server_version: u16, sim: &SimArmConfig) -> std::io::Result<Self> {
        let config = FakeFrankaConfig {
            bind: bind_ip.into(),
            server_version,
            ..FakeFrankaConfig::default()
        };
        Self::start_with(&config, sim)
    }

    /// Starts a fake as `config` says (address, protocol version, pacing).
    pub fn start_with(config: &FakeFrankaConfig, sim: &SimArmConfig) -> std::io::Result<Self> {
        Self::serving(config, SimPanda::with_joints(sim))
    }

    /// Starts a fake as `config` says around `sim`, a simulated Panda with its joints (its
    /// own lag, or a physics plant under them).
    pub fn serving(config: &FakeFrankaConfig, sim: SimPanda) -> std::io::Result<Self> {
        let bind_ip = config.bind.as_str();
        let protocol = Protocol::from_version(config.server_version).ok_or_else(|| {
            std::io::Error::new(
                ErrorKind::InvalidInput,
                format!(
                    "protocol {}: the fake speaks 5 (libfranka 0.9) and 10 (libfranka 0.18–0.21)",
                    config.server_version
                ),
            )
        })?;
        let ip: IpAddr = bind_ip.parse().map_err(|e| {
            std::io::Error::new(
                ErrorKind::InvalidInput,
                format!("bind address {bind_ip}: {e}"),
            )
        })?;
        let listener = TcpListener::bind(SocketAddr::new(ip, wire::COMMAND_PORT))?;
        listener.set_nonblocking(true)?;
        let udp = UdpSocket::bind(SocketAddr::new(ip, 0))?;
        let sim_gripper = sim.gripper();
        let shared = Arc::new(Mutex::new(Shared::at_rest(sim, protocol, config.lockstep)));
        let stop = Arc::new(AtomicBool::new(false));
        let hand_thread = super::gripper_server::start(ip, sim_gripper.clone(), stop.clone())?;
        let round_trips = Arc::new(ArrayQueue::new(ROUND_TRIP_CAPACITY));
        let tcp_thread = {
            let (shared, stop) = (shared.clone(), stop.clone());
            std::thread::Builder::new()
                .name("fake-franka-tcp".into())
                .spawn(move || {
                    let serve = {
                        let (shared, stop) = (shared.clone(), stop.clone());
                        move |stream, peer, id| serve_client(stream, peer, id, &shared, &stop)
                    };
                    tcp::accept_clients(listener, "fake-franka-client", &stop, serve)
                })?
        };
        let udp_thread = {
            let (shared, stop, rt) = (shared.clone(), stop.clone(), round_trips.clone());
            std::thread::Builder::new()
                .name("fake-franka-udp".into())
                .spawn(move || stream_udp(udp, &shared, &stop, &rt))?
        };
        Ok(Self {
            shared,
            stop,
            threads: vec![tcp_thread, udp_thread, hand_thread],
            round_trips,
            address: bind_ip.to_string(),
            hand: sim_gripper,
        })
    }

    /// The address libfranka-rs should connect to.
    pub fn address(&self) -> &str {
        &self.address
    }

    /// The simulated arm's measured pose.
    pub fn pose(&self) -> Isometry3<f64> {
        lock(&self.shared).sim.measured()
    }

    /// The simulated Hand's fingers (to place an object between them).
    pub fn hand(&self) -> &SimGripper {
        &self.hand
    }

    /// The robot mode the fake reports (see [`wire::robot_mode`]).
    pub fn robot_mode(&self) -> u8 {
        lock(&self.shared).state.robot_mode
    }

    /// Counters so far.
    pub fn stats(&self) -> FakeFrankaStats {
        lock(&self.shared).stats
    }

    /// Takes the state → command round trips (ns) measured since the last call.
    pub fn drain_round_trips(&self) -> Vec<u64> {
        std::iter::from_fn(|| self.round_trips.pop()).collect()
    }
}

impl Drop for FakeFranka {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// One connection: it must begin with a CONNECT (within [`CONNECT_TIMEOUT`]) while no other
/// client owns the arm; then its requests are served until it leaves. Anything else — another
/// request first, a second owner, an oversized or cut-off request — closes it.
fn read_request(
    stream: &mut TcpStream,
    stop: &AtomicBool,
    deadline: Option<Instant>,
) -> Option<(CommandHeader, Vec<u8>)> {
    let size_of = |h: &[u8]| wire::decode::<CommandHeader>(h).map(|h| h.size as usize);
    let (header, body) = tcp::read_request(stream, HEADER_SIZE, size_of, stop, deadline)?;
    Some((wire::decode(&header)?, body))
}

fn serve_client(
    mut stream: TcpStream,
    peer: SocketAddr,
    id: u64,
    shared: &Mutex<Shared>,
    stop: &AtomicBool,
) {
    tcp::configure(&stream, Duration::from_millis(50));
    let Some((header, body)) =
        read_request(&mut stream, stop, Some(Instant::now() + CONNECT_TIMEOUT))
    else {
        return;
    };
    if header.command != command::CONNECT || !connect(&header, &body, &stream, peer, id, shared) {
        return;
    }
    while let Some((header, body)) = read_request(&mut stream, stop, None) {
        if header.command == command::CONNECT {
            break;
        }
        handle_request(&header, &body, &mut lock(shared));
    }
    let mut s = lock(shared);
    // The client is gone: nothing to answer, and no motion or controller of its left running.
    s.owner = None;
    s.client_udp = None;
    if s.sim.in_motion() {
        s.sim.end_motion();
        s.finish_move(MoveStatus::Preempted);
        s.state.robot_mode = robot_mode::IDLE;
    }
}

/// Answers a CONNECT; whether the client now owns the arm (a compatible version, and no
/// other owner: a second client's CONNECT gets no answer and its connection is closed).
fn connect(
    header: &CommandHeader,
    body: &[u8],
    stream: &TcpStream,
    peer: SocketAddr,
    id: u64,
    shared: &Mutex<Shared>,
) -> bool {
    let Some(req) = wire::decode::<wire::ConnectRequest>(body) else {
        return false;
    };
    let mut s = lock(shared);
    if s.owner.is_some() {
        return false;
    }
    let Ok(own) = stream.try_clone() else {
        return false;
    };
    let compatible = req.version == s.protocol.version();
    let version = s.protocol.version();
    s.owner = Some((id, own));
    s.respond(&wire::ConnectResponse {
        header: CommandHeader {
            command: command::CONNECT,
            command_id: header.command_id,
            size: (HEADER_SIZE + 3) as u32,
        },
        status: u8::from(!compatible),
        version,
    });
    if compatible {
        // The state goes to the connected peer's address only, at the port it asked for.
        s.client_udp = Some(SocketAddr::new(peer.ip(), req.udp_port));
    } else {
        s.owner = None;
    }
    compatible
}

/// The FR3's URDF, as a protocol-10 robot serves it (see `fake_robot/data/README.md`).
const FR3_URDF: &str = include_str!("../../data/fr3.urdf");

// Long because it is the protocol's dispatch: one arm per FCI request (move, stop, recovery, the
// limit box, the model, the setters), each short, in the order libfranka's `command` module lists
// them.
fn handle_request(header: &CommandHeader, body: &[u8], s: &mut Shared) {
    let (cmd, id) = (header.command, header.command_id);
    match s.protocol.request(cmd) {
        Request::Move => {
            let status = s.start_move(body, id);
            let status = s.protocol.move_status(status);
            s.status_response(cmd, id, status);
        }
        Request::StopMove => {
            s.sim.end_motion();
            s.finish_move(MoveStatus::Preempted);
            // A stop does not clear a reflex: that takes error recovery.
            if s.sim.reflex().is_none() {
                s.state.robot_mode = robot_mode::IDLE;
            }
            s.status_response(cmd, id, 0);
        }
        Request::AutomaticErrorRecovery => {
            s.sim.recover();
            s.stats.recoveries += 1;
            s.state.errors = wire::ErrorFlags::default();
            s.state.robot_mode = robot_mode::IDLE;
            s.status_response(cmd, id, 0);
        }
        Request::GetCartesianLimit => {
            let header = CommandHeader {
                command: cmd,
                command_id: id,
                size: (HEADER_SIZE + 1 + 24 + 128 + 1) as u32,
            };
            s.respond(&wire::CartesianLimitResponse {
                header,
                status: 0,
                object_world_size: [0.0; 3],
                object_frame: [0.0; 16],
                object_activation: false,
            });
        }
        // The library is the robot's compiled model for the client's machine: refused, in the
        // robot's words (libfranka: "Server reports error when loading model library").
        Request::LoadModelLibrary => s.status_response(cmd, id, 1),
        // The header, the status, the URDF's bytes (no length, no terminator).
        Request::GetRobotModel => {
            let header = CommandHeader {
                command: cmd,
                command_id: id,
                size: (HEADER_SIZE + 1 + FR3_URDF.len()) as u32,
            };
            let mut bytes = wire::encode(&StatusResponse { header, status: 0 });
            bytes.extend_from_slice(FR3_URDF.as_bytes());
            if let Some((_, tcp)) = s.owner.as_mut() {
                let _ = tcp.write_all(&bytes);
            }
        }
        Request::Setter => s.status_response(cmd, id, 0),
        // Connect is answered before this dispatch; a number the protocol lacks is refused
        // as a setter would refuse it ("command not possible").
        Request::Connect | Request::Unknown => s.status_response(cmd, id, 1),
    }
}

fn stream_udp(
    udp: UdpSocket,
    shared: &Mutex<Shared>,
    stop: &AtomicBool,
    round_trips: &ArrayQueue<u64>,
) {
    let _ = udp.set_nonblocking(true);
    // The robot's controller is never late: where the machine grants SCHED_FIFO, so is the
    // fake's beat (elsewhere it runs as it can, and says nothing).
    let _ = osil_shared::sched::set_fifo(BEAT_PRIORITY);
    let mut deadline = now_ns() + PERIOD_NS;
    // Lock-step: the state a motion's client has yet to answer, and when to stop waiting.
    let mut awaiting: Option<(u64, u64)> = None;
    while !stop.load(Ordering::Acquire) {
        receive_until_due(&udp, shared, round_trips, deadline, awaiting);
        // A fake that was descheduled resumes its 1 kHz beat from now instead of sending the
        // missed states back to back: a burst would leave the client no time to answer and
        // charge the fake's lateness to it as lost commands. The real robot is never late.
        deadline += PERIOD_NS;
        if now_ns() > deadline {
            deadline = now_ns() + PERIOD_NS;
        }
        // The robot's time runs whether or not a client listens (the Hand's fingers move with
        // it, for a gripper client alone too).
        let mut s = lock(shared);
        step_arm(&mut s);
        s.state.message_id += 1;
        awaiting = s
            .client_udp
            .and_then(|client| send_state(&mut s, &udp, client));
    }
}

/// Between two states: takes the client's commands as they arrive, timestamped on arrival,
/// until the next state is due at `deadline` — in lock-step, not before the state `awaiting`
/// names was answered or its wait ran out. Whatever is already queued is read even when this
/// thread comes late, so a command the client sent in time is never counted lost for the
/// fake's own delay.
fn receive_until_due(
    udp: &UdpSocket,
    shared: &Mutex<Shared>,
    round_trips: &ArrayQueue<u64>,
    deadline: u64,
    awaiting: Option<(u64, u64)>,
) {
    let mut buf = [0u8; 2048];
    let mut held = false;
    loop {
        while let Ok((n, _)) = udp.recv_from(&mut buf) {
            take_command(&buf[..n], now_ns(), shared, round_trips);
        }
        let now = now_ns();
        let until = match awaiting {
            Some((id, give_up)) if lock(shared).answered_id < id => {
                if now >= give_up {
                    lock(shared).stats.lockstep_timeouts += 1;
                    deadline
                } else {
                    held |= now >= deadline;
                    give_up.max(deadline)
                }
            }
            _ => deadline,
        };
        if now >= until {
            break;
        }
        // ppoll sleeps on a high-resolution timer (SO_RCVTIMEO would round to jiffies).
        wait_readable(udp, (if now < deadline { deadline } else { until }) - now);
    }
    if held {
        lock(shared).stats.held_for_client += 1;
    }
}

/// Sends the state to `client`, unless fault injection drops it; in lock-step during a motion
/// the client answers, the state to wait on and when to give up.
fn send_state(s: &mut Shared, udp: &UdpSocket, client: SocketAddr) -> Option<(u64, u64)> {
    let id = s.state.message_id;
    if s.sim.faults().lose_cycle() {
        s.stats.states_dropped += 1;
        return None;
    }
    // Stamp before sending: on loopback the client may answer before send_to returns.
    let bytes = s.protocol.encode_state(&s.state);
    s.sent_at[id as usize % SENT_RING] = now_ns();
    udp.send_to(&bytes, client).ok()?;
    s.stats.states_sent += 1;
    let answering = s.move_command_id.is_some() && s.answered_id > s.motion_started_id;
    (s.lockstep && answering).then(|| (id, now_ns() + LOCKSTEP_WAIT_NS))
}

/// Records one datagram from the client: its round trip, and the command if it is the newest.
fn take_command(
    datagram: &[u8],
    arrived: u64,
    shared: &Mutex<Shared>,
    round_trips: &ArrayQueue<u64>,
) {
    let mut s = lock(shared);
    let Some(cmd) = s.protocol.decode_command(datagram) else {
        return;
    };
    s.stats.commands_received += 1;
    let sent = s.sent_at[(cmd.message_id as usize) % SENT_RING];
    if sent != 0 && cmd.message_id + SENT_RING as u64 > s.state.message_id {
        let _ = round_trips.push(arrived.saturating_sub(sent));
    }
    s.answered_id = s.answered_id.max(cmd.message_id);
    if s.latest_command
        .is_none_or(|c| cmd.message_id > c.message_id)
    {
        s.latest_command = Some(cmd);
    }
}

/// Waits up to `timeout_ns` for `udp` to become readable (or a signal).
fn wait_readable(udp: &UdpSocket, timeout_ns: u64) {
    use std::os::fd::AsRawFd;
    let mut fds = libc::pollfd {
        fd: udp.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: one valid pollfd, a valid timespec, no signal mask.
    unsafe { libc::ppoll(&mut fds, 1, &ts, std::ptr::null()) };
}

/// The cycle's command as the running motion generator reads it (`motion_generator_mode` as
/// the state reports it: 1 joint position, 2 joint velocity, 3 Cartesian pose, 4 Cartesian
/// velocity); a pose that is no rigid transform is the robot's invalid-frame reflex.
fn motion_command(mode: u8, wire: &wire::MotionCommandWire) -> Result<MotionCommand, Reflex> {
    let elbow = wire.valid_elbow.then_some(wire.elbow_c[0]);
    Ok(match mode {
        1 => MotionCommand::JointPosition(wire.q_c),
        2 => MotionCommand::JointVelocity(wire.dq_c),
        4 => MotionCommand::CartesianVelocity(wire.O_dP_EE_c, elbow),
        _ => {
            let pose = isometry_from_franka(&wire.O_T_EE_c)
                .map_err(|_| Reflex::CartesianPositionMotionGeneratorInvalidFrame)?;
            MotionCommand::CartesianPose(pose, elbow)
        }
    })
}

/// One millisecond of the arm with the newest command not yet applied.
fn step_arm(s: &mut Shared) {
    let moving = s.move_command_id.is_some() && s.sim.in_motion();
    let command = s.latest_command.take().filter(|_| moving);
    let mode = s.state.motion_generator_mode;
    let decoded = command.map(|c| (motion_command(mode, &c.motion), c));
    let ticked = match decoded {
        Some((Err(reflex), _)) => {
            s.sim.end_motion();
            Err(reflex)
        }
        Some((Ok(command), c)) => s
            .sim
            .tick_stamped(Some((command, c.message_id)))
            .map(|()| c.motion.motion_generation_finished),
        None => s.sim.tick_stamped(None).map(|()| false),
    };
    match ticked {
        Err(reflex) => s.raise_reflex(reflex),
        Ok(true) => {
            s.sim.end_motion();
            s.finish_move(MoveStatus::Success);
            s.state.robot_mode = robot_mode::IDLE;
        }
        Ok(false) => {}
    }
    report_arm(s);
}

/// The simulated arm's state into the streamed state, in the robot's terms.
fn report_arm(s: &mut Shared) {
    s.state.O_T_EE = isometry_to_franka(&s.sim.measured());
    s.state.O_T_EE_c = isometry_to_franka(&s.sim.commanded());
    s.state.O_T_EE_d = s.state.O_T_EE_c;
    // As the robot reports them: the twist of the commanded poses and its rate of change
    // (libfranka's rate limiter starts each cycle from these).
    let (twist, rate) = s.sim.commanded_twist();
    s.state.O_dP_EE_c = twist;
    s.state.O_ddP_EE_c = rate;
    s.state.O_dP_EE_d = twist;
    let joints = s.sim.joints();
    s.state.q = joints.q;
    s.state.q_d = joints.q_d;
    s.state.dq = joints.dq;
    s.state.dq_d = joints.dq_d;
    s.state.ddq_d = joints.ddq_d;
    // Link and motor side are one here (no joint elasticity simulated).
    s.state.theta = joints.q;
    s.state.dtheta = joints.dq;
    // The elbow: joint 3's angle and the sign of joint 4's.
    let elbow = |q: &[f64; 7]| [q[2], q[3].signum()];
    s.state.elbow = elbow(&joints.q);
    s.state.elbow_d = elbow(&joints.q_d);
    s.state.elbow_c = s.state.elbow_d;
    // Under a physics plant the joints feel contact: the torques and the external wrench
    // are the plant's (zero otherwise, as nothing pushes back).
    if let Some(r) = s.sim.plant_reading().copied() {
        s.state.tau_J = r.tau_j;
        s.state.tau_J_d = r.tau_j;
        s.state.tau_ext_hat_filtered = r.tau_ext;
        s.state.O_F_ext_hat_K = r.wrench_ext;
    }
}
