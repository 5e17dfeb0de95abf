//! Bytes on a gateway's key that are not a sample of the topic's type (another wire version, a
//! truncated sample, another type's sample) are refused and counted, the first one named on
//! stderr with its key, and the gateway goes on forwarding good samples.

mod common;

use common::*;
use igc::msg::{SetpointMsg, StateMsg};
use igc_runtime::ipc;
use igc_zenoh::wire;
use std::time::{Duration, Instant};
use zenoh::Wait;

#[test]
fn samples_that_are_not_of_the_topic_are_refused_counted_and_named() {
    let id = std::process::id();
    let (run_a, run_b) = (format!("zra{id}"), format!("zrb{id}"));
    let out = out_dir("refused");
    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let mut gb = Gateway::start(
        &out.join("b"),
        &[
            "--run",
            &run_b,
            "--from-run",
            &run_a,
            "--import",
            "state",
            "--listen",
            &listen,
        ],
    );
    let node_b = ipc::node(&run_b, "test").unwrap();
    let state_b =
        ipc::subscriber(&ipc::topic::<StateMsg>(&node_b, &run_b, "igc/state").unwrap()).unwrap();

    // This test is the other side: a zenoh peer that puts raw bytes on run A's state key.
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"").unwrap();
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    config.insert_json5("listen/endpoints", "[]").unwrap();
    config
        .insert_json5("connect/endpoints", &format!("[\"{listen}\"]"))
        .unwrap();
    let session = zenoh::open(config).wait().unwrap();
    let key = format!("igc/{run_a}/state");
    let put = |bytes: Vec<u8>| session.put(&key, bytes).wait().unwrap();

    let good = StateMsg {
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    let deadline = Instant::now() + Duration::from_secs(20);
    while ipc::latest(&state_b).unwrap().is_none() {
        gb.assert_alive();
        assert!(
            Instant::now() < deadline,
            "no sample crossed: {}",
            gb.stderr()
        );
        put(wire::encode(&good));
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    while ipc::next(&state_b).unwrap().is_some() {}

    let mut newer = wire::encode(&good);
    newer[0] = wire::FORMAT_VERSION + 1;
    let mut truncated = wire::encode(&good);
    truncated.pop();
    let bad = [
        newer,
        truncated,
        wire::encode(&SetpointMsg::default()),
        vec![],
    ];
    for b in &bad {
        put(b.clone());
    }
    let mut last = good;
    last.header.seq = 77;
    put(wire::encode(&last));
    let got = {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            if let Some(m) = ipc::next(&state_b).unwrap() {
                break m;
            }
            assert!(
                Instant::now() < deadline,
                "the good sample after the bad ones never came"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    assert_eq!(got.header.seq, 77, "only the good sample is published");
    gb.assert_alive();
    let stderr = gb.stderr();
    let report = gb.stop();
    let state = topic_report(&report, "state");
    assert_eq!(count(state, "refused"), bad.len() as u64, "{state}");
    assert_eq!(
        count(state, "received") - count(state, "published"),
        bad.len() as u64
    );
    assert!(
        stderr.contains(&format!(
            "{key}: refused: wire format version {}",
            wire::FORMAT_VERSION + 1
        )),
        "{stderr}"
    );
}
