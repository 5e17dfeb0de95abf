//! Two gateways on one host over loopback TCP, two run ids: samples published on run A reach
//! run B through `igc/A/<topic>`, bit-identical and in order; a gateway that falls behind
//! loses samples and counts them, and never holds up the publisher. Every gateway started here is stopped by its pid, also
//! when an assertion fails (`Gateway`'s drop).

mod common;

use common::*;
use igc::msg::{ActuatorMsg, FieldMsg, ParamRequestMsg, ParamsMsg, SetpointMsg, StateMsg};
use igc_runtime::ipc;
use std::time::{Duration, Instant};

#[test]
fn every_sample_type_crosses_from_run_a_to_run_b_bit_identical() {
    let id = std::process::id();
    let (run_a, run_b) = (format!("zla{id}"), format!("zlb{id}"));
    let out = out_dir("types");
    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let all = "state,field,setpoint,actuator,params,params/request";
    let mut ga = Gateway::start(
        &out.join("a"),
        &["--run", &run_a, "--export", all, "--listen", &listen],
    );
    let mut gb = Gateway::start(
        &out.join("b"),
        &[
            "--run",
            &run_b,
            "--from-run",
            &run_a,
            "--import",
            all,
            "--connect",
            &listen,
        ],
    );
    let node_a = ipc::node(&run_a, "test").unwrap();
    let node_b = ipc::node(&run_b, "test").unwrap();
    let ends = (&node_a, run_a.as_str(), &node_b, run_b.as_str());
    let (state_a, state_b) = pair::<StateMsg>(ends, |n, r| ipc::topic(n, r, "igc/state"));
    let (field_a, field_b) = pair::<FieldMsg>(ends, |n, r| ipc::topic(n, r, "igc/field"));
    let (sp_a, sp_b) = pair::<SetpointMsg>(ends, |n, r| ipc::topic(n, r, "igc/setpoint"));
    let (act_a, act_b) = pair::<ActuatorMsg>(ends, |n, r| ipc::topic(n, r, "igc/actuator"));
    let (par_a, par_b) = pair::<ParamsMsg>(ends, ipc::params_topic);
    let (req_a, req_b) = pair::<ParamRequestMsg>(ends, ipc::param_request_topic);

    wait_for_link(&state_a, &state_b, &mut [&mut ga, &mut gb]);
    let mut bits = Bits(0x1234_5678_9abc_def1);
    let gap = Duration::from_micros(200);
    let results = [
        crosses_bit_identical(&state_a, &state_b, 2000, gap, &mut bits),
        // The others were declared with the state's: their links are up too.
        crosses_bit_identical(&field_a, &field_b, 50, gap, &mut bits),
        crosses_bit_identical(&sp_a, &sp_b, 50, gap, &mut bits),
        crosses_bit_identical(&act_a, &act_b, 50, gap, &mut bits),
        crosses_bit_identical(&par_a, &par_b, 50, gap, &mut bits),
        crosses_bit_identical(&req_a, &req_b, 50, gap, &mut bits),
    ];
    let rb = gb.stop();
    let ra = ga.stop();
    let failed: Vec<&String> = results.iter().filter_map(|r| r.as_ref().err()).collect();
    assert!(failed.is_empty(), "{failed:?}\nA: {ra:#}\nB: {rb:#}");
    // Nothing was dropped or refused.
    let state_out = topic_report(&ra, "state");
    let state_in = topic_report(&rb, "state");
    assert_eq!(count(state_out, "export_lost"), 0);
    assert_eq!(count(state_in, "import_dropped"), 0);
    assert_eq!(count(state_in, "refused"), 0);
    assert!(count(state_out, "sent") >= 2001, "{state_out}");
    assert_eq!(count(state_in, "published"), count(state_in, "received"));
    assert_eq!(state_in["key"], format!("igc/{run_a}/state"));
    for t in ["field", "setpoint", "actuator", "params", "params/request"] {
        assert_eq!(count(topic_report(&rb, t), "published"), 50, "{t}");
    }
}

