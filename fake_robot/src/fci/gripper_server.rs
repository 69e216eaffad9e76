//! The Franka Hand's server in the fake Franka (TCP port 1338 beside the arm's 1337): each
//! connected client gets its requests answered and the Hand's state streamed to its UDP port,
//! on one thread per client. Homing, Move and Grasp run on the simulated fingers (which move
//! with the arm's 1 kHz beat) and are answered when the fingers stop; Stop interrupts them.
//! One command runs at a time: a new one, or a Stop, aborts the running one, as on the Hand.

use std::io::{ErrorKind, Write};
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::gripper_wire::{
    self as hw, command, status, CommandHeader, GraspRequest, GripperStateWire, MoveRequest,
    HEADER_SIZE,
};
use super::tcp::{self, CONNECT_TIMEOUT};
use super::wire::{decode, encode};
use crate::hand::SimGripper;

/// How often the Hand's state goes to each client.
const STATE_PERIOD: Duration = Duration::from_millis(10);
/// How long a client loop waits for a request before it looks at its running command again.
const POLL: Duration = Duration::from_millis(1);
/// A request begun must be whole within this time, or the connection is closed.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(1);
/// The strongest grasp the Hand accepts (N): 70 N continuous, 140 N peak.
pub const MAX_GRASP_FORCE_N: f64 = 140.0;
/// The temperature the Hand reports (°C).
const TEMPERATURE_C: u16 = 30;

/// The Hand as its clients share it: the fingers, the command they run, what is held.
#[derive(Debug)]
struct Hand {
    fingers: Arc<SimGripper>,
    /// Number of the command the fingers run; a new command or a stop changes it, which is how
    /// the command it replaces learns that it was aborted.
    job: AtomicU64,
    grasped: AtomicBool,
    started: Instant,
}

/// A command a client waits on.
#[derive(Debug, Clone, Copy)]
struct Pending {
    command: u16,
    command_id: u32,
    job: u64,
    /// The tolerances a grasp is judged by.
    grasp: Option<GraspRequest>,
}

impl Hand {
    /// Starts the fingers toward `width_m` as `command` for `command_id`.
    fn start(&self, command: u16, command_id: u32, width_m: f64, speed_m_s: f64) -> Pending {
        self.start_with(command, command_id, width_m, speed_m_s, None)
    }

    /// [`Hand::start`], squeezing with `force_n` when it is a grasp.
    fn start_with(
        &self,
        command: u16,
        command_id: u32,
        width_m: f64,
        speed_m_s: f64,
        force_n: Option<f64>,
    ) -> Pending {
        let job = self.job.fetch_add(1, Ordering::AcqRel) + 1;
        self.grasped.store(false, Ordering::Release);
        match force_n {
            Some(force) => self.fingers.grasp(width_m, speed_m_s, force),
            None => self.fingers.command(width_m, speed_m_s),
        }
        Pending {
            command,
            command_id,
            job,
            grasp: None,
        }
    }

    /// Stops whatever runs; the fingers hold where they are and release what they held.
    fn stop(&self) {
        self.job.fetch_add(1, Ordering::AcqRel);
        self.grasped.store(false, Ordering::Release);
        self.fingers.halt();
    }

    /// How `pending` ended, once it has: aborted if another command took the fingers; a grasp
    /// succeeds when the fingers stopped within its tolerances of its width; a move succeeds
    /// when the fingers reached its width (not when an object stopped them short).
    fn outcome(&self, pending: &Pending) -> Option<u16> {
        if self.job.load(Ordering::Acquire) != pending.job {
            return Some(status::ABORTED);
        }
        if !self.fingers.is_idle() {
            return None;
        }
        let width = self.fingers.width_m();
        let held = match pending.grasp {
            Some(g) => width > g.width - g.epsilon_inner && width < g.width + g.epsilon_outer,
            None => {
                return Some(if (width - self.fingers.target_width_m()).abs() < 1e-9 {
                    status::SUCCESS
                } else {
                    status::UNSUCCESSFUL
                })
            }
        };
        self.grasped.store(held, Ordering::Release);
        Some(if held {
            status::SUCCESS
        } else {
            status::UNSUCCESSFUL
        })
    }

    fn state(&self) -> GripperStateWire {
        GripperStateWire {
            message_id: self.started.elapsed().as_millis() as u32,
            width: self.fingers.width_m(),
            max_width: self.fingers.max_width_m(),
            is_grasped: self.grasped.load(Ordering::Acquire),
            temperature: TEMPERATURE_C,
        }
    }
}

/// Starts the Hand's server on `ip`:1338 driving `fingers`, until `stop` is set.
pub fn start(
    ip: IpAddr,
    fingers: Arc<SimGripper>,
    stop: Arc<AtomicBool>,
) -> std::io::Result<JoinHandle<()>> {
    let listener = TcpListener::bind(SocketAddr::new(ip, hw::COMMAND_PORT))?;
    listener.set_nonblocking(true)?;
    let hand = Arc::new(Hand {
        fingers,
        job: AtomicU64::new(0),
        grasped: AtomicBool::new(false),
        started: Instant::now(),
    });
    std::thread::Builder::new()
        .name("fake-hand-tcp".into())
        .spawn(move || {
            let serve = {
                let (hand, stop) = (hand.clone(), stop.clone());
                move |stream, peer, _| serve_client(stream, peer, &hand, &stop)
            };
            tcp::accept_clients(listener, "fake-hand-client", &stop, serve)
        })
}

