//! An observer from outside the set: subscribes to a run's `state` topic with the QoS the set
//! uses, says `subscribed` on stdout once connected, then takes every sample every 5 ms until
//! its stdin closes, and prints how many it took. The tests stop it (SIGSTOP) mid-run to show
//! that a stalled foreign subscriber holds nobody up.
//!
//! `igc-test-subscriber RUN`

use igc::msg::{service, StateMsg};
use igc_runtime::ipc;
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How often it drains its queue while it runs.
const DRAIN_EVERY: Duration = Duration::from_millis(5);

fn main() -> std::process::ExitCode {
    let Some(run) = std::env::args().nth(1) else {
        eprintln!("usage: igc-test-subscriber RUN");
        return std::process::ExitCode::FAILURE;
    };
    match subscribe(&run) {
        Ok(taken) => {
            println!("taken {taken}");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("igc-test-subscriber: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn subscribe(run: &str) -> ipc::Res<u64> {
    ipc::init_logging();
    let node = ipc::node(run, "test-subscriber")?;
    let topic = ipc::topic::<StateMsg>(&node, run, service::STATE)?;
    let sub = ipc::subscriber(&topic)?;
    println!("subscribed");
    std::io::stdout().flush()?;
    // The end is stdin closing (the test drops its end), read on a thread of its own.
    let closed = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&closed);
    std::thread::spawn(move || {
        let _ = std::io::stdin().read_to_end(&mut Vec::new());
        flag.store(true, Ordering::Release);
    });
    let mut taken = 0u64;
    while !closed.load(Ordering::Acquire) {
        while ipc::next(&sub)?.is_some() {
            taken += 1;
        }
        std::thread::sleep(DRAIN_EVERY);
    }
    Ok(taken)
}