#[test]
fn a_gateway_that_falls_behind_loses_and_counts_instead_of_blocking() {
    let id = std::process::id();
    let (run_a, run_b) = (format!("zda{id}"), format!("zdb{id}"));
    let out = out_dir("drops");
    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    // A takes from its iceoryx2 queue only every 100 ms (nothing wakes it here): a burst of
    // three queues' worth between two takes overflows the queue, which loses its oldest.
    let mut ga = Gateway::start(
        &out.join("a"),
        &[
            "--run",
            &run_a,
            "--export",
            "state",
            "--listen",
            &listen,
            "--poll-us",
            "100000",
        ],
    );
    let mut gb = Gateway::start(
        &out.join("b"),
        &[
            "--run",
            &run_b,
            "--from-run",
            &run_a,
            "--import",
            "state",
            "--connect",
            &listen,
        ],
    );
    let node_a = ipc::node(&run_a, "test").unwrap();
    let node_b = ipc::node(&run_b, "test").unwrap();
    let state_a =
        ipc::publisher(&ipc::topic::<StateMsg>(&node_a, &run_a, "igc/state").unwrap()).unwrap();
    let state_b =
        ipc::subscriber(&ipc::topic::<StateMsg>(&node_b, &run_b, "igc/state").unwrap()).unwrap();
    wait_for_link(&state_a, &state_b, &mut [&mut ga, &mut gb]);

    let mut bits = Bits(0xfeed_beef_0bad_cafe);
    let n = 3 * ipc::QUEUE_DEPTH as u64;
    let sent: Vec<StateMsg> = (0..n).map(|k| random(&mut bits, k)).collect();
    // The first sample alone, taken before the burst: the gaps are counted from it (the
    // probes before it carry no sequence number of the run's).
    ipc::send(&state_a, sent[0]).unwrap();
    std::thread::sleep(Duration::from_millis(250));
    let start = Instant::now();
    for m in &sent[1..] {
        ipc::send(&state_a, *m).unwrap();
    }
    let publish_time = start.elapsed();
    // Two drains' worth of time, then whatever crossed.
    std::thread::sleep(Duration::from_millis(600));
    let got = receive(&state_b, sent.len(), Duration::from_millis(500));
    ga.assert_alive();
    let ra = ga.stop();
    let rb = gb.stop();
    let out_a = topic_report(&ra, "state");
    let lost = count(out_a, "export_lost");
    let taken = count(out_a, "taken");
    assert!(lost > 0, "nothing lost: the test shows nothing ({out_a})");
    // Every sample (and the probes) was either taken, or lost and counted.
    let probes = taken + lost - n;
    assert!(probes >= 1, "{out_a}");
    assert_eq!(count(out_a, "sent"), taken, "{out_a}");
    // What crossed is in order and bit-identical (probes excepted).
    let got: Vec<&StateMsg> = got.iter().filter(|m| m.header.seq != u64::MAX).collect();
    assert!(!got.is_empty());
    assert!(
        got.len() < n as usize,
        "everything crossed: nothing was dropped"
    );
    assert!(got.windows(2).all(|w| w[0].header.seq < w[1].header.seq));
    for g in &got {
        assert_eq!(raw(*g), raw(&sent[g.header.seq as usize]));
    }
    // B published all it received (or dropped and counted it).
    let in_b = topic_report(&rb, "state");
    assert_eq!(
        count(in_b, "published") + count(in_b, "import_dropped"),
        count(in_b, "received"),
        "{in_b}"
    );
    assert!(
        count(in_b, "received") <= count(out_a, "sent"),
        "{in_b} {out_a}"
    );
    // The local publisher never waited for the gateway (iceoryx2's safe overflow): the burst
    // took well under the gateway's 100 ms between takes.
    assert!(
        publish_time < Duration::from_millis(100),
        "publishing took {publish_time:?}"
    );
}
