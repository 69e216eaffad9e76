//! Two "hosts" on this machine: two network namespaces joined by a veth pair (the cable),
//! each process started in one with shared memory of its own (a private `/dev/shm` and
//! iceoryx2 root, so the only way between them is the network), and `tc netem` to delay and
//! drop on the cable — or, where the kernel has no netem, the same done by `osil_netem` on
//! an iptables NFQUEUE. Needs root, iproute2 and (without netem) iptables; removed when
//! dropped.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};

/// One side of the cable.
#[derive(Debug, Clone)]
pub struct Host {
    /// The namespace's name.
    pub netns: String,
    /// Its end of the veth pair.
    pub veth: String,
    /// Its address on the cable.
    pub address: String,
}

/// Two namespaces and the cable between them.
pub struct TwoHosts {
    /// The controller's host.
    pub a: Host,
    /// The sidecar's host.
    pub b: Host,
    /// The `osil_netem` processes impairing the cable, where netem is missing.
    impairers: Vec<Child>,
}

/// Runs `args` as a command; its output, or why it could not run.
fn run(args: &[&str]) -> Result<Output, String> {
    Command::new(args[0])
        .args(&args[1..])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("{}: {e}", args.join(" ")))
}

/// Runs `args`, failing with its stderr unless it succeeds.
fn must(args: &[&str]) -> Result<(), String> {
    let out = run(args)?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// Runs `args` inside the namespace `netns`, failing with its stderr unless it succeeds.
fn must_in(netns: &str, args: &[&str]) -> Result<(), String> {
    let mut full = vec!["ip", "netns", "exec", netns];
    full.extend_from_slice(args);
    must(&full)
}

impl TwoHosts {
    /// Creates the namespaces and the cable, named after this process (so that parallel test
    /// runs never meet); an error says what is missing (root, iproute2).
    pub fn create() -> Result<Self, String> {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return Err("needs root (network namespaces)".into());
        }
        let id = std::process::id();
        let subnet = format!("10.{}.{}", 100 + (id >> 8) % 100, id % 256);
        let host = |side: char, last: u8| Host {
            netns: format!("osil{id}{side}"),
            veth: format!("osv{id}{side}"),
            address: format!("{subnet}.{last}"),
        };
        let hosts = Self {
            a: host('a', 1),
            b: host('b', 2),
            impairers: Vec::new(),
        };
        hosts.set_up()?;
        Ok(hosts)
    }

    fn set_up(&self) -> Result<(), String> {
        let (a, b) = (&self.a, &self.b);
        must(&["ip", "netns", "add", &a.netns])?;
        must(&["ip", "netns", "add", &b.netns])?;
        must(&[
            "ip", "link", "add", &a.veth, "type", "veth", "peer", "name", &b.veth,
        ])?;
        for host in [a, b] {
            must(&["ip", "link", "set", &host.veth, "netns", &host.netns])?;
            let inside = |args: &[&str]| must_in(&host.netns, args);
            let cidr = format!("{}/24", host.address);
            inside(&["ip", "addr", "add", &cidr, "dev", &host.veth])?;
            inside(&["ip", "link", "set", &host.veth, "up"])?;
            inside(&["ip", "link", "set", "lo", "up"])?;
            // As docs/link.md "Two machines" advises for the link's cable: TCP's 200 ms minimum
            // retransmission timeout is longer than the controller's 100 ms watchdog, so one
            // lost segment retransmitted by timeout would brake the arm.
            let subnet = format!("{}.0/24", host.address.rsplit_once('.').expect("a.b.c.d").0);
            inside(&[
                "ip", "route", "replace", &subnet, "dev", &host.veth, "rto_min", "10ms",
            ])?;
        }
        Ok(())
    }

    /// `program args…` inside `host`'s namespace with shared memory of its own: a command
    /// to spawn (its children — the tunnel — share that memory).
    pub fn command(host: &Host, program: &Path, args: &[&str]) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &host.netns, "sh", "-c"])
            .arg(
                "mount -t tmpfs osil-shm /dev/shm && mkdir -p /tmp/iceoryx2 && \
                 mount -t tmpfs osil-iox2 /tmp/iceoryx2 && exec \"$0\" \"$@\"",
            )
            .arg(program)
            .args(args);
        c
    }

    /// Delays every packet leaving either end by `delay_ms` and drops `loss_percent` of them:
    /// with `tc netem`, or where the kernel lacks it with `osil_netem` (`netem`, its path);
    /// says which.
    pub fn impair(
        &mut self,
        delay_ms: f64,
        loss_percent: f64,
        netem: &Path,
    ) -> Result<&'static str, String> {
        let (delay, loss) = (format!("{delay_ms}ms"), format!("{loss_percent}%"));
        let with_tc = |host: &Host| {
            must_in(
                &host.netns,
                &[
                    "tc", "qdisc", "replace", "dev", &host.veth, "root", "netem", "delay", &delay,
                    "loss", &loss,
                ],
            )
        };
        if with_tc(&self.a).is_ok() {
            with_tc(&self.b)?;
            return Ok("tc netem");
        }
        for host in [self.a.clone(), self.b.clone()] {
            let impairer = impair_with_nfqueue(&host, delay_ms, loss_percent, netem)?;
            self.impairers.push(impairer);
        }
        Ok("osil_netem (NFQUEUE; this kernel has no netem)")
    }
}

