//! The fake Franka's server: a TCP thread answering requests and a 1 kHz UDP thread that
//! streams the state, applies the client's commands to the simulated arm and measures the
//! wire-level round trip from each state sent to its command received.

use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam::queue::ArrayQueue;
use nalgebra::Isometry3;
use osil_shared::config::SimArmConfig;
use osil_shared::se3::{isometry_from_franka, isometry_to_franka};

use super::wire::{
    self, command, move_status, robot_mode, CommandHeader, RobotCommandWire, RobotStateWire,
    StatusResponse, HEADER_SIZE,
};
use osil_shared::clock::now_ns;
use osil_shared::reflex::Reflex;

use crate::panda::SimPanda;

const PERIOD_NS: u64 = 1_000_000;
/// The 1 kHz beat's SCHED_FIFO priority, above a client controller's (80 by default).
const BEAT_PRIORITY: i32 = 90;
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
}

struct Shared {
    sim: SimPanda,
    server_version: u16,
    client_udp: Option<SocketAddr>,
    /// The client that connected and owns the arm: its stream and its number.
    owner: Option<(u64, TcpStream)>,
    state: RobotStateWire,
    move_command_id: Option<u32>,
    latest_command: Option<RobotCommandWire>,
    sent_at: [u64; SENT_RING],
    stats: FakeFrankaStats,
}

impl Shared {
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
    fn finish_move(&mut self, status: u8) {
        if let Some(id) = self.move_command_id.take() {
            self.status_response(command::MOVE, id, status);
        }
        self.state.motion_generator_mode = wire::MOTION_GENERATOR_IDLE;
        self.state.controller_mode = wire::CONTROLLER_JOINT_IMPEDANCE;
    }

    fn raise_reflex(&mut self, reflex: Reflex) {
        self.stats.reflexes += 1;
        self.state.robot_mode = robot_mode::REFLEX;
        self.state.errors = wire::ErrorFlags::default();
        self.state.errors.set(reflex.wire_index());
        self.finish_move(move_status::REFLEX_ABORTED);
    }
}

/// A running fake Franka; dropping it stops the server.
pub struct FakeFranka {
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    round_trips: Arc<ArrayQueue<u64>>,
    address: String,
}

fn lock(shared: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    shared.lock().unwrap_or_else(|p| p.into_inner())
}

