//! Fuzzing the fake Franka's TCP port as a hostile or broken client would: random bytes,
//! headers of any size, requests before CONNECT, a CONNECT then garbage, connections left
//! open. After each, a proper client still connects and is answered at once.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

use osil_fake_robot::fci::wire::{self, command, CommandHeader, ConnectRequest, ConnectResponse};
use osil_fake_robot::fci::FakeFranka;
use osil_shared::config::SimArmConfig;
use proptest::prelude::*;

const ADDRESS: &str = "127.0.0.23";

fn fake() -> &'static FakeFranka {
    static FAKE: std::sync::OnceLock<FakeFranka> = std::sync::OnceLock::new();
    FAKE.get_or_init(|| FakeFranka::start(ADDRESS, 5, &SimArmConfig::default()).unwrap())
}

/// A CONNECT as libfranka-rs sends it.
fn connect_request(id: u32) -> Vec<u8> {
    let mut bytes = wire::encode(&CommandHeader {
        command: command::CONNECT,
        command_id: id,
        size: 16,
    });
    bytes.extend(wire::encode(&ConnectRequest {
        version: 5,
        udp_port: 9,
    }));
    bytes
}

/// A proper client connects and gets its answer (then leaves).
fn proper_client_is_answered() -> Result<(), TestCaseError> {
    let mut stream = TcpStream::connect((ADDRESS, 1337)).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    stream.write_all(&connect_request(7)).unwrap();
    let mut answer = [0u8; 15];
    prop_assert!(
        stream.read_exact(&mut answer).is_ok(),
        "no answer to a CONNECT"
    );
    let response: ConnectResponse = wire::decode(&answer).unwrap();
    prop_assert_eq!((response.header.command_id, response.status), (7, 0));
    Ok(())
}

fn client_bytes() -> impl Strategy<Value = Vec<u8>> {
    let header = (0..20u32, any::<u32>(), prop_oneof![0..64u32, any::<u32>()]).prop_map(
        |(command, command_id, size)| {
            wire::encode(&CommandHeader {
                command,
                command_id,
                size,
            })
        },
    );
    let piece = prop_oneof![
        prop::collection::vec(any::<u8>(), 0..80),
        header,
        Just(connect_request(1)),
    ];
    prop::collection::vec(piece, 1..5).prop_map(|pieces| pieces.concat())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn no_client_keeps_a_proper_one_from_the_fake(bytes in client_bytes()) {
        fake();
        let mut hostile = TcpStream::connect((ADDRESS, 1337)).unwrap();
        let _ = hostile.write_all(&bytes);
        if !bytes.starts_with(&connect_request(1)) {
            // Whatever it sent, and though it stays connected, it owns nothing.
            std::thread::sleep(Duration::from_millis(20));
            proper_client_is_answered()?;
        }
        // A client that connected properly owns the arm until it leaves; then the next one
        // gets in (the server notices within its 50 ms read timeout).
        drop(hostile);
        std::thread::sleep(Duration::from_millis(120));
        proper_client_is_answered()?;
    }
}
