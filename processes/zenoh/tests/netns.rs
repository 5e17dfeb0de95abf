//! Two gateways in two network namespaces joined by a veth pair, which the test creates and
//! removes (root is needed; the addresses exist only inside the namespaces): the two runs
//! stand in for two hosts, and samples of run A reach run B across the veth bit-identical.
//! Gateways are stopped by pid before their namespaces go, also when an assertion fails
//! (locals drop in reverse order).

mod common;

use common::*;
use igc::msg::{SetpointMsg, StateMsg};
use igc_runtime::ipc;
use std::time::Duration;

#[test]
fn samples_cross_a_veth_pair_between_two_namespaces_bit_identical() {
    let id = std::process::id();
    let tag = format!("{}", id % 1_000_000);
    let ns_a = Netns::add(&format!("igcz-a-{id}"));
    let ns_b = Netns::add(&format!("igcz-b-{id}"));
    // A /30 from the test-net range, only inside the two namespaces.
    veth_pair(&ns_a, &ns_b, &tag, "198.18.7.1/30", "198.18.7.2/30");
    // Gateway A can listen on it only from inside namespace A (the address is nowhere else).
    let endpoint = "tcp/198.18.7.1:7447";
    // The addresses are only inside the namespaces, and B's one way out is the veth pair.
    // (A TCP connect from here proves nothing: a sandbox may proxy any outbound connection.)
    let root = ip_output(&["-o", "addr", "show"]);
    assert!(
        !root.contains("198.18.7."),
        "an address of the test is outside: {root}"
    );
    let routes_b = ip_output(&["-n", &ns_b.name, "route", "show"]);
    assert_eq!(
        routes_b.trim(),
        format!("198.18.7.0/30 dev izb{tag} proto kernel scope link src 198.18.7.2"),
        "namespace B has another way out"
    );

    let (run_a, run_b) = (format!("zna{id}"), format!("znb{id}"));
    let out = out_dir("netns");
    let mut ga = Gateway::start_in(
        Some(&ns_a),
        &out.join("a"),
        &[
            "--run",
            &run_a,
            "--export",
            "state,setpoint",
            "--listen",
            endpoint,
        ],
    );
    let mut gb = Gateway::start_in(
        Some(&ns_b),
        &out.join("b"),
        &[
            "--run",
            &run_b,
            "--from-run",
            &run_a,
            "--import",
            "state,setpoint",
            "--connect",
            endpoint,
        ],
    );
    let node_a = ipc::node(&run_a, "test").unwrap();
    let node_b = ipc::node(&run_b, "test").unwrap();
    let ends = (&node_a, run_a.as_str(), &node_b, run_b.as_str());
    let (state_a, state_b) = pair::<StateMsg>(ends, |n, r| ipc::topic(n, r, "igc/state"));
    let (sp_a, sp_b) = pair::<SetpointMsg>(ends, |n, r| ipc::topic(n, r, "igc/setpoint"));
    wait_for_link(&state_a, &state_b, &mut [&mut ga, &mut gb]);
    let mut bits = Bits(0x0dd_ba11_5ca1_ab1e);
    let gap = Duration::from_micros(200);
    let results = [
        crosses_bit_identical(&state_a, &state_b, 1000, gap, &mut bits),
        crosses_bit_identical(&sp_a, &sp_b, 100, gap, &mut bits),
    ];
    let rb = gb.stop();
    let ra = ga.stop();
    let failed: Vec<&String> = results.iter().filter_map(|r| r.as_ref().err()).collect();
    assert!(failed.is_empty(), "{failed:?}\nA: {ra:#}\nB: {rb:#}");
    assert_eq!(count(topic_report(&rb, "state"), "import_dropped"), 0);
    assert_eq!(count(topic_report(&ra, "state"), "export_lost"), 0);
    assert_eq!(rb["connect"][0], endpoint);
}