fn read_request(
    stream: &mut TcpStream,
    stop: &AtomicBool,
    deadline: Instant,
) -> Option<(CommandHeader, Vec<u8>)> {
    let size_of = |h: &[u8]| decode::<CommandHeader>(h).map(|h| h.size as usize);
    let (header, body) = tcp::read_request(stream, HEADER_SIZE, size_of, stop, Some(deadline))?;
    Some((decode(&header)?, body))
}

fn respond(stream: &mut TcpStream, command: u16, command_id: u32, status: u16) -> bool {
    let header = CommandHeader {
        command,
        command_id,
        size: (HEADER_SIZE + 2) as u32,
    };
    let response = hw::StatusResponse { header, status };
    stream.write_all(&encode(&response)).is_ok()
}

/// One client: a CONNECT of version 3 within [`CONNECT_TIMEOUT`], then requests until it
/// leaves, the Hand's state every [`STATE_PERIOD`], each command answered when it ends.
fn serve_client(mut stream: TcpStream, peer: SocketAddr, hand: &Hand, stop: &AtomicBool) {
    tcp::configure(&stream, POLL);
    let Some(udp) = connect(&mut stream, peer, stop) else {
        return;
    };
    let mut pending: Option<Pending> = None;
    let mut next_state = Instant::now();
    while !stop.load(Ordering::Acquire) {
        if Instant::now() >= next_state {
            let _ = udp.send(&encode(&hand.state()));
            next_state += STATE_PERIOD;
        }
        if let Some(status) = pending.as_ref().and_then(|p| hand.outcome(p)) {
            let p = pending.take().expect("just looked at");
            if !respond(&mut stream, p.command, p.command_id, status) {
                return;
            }
        }
        match stream.peek(&mut [0u8; 1]) {
            Ok(0) => return,
            Ok(_) => {}
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => continue,
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(_) => return,
        }
        let Some((header, body)) =
            read_request(&mut stream, stop, Instant::now() + REQUEST_TIMEOUT)
        else {
            return;
        };
        if header.command == command::CONNECT {
            return;
        }
        let answered = handle_request(&header, &body, hand);
        // A command the client still waited on was just aborted by this one.
        if let (Some(old), Some(_)) = (pending, &answered.started) {
            if !respond(&mut stream, old.command, old.command_id, status::ABORTED) {
                return;
            }
        }
        if let Some(started) = answered.started {
            pending = Some(started);
        }
        if let Some(status) = answered.at_once {
            if !respond(&mut stream, header.command, header.command_id, status) {
                return;
            }
        }
    }
}

/// Answers the CONNECT; the UDP socket streaming the state to the client, if it connected.
fn connect(stream: &mut TcpStream, peer: SocketAddr, stop: &AtomicBool) -> Option<UdpSocket> {
    let (header, body) = read_request(stream, stop, Instant::now() + CONNECT_TIMEOUT)?;
    if header.command != command::CONNECT {
        return None;
    }
    let request = decode::<hw::ConnectRequest>(&body)?;
    let compatible = request.version == hw::VERSION;
    let response = hw::ConnectResponse {
        header: CommandHeader {
            command: command::CONNECT,
            command_id: header.command_id,
            size: (HEADER_SIZE + 4) as u32,
        },
        status: if compatible {
            status::SUCCESS
        } else {
            status::FAIL
        },
        version: hw::VERSION,
    };
    stream.write_all(&encode(&response)).ok()?;
    if !compatible {
        return None;
    }
    let udp = UdpSocket::bind(SocketAddr::new(stream.local_addr().ok()?.ip(), 0)).ok()?;
    udp.connect(SocketAddr::new(peer.ip(), request.udp_port))
        .ok()?;
    Some(udp)
}

/// What a request does: a command started (answered when it ends), or an answer at once.
struct Answer {
    started: Option<Pending>,
    at_once: Option<u16>,
}

fn handle_request(header: &CommandHeader, body: &[u8], hand: &Hand) -> Answer {
    let (cmd, id) = (header.command, header.command_id);
    let max_width = hand.fingers.max_width_m();
    let width_ok = |w: f64| w.is_finite() && (0.0..=max_width).contains(&w);
    let speed_ok = |v: f64| v.is_finite() && v > 0.0;
    let refused = Answer {
        started: None,
        at_once: Some(status::FAIL),
    };
    let started = |p: Pending| Answer {
        started: Some(p),
        at_once: None,
    };
    match cmd {
        command::HOMING => {
            let max_speed = hand.fingers.max_speed_m_s();
            started(hand.start(cmd, id, max_width, max_speed))
        }
        command::MOVE => match decode::<MoveRequest>(body) {
            Some(m) if width_ok(m.width) && speed_ok(m.speed) => {
                started(hand.start(cmd, id, m.width, m.speed))
            }
            _ => refused,
        },
        command::GRASP => match decode::<GraspRequest>(body) {
            Some(g)
                if width_ok(g.width)
                    && speed_ok(g.speed)
                    && g.force.is_finite()
                    && g.force > 0.0
                    && g.force <= MAX_GRASP_FORCE_N
                    && [g.epsilon_inner, g.epsilon_outer]
                        .iter()
                        .all(|e| e.is_finite() && *e >= 0.0) =>
            {
                let mut p = hand.start_with(cmd, id, g.width, g.speed, Some(g.force));
                p.grasp = Some(g);
                started(p)
            }
            _ => refused,
        },
        command::STOP => {
            hand.stop();
            Answer {
                started: None,
                at_once: Some(status::SUCCESS),
            }
        }
        _ => refused,
    }
}