impl FakeFranka {
    /// Starts a fake on `bind_ip` (TCP port 1337, as libfranka-rs expects; use a distinct
    /// loopback address such as 127.0.0.7 per instance to run several at once).
    pub fn start(bind_ip: &str, server_version: u16, sim: &SimArmConfig) -> std::io::Result<Self> {
        let ip: IpAddr = bind_ip.parse().map_err(|e| {
            std::io::Error::new(
                ErrorKind::InvalidInput,
                format!("bind address {bind_ip}: {e}"),
            )
        })?;
        let listener = TcpListener::bind(SocketAddr::new(ip, wire::COMMAND_PORT))?;
        listener.set_nonblocking(true)?;
        let udp = UdpSocket::bind(SocketAddr::new(ip, 0))?;
        let sim = SimPanda::new(sim);
        let state = RobotStateWire::idle_at(isometry_to_franka(&sim.measured()));
        let shared = Arc::new(Mutex::new(Shared {
            sim,
            server_version,
            client_udp: None,
            owner: None,
            state,
            move_command_id: None,
            latest_command: None,
            sent_at: [0; SENT_RING],
            stats: FakeFrankaStats::default(),
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let round_trips = Arc::new(ArrayQueue::new(ROUND_TRIP_CAPACITY));
        let tcp_thread = {
            let (shared, stop) = (shared.clone(), stop.clone());
            std::thread::Builder::new()
                .name("fake-franka-tcp".into())
                .spawn(move || serve_tcp(listener, &shared, &stop))?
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
            threads: vec![tcp_thread, udp_thread],
            round_trips,
            address: bind_ip.to_string(),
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

/// Longest request the fake reads (bytes); libfranka's longest is a few hundred. A header
/// claiming more is a protocol violation: the connection is closed, nothing is allocated.
pub const MAX_REQUEST_BYTES: usize = 4096;
/// A new connection must send its CONNECT within this time, or it is closed.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);
/// Connections served at once; more are closed on accept.
pub const MAX_CLIENTS: usize = 8;
/// A client that does not take a response within this time is dropped.
const WRITE_TIMEOUT: Duration = Duration::from_secs(1);

/// Accepts clients and serves each on its own thread, so that no client (an idle one, a
/// slow one, a hostile one) keeps another from being served.
fn serve_tcp(listener: TcpListener, shared: &Arc<Mutex<Shared>>, stop: &Arc<AtomicBool>) {
    let mut clients: Vec<JoinHandle<()>> = Vec::new();
    let mut next_id = 0u64;
    while !stop.load(Ordering::Acquire) {
        clients.retain(|c| !c.is_finished());
        match listener.accept() {
            Ok((stream, peer)) if clients.len() < MAX_CLIENTS => {
                next_id += 1;
                let (id, shared, stop) = (next_id, shared.clone(), stop.clone());
                let spawned = std::thread::Builder::new()
                    .name(format!("fake-franka-client-{id}"))
                    .spawn(move || serve_client(stream, peer, id, &shared, &stop));
                if let Ok(handle) = spawned {
                    clients.push(handle);
                }
            }
            // Full: the connection is closed as it is dropped.
            Ok(_) => {}
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    for client in clients {
        let _ = client.join();
    }
}

/// Reads exactly `buf.len()` bytes, giving up when the server stops, the peer leaves, or
/// `deadline` passes.
fn read_full(
    stream: &mut TcpStream,
    buf: &mut [u8],
    stop: &AtomicBool,
    deadline: Option<Instant>,
) -> bool {
    let mut filled = 0;
    while filled < buf.len() {
        if stop.load(Ordering::Acquire) || deadline.is_some_and(|d| Instant::now() > d) {
            return false;
        }
        match stream.read(&mut buf[filled..]) {
            Ok(0) => return false,
            Ok(n) => filled += n,
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) => {}
            Err(_) => return false,
        }
    }
    true
}

/// Reads one request (header and body), if the peer sends a whole one of a size the
/// protocol allows before `deadline`.
fn read_request(
    stream: &mut TcpStream,
    stop: &AtomicBool,
    deadline: Option<Instant>,
) -> Option<(CommandHeader, Vec<u8>)> {
    let mut header_bytes = [0u8; HEADER_SIZE];
    if !read_full(stream, &mut header_bytes, stop, deadline) {
        return None;
    }
    let header = wire::decode::<CommandHeader>(&header_bytes)?;
    let size = header.size as usize;
    if !(HEADER_SIZE..=MAX_REQUEST_BYTES).contains(&size) {
        return None;
    }
    let mut body = vec![0u8; size - HEADER_SIZE];
    read_full(stream, &mut body, stop, deadline).then_some((header, body))
}

/// One connection: it must begin with a CONNECT (within [`CONNECT_TIMEOUT`]) while no other
/// client owns the arm; then its requests are served until it leaves. Anything else — another
/// request first, a second owner, an oversized or cut-off request — closes it.
fn serve_client(
    mut stream: TcpStream,
    peer: SocketAddr,
    id: u64,
    shared: &Mutex<Shared>,
    stop: &AtomicBool,
) {
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
    let _ = stream.set_write_timeout(Some(WRITE_TIMEOUT));
    let _ = stream.set_nodelay(true);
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
        s.finish_move(move_status::PREEMPTED);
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
    let compatible = req.version == s.server_version;
    let version = s.server_version;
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

// Long because it is the protocol's dispatch: one arm per FCI request libfranka-rs sends (connect,
// move, stop, recovery, the setters), each short, in the order libfranka's `command` module lists
// them.
fn handle_request(header: &CommandHeader, body: &[u8], s: &mut Shared) {
    let (cmd, id) = (header.command, header.command_id);
    match cmd {
        command::MOVE => {
            let Some(req) = wire::decode::<wire::MoveRequest>(body) else {
                s.status_response(cmd, id, move_status::INVALID_ARGUMENT_REJECTED);
                return;
            };
            // The modes libfranka-rs 0.9 can send: controller 0–2, motion generator 0–3.
            let deviations = req
                .maximum_path_deviation
                .iter()
                .chain(&req.maximum_goal_deviation);
            if req.controller_mode > 2
                || req.motion_generator_mode > 3
                || !deviations.into_iter().all(|d| d.is_finite() && *d >= 0.0)
            {
                s.status_response(cmd, id, move_status::INVALID_ARGUMENT_REJECTED);
                return;
            }
            if s.sim.begin_motion().is_err() || s.move_command_id.is_some() {
                s.status_response(cmd, id, move_status::COMMAND_NOT_POSSIBLE_REJECTED);
                return;
            }
            s.stats.motions += 1;
            s.move_command_id = Some(id);
            s.latest_command = None;
            s.state.robot_mode = robot_mode::MOVE;
            s.state.motion_generator_mode = (req.motion_generator_mode + 1) as u8;
            s.state.controller_mode = req.controller_mode as u8;
            s.status_response(cmd, id, move_status::MOTION_STARTED);
        }
        command::STOP_MOVE => {
            s.sim.end_motion();
            s.finish_move(move_status::PREEMPTED);
            // A stop does not clear a reflex: that takes error recovery.
            if s.sim.reflex().is_none() {
                s.state.robot_mode = robot_mode::IDLE;
            }
            s.status_response(cmd, id, 0);
        }
        command::AUTOMATIC_ERROR_RECOVERY => {
            s.sim.recover();
            s.stats.recoveries += 1;
            s.state.errors = wire::ErrorFlags::default();
            s.state.robot_mode = robot_mode::IDLE;
            s.status_response(cmd, id, 0);
        }
        command::GET_CARTESIAN_LIMIT => {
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
        command::LOAD_MODEL_LIBRARY => s.status_response(cmd, id, 1),
        // Setters (collision behaviour, impedances, frames, load, filters, guiding mode).
        _ => s.status_response(cmd, id, 0),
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
    let mut buf = [0u8; 2048];
    let mut deadline = now_ns() + PERIOD_NS;
    while !stop.load(Ordering::Acquire) {
        // Between two states: take the client's commands as they arrive, timestamped on
        // arrival. Whatever is already queued is read even when this thread comes late, so a
        // command the client sent in time is never counted lost for the fake's own delay.
        loop {
            while let Ok((n, _)) = udp.recv_from(&mut buf) {
                take_command(&buf[..n], now_ns(), shared, round_trips);
            }
            let now = now_ns();
            if now >= deadline {
                break;
            }
            // ppoll sleeps on a high-resolution timer (SO_RCVTIMEO would round to jiffies).
            wait_readable(&udp, deadline - now);
        }
        // A fake that was descheduled resumes its 1 kHz beat from now instead of sending the
        // missed states back to back: a burst would leave the client no time to answer and
        // charge the fake's lateness to it as lost commands. The real robot is never late.
        deadline += PERIOD_NS;
        if now_ns() > deadline {
            deadline = now_ns() + PERIOD_NS;
        }
        let mut s = lock(shared);
        let Some(client) = s.client_udp else { continue };
        step_arm(&mut s);
        s.state.message_id += 1;
        let id = s.state.message_id as usize;
        if s.sim.faults().lose_cycle() {
            s.stats.states_dropped += 1;
        } else {
            // Stamp before sending: on loopback the client may answer before send_to returns.
            let bytes = wire::encode(&s.state);
            s.sent_at[id % SENT_RING] = now_ns();
            if udp.send_to(&bytes, client).is_ok() {
                s.stats.states_sent += 1;
            }
        }
    }
}

/// Records one datagram from the client: its round trip, and the command if it is the newest.
fn take_command(
    datagram: &[u8],
    arrived: u64,
    shared: &Mutex<Shared>,
    round_trips: &ArrayQueue<u64>,
) {
    let Some(cmd) = wire::decode::<RobotCommandWire>(datagram) else {
        return;
    };
    let mut s = lock(shared);
    s.stats.commands_received += 1;
    let sent = s.sent_at[(cmd.message_id as usize) % SENT_RING];
    if sent != 0 && cmd.message_id + SENT_RING as u64 > s.state.message_id {
        let _ = round_trips.push(arrived.saturating_sub(sent));
    }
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

/// One millisecond of the arm with the newest command not yet applied.
fn step_arm(s: &mut Shared) {
    let command = s.latest_command.take();
    let moving = s.move_command_id.is_some() && s.sim.in_motion();
    let pose = command.filter(|_| moving).and_then(|c| {
        isometry_from_franka(&c.motion.O_T_EE_c)
            .ok()
            .map(|p| (p, c))
    });
    if moving && command.is_some() && pose.is_none() {
        s.sim.end_motion();
        s.raise_reflex(Reflex::CartesianPositionMotionGeneratorInvalidFrame);
    }
    match s
        .sim
        .tick_stamped(pose.as_ref().map(|(p, c)| (p, c.message_id)))
    {
        Err(reflex) => s.raise_reflex(reflex),
        Ok(()) => {
            if let Some((_, c)) = pose {
                if c.motion.motion_generation_finished {
                    s.sim.end_motion();
                    s.finish_move(move_status::SUCCESS);
                    s.state.robot_mode = robot_mode::IDLE;
                }
            }
        }
    }
    s.state.O_T_EE = isometry_to_franka(&s.sim.measured());
    s.state.O_T_EE_c = isometry_to_franka(&s.sim.commanded());
    s.state.O_T_EE_d = s.state.O_T_EE_c;
    // As the robot reports them: the twist of the commanded poses and its rate of change
    // (libfranka's rate limiter starts each cycle from these).
    let (twist, rate) = s.sim.commanded_twist();
    s.state.O_dP_EE_c = twist;
    s.state.O_ddP_EE_c = rate;
    s.state.O_dP_EE_d = twist;
}