/// Starts `osil_netem` in `host` and sends its end of the cable's packets through it (an
/// iptables NFQUEUE rule; bypassed while nobody holds the queue); the running impairer.
fn impair_with_nfqueue(
    host: &Host,
    delay_ms: f64,
    loss_percent: f64,
    netem: &Path,
) -> Result<Child, String> {
    let mut child = Command::new("ip")
        .args(["netns", "exec", &host.netns])
        .arg(netem)
        .args(["--queue", "7", "--delay-ms", &delay_ms.to_string()])
        .args(["--loss-percent", &loss_percent.to_string()])
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| format!("{}: {e}", netem.display()))?;
    // It prints one line once it holds the queue.
    let mut ready = String::new();
    let stdout = child.stdout.take().expect("piped");
    BufReader::new(stdout)
        .read_line(&mut ready)
        .map_err(|e| format!("osil_netem: {e}"))?;
    must_in(
        &host.netns,
        &[
            "iptables",
            "-A",
            "OUTPUT",
            "-o",
            &host.veth,
            "-j",
            "NFQUEUE",
            "--queue-num",
            "7",
            "--queue-bypass",
        ],
    )?;
    Ok(child)
}

/// One end of the cable, ready to be cut or mended at once: an `ip -batch` inside the
/// namespace already running, so the moment stamped before a cut is the cut's to well under a
/// millisecond (starting `ip` for it would add its start-up).
pub struct CableEnd {
    ip: Child,
    veth: String,
}

impl CableEnd {
    /// `veth` inside the namespace `netns`.
    pub fn open(netns: &str, veth: &str) -> Result<Self, String> {
        let ip = Command::new("ip")
            .args(["netns", "exec", netns, "ip", "-force", "-batch", "-"])
            .stdin(Stdio::piped())
            .spawn()
            .map_err(|e| format!("ip -batch: {e}"))?;
        Ok(Self {
            ip,
            veth: veth.to_string(),
        })
    }

    /// Sets the end down (cut) or up (mended).
    pub fn set(&mut self, up: bool) -> Result<(), String> {
        use std::io::Write;
        let state = if up { "up" } else { "down" };
        let stdin = self.ip.stdin.as_mut().expect("piped");
        writeln!(stdin, "link set dev {} {state}", self.veth)
            .and_then(|()| stdin.flush())
            .map_err(|e| format!("ip -batch: {e}"))
    }
}

impl Drop for CableEnd {
    fn drop(&mut self) {
        drop(self.ip.stdin.take());
        let _ = self.ip.wait();
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        for child in &mut self.impairers {
            let _ = child.kill();
            let _ = child.wait();
        }
        // Deleting a namespace deletes its end of the veth pair, and with it the other.
        for host in [&self.a, &self.b] {
            let _ = run(&["ip", "netns", "del", &host.netns]);
        }
    }
}
