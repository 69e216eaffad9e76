//! Framing of the FCI's TCP requests, shared by the arm's server (port 1337) and the Hand's
//! (port 1338): every request is a fixed header whose `size` field counts the whole message,
//! then a body. A header claiming more than [`MAX_REQUEST_BYTES`] is a protocol violation and
//! closes the connection before anything is allocated for it.

use std::io::{ErrorKind, Read};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Longest request the fake reads (bytes); libfranka's longest is a few hundred.
pub const MAX_REQUEST_BYTES: usize = 4096;
/// A new connection must send its CONNECT within this time, or it is closed.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);
/// Connections served at once per port; more are closed on accept.
pub const MAX_CLIENTS: usize = 8;
/// A client that does not take a response within this time is dropped.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(1);

/// Reads exactly `buf.len()` bytes, giving up when the server stops, the peer leaves, or
/// `deadline` passes.
pub fn read_full(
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

/// Reads one request of a protocol whose headers are `header_size` bytes long, `size_of`
/// reading the message's total size from a header: the header's bytes and the body, if the
/// peer sends a whole request of a size the protocol allows before `deadline`.
pub fn read_request(
    stream: &mut TcpStream,
    header_size: usize,
    size_of: impl Fn(&[u8]) -> Option<usize>,
    stop: &AtomicBool,
    deadline: Option<Instant>,
) -> Option<(Vec<u8>, Vec<u8>)> {
    let mut header = vec![0u8; header_size];
    if !read_full(stream, &mut header, stop, deadline) {
        return None;
    }
    let size = size_of(&header)?;
    if !(header_size..=MAX_REQUEST_BYTES).contains(&size) {
        return None;
    }
    let mut body = vec![0u8; size - header_size];
    read_full(stream, &mut body, stop, deadline).then_some((header, body))
}

/// Sets a served connection's socket options: blocking reads that wake every `poll` (to see
/// the server stop), bounded writes, no Nagle delay.
pub fn configure(stream: &TcpStream, poll: Duration) {
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_read_timeout(Some(poll));
    let _ = stream.set_write_timeout(Some(WRITE_TIMEOUT));
    let _ = stream.set_nodelay(true);
}

/// Accepts clients until `stop` and serves each with `serve(stream, peer, client_number)` on
/// its own thread (named `name-N`), so that no client — an idle one, a slow one, a hostile
/// one — keeps another from being served; past [`MAX_CLIENTS`] a connection is closed.
pub fn accept_clients<F>(listener: TcpListener, name: &str, stop: &AtomicBool, serve: F)
where
    F: Fn(TcpStream, SocketAddr, u64) + Clone + Send + 'static,
{
    let mut clients: Vec<JoinHandle<()>> = Vec::new();
    let mut next_id = 0u64;
    while !stop.load(Ordering::Acquire) {
        clients.retain(|c| !c.is_finished());
        match listener.accept() {
            Ok((stream, peer)) if clients.len() < MAX_CLIENTS => {
                next_id += 1;
                let (id, serve) = (next_id, serve.clone());
                let spawned = std::thread::Builder::new()
                    .name(format!("{name}-{id}"))
                    .spawn(move || serve(stream, peer, id));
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
