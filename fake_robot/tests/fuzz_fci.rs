//! Fuzzing the fake Franka's TCP port as a hostile or broken client would: random bytes,
//! headers of any size, requests before CONNECT, a CONNECT then garbage, connections left
//! open. After each, a proper client still connects and is answered at once — on the arm's
//! port (1337) and on the Hand's (1338).

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

use osil_fake_robot::fci::gripper_wire as hand;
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

/// A Hand CONNECT as libfranka sends it.
fn hand_connect_request(id: u32) -> Vec<u8> {
    let mut bytes = wire::encode(&hand::CommandHeader {
        command: hand::command::CONNECT,
        command_id: id,
        size: 14,
    });
    bytes.extend(wire::encode(&hand::ConnectRequest {
        version: hand::VERSION,
        udp_port: 9,
    }));
    bytes
}

/// A proper Hand client connects, stops the fingers and is answered both times.
fn proper_hand_client_is_answered() -> Result<(), TestCaseError> {
    let mut stream = TcpStream::connect((ADDRESS, hand::COMMAND_PORT)).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    stream.write_all(&hand_connect_request(3)).unwrap();
    let mut answer = [0u8; 14];
    prop_assert!(
        stream.read_exact(&mut answer).is_ok(),
        "no answer to a Hand CONNECT"
    );
    let response: hand::ConnectResponse = wire::decode(&answer).unwrap();
    prop_assert_eq!(
        (response.header.command_id, response.status),
        (3, hand::status::SUCCESS)
    );
    let stop = hand::CommandHeader {
        command: hand::command::STOP,
        command_id: 4,
        size: hand::HEADER_SIZE as u32,
    };
    stream.write_all(&wire::encode(&stop)).unwrap();
    let mut answer = [0u8; 12];
    prop_assert!(
        stream.read_exact(&mut answer).is_ok(),
        "no answer to a Hand STOP"
    );
    let response: hand::StatusResponse = wire::decode(&answer).unwrap();
    prop_assert_eq!(
        (response.header.command_id, response.status),
        (4, hand::status::SUCCESS)
    );
    Ok(())
}

fn hand_client_bytes() -> impl Strategy<Value = Vec<u8>> {
    let header = (0..8u16, any::<u32>(), prop_oneof![0..64u32, any::<u32>()]).prop_map(
        |(command, command_id, size)| {
            wire::encode(&hand::CommandHeader {
                command,
                command_id,
                size,
            })
        },
    );
    let piece = prop_oneof![
        prop::collection::vec(any::<u8>(), 0..80),
        header,
        Just(hand_connect_request(1)),
    ];
    prop::collection::vec(piece, 1..5).prop_map(|pieces| pieces.concat())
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

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn no_client_keeps_a_proper_one_from_the_hand(bytes in hand_client_bytes()) {
        fake();
        // The Hand serves several clients at once: a hostile one, connected or not, kept open
        // while a proper one is served.
        let mut hostile = TcpStream::connect((ADDRESS, hand::COMMAND_PORT)).unwrap();
        let _ = hostile.write_all(&bytes);
        std::thread::sleep(Duration::from_millis(5));
        proper_hand_client_is_answered()?;
        drop(hostile);
    }
}
