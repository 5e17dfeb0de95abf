//! The link between the two parts of a split set, as Zenoh liveliness tokens:
//!
//! - `igc/<run>/part/<part>`: this part's gateway is up (declared at its start, gone with its
//!   session: Zenoh undeclares it when the session closes or the transport to it is lost);
//! - `igc/<run>/ready/<part>`: every local port of the part is connected (declared when the
//!   launcher says so, `wake::READY`);
//! - `igc/<run>/started/ground`: the ground part has started (its processes wait for states).
//!   The ground starts first, as soon as both parts are ready; the vehicle starts its clock
//!   once the ground has, so that its first state finds the outer loop waiting for it and the
//!   first setpoint comes within the inner loop's budget.
//!
//! The gateway watches the other part's two tokens of its own run, and the `part` tokens of
//! every run, so that a peer of another run is named rather than waited for.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use zenoh::sample::SampleKind;
use zenoh::Wait;

/// The liveliness token of a part's gateway: it is there.
pub fn part_key(run: &str, part: &str) -> String {
    format!("igc/{run}/part/{part}")
}

/// The liveliness token of a part whose processes are all connected.
pub fn ready_key(run: &str, part: &str) -> String {
    format!("igc/{run}/ready/{part}")
}

/// The liveliness token of a ground part that has started (the vehicle starts after it).
pub fn started_key(run: &str) -> String {
    format!("igc/{run}/started/ground")
}

/// The key that ends the run on both parts: put by the gateway whose part ended it.
pub fn stop_key(run: &str) -> String {
    format!("igc/{run}/stop")
}

/// The run id in `igc/<run>/part/<part>`, if the key is one.
fn run_of(key: &str, part: &str) -> Option<String> {
    let rest = key.strip_prefix("igc/")?;
    let run = rest.strip_suffix(&format!("/part/{part}"))?;
    (!run.is_empty() && !run.contains('/')).then(|| run.to_string())
}

/// What the gateway knows of the other part, updated by Zenoh's threads.
#[derive(Debug, Default)]
pub struct Peer {
    present: AtomicBool,
    ready: AtomicBool,
    /// Times the other part's gateway went away (its token deleted).
    lost: AtomicU64,
    /// The ground part has started (seen by the vehicle's gateway).
    ground_started: AtomicBool,
    /// A gateway of the other part seen for another run (the first one).
    other_run: Mutex<Option<String>>,
}

impl Peer {
    /// The other part's gateway is there.
    pub fn present(&self) -> bool {
        self.present.load(Ordering::Acquire)
    }
    /// The other part is ready (every process connected).
    pub fn ready(&self) -> bool {
        self.ready.load(Ordering::Acquire)
    }
    /// The ground part has started.
    pub fn ground_started(&self) -> bool {
        self.ground_started.load(Ordering::Acquire)
    }
    /// Times the other part's gateway went away.
    pub fn lost(&self) -> u64 {
        self.lost.load(Ordering::Relaxed)
    }
    /// The run of a gateway of the other part seen for another run.
    pub fn other_run(&self) -> Option<String> {
        self.other_run.lock().map_or(None, |r| r.clone())
    }
}

/// This part's tokens and its watch on the other part; dropping it undeclares everything.
pub struct Link {
    /// What is known of the other part.
    pub peer: Arc<Peer>,
    _present: zenoh::liveliness::LivelinessToken,
    ready: Option<zenoh::liveliness::LivelinessToken>,
    started: Option<zenoh::liveliness::LivelinessToken>,
    _watch: Vec<zenoh::pubsub::Subscriber<()>>,
    run: String,
    part: &'static str,
}

impl Link {
    /// Declares `igc/<run>/part/<part>` and watches `other`'s tokens.
    pub fn open(
        session: &zenoh::Session,
        run: &str,
        part: &'static str,
        other: &'static str,
    ) -> Result<Link, String> {
        let peer = Arc::new(Peer::default());
        let liveliness = session.liveliness();
        let present = token(session, part_key(run, part))?;
        let mut watch = Vec::new();
        {
            let (peer, own_run) = (peer.clone(), run.to_string());
            let key = format!("igc/*/part/{other}");
            watch.push(
                liveliness
                    .declare_subscriber(key.clone())
                    .history(true)
                    .callback(move |s| {
                        let Some(run) = run_of(s.key_expr().as_str(), other) else {
                            return;
                        };
                        let put = s.kind() == SampleKind::Put;
                        if run == own_run {
                            let was = peer.present.swap(put, Ordering::AcqRel);
                            if was && !put {
                                peer.lost.fetch_add(1, Ordering::Relaxed);
                                // A gateway that comes back declares its readiness anew.
                                peer.ready.store(false, Ordering::Release);
                            }
                        } else if put {
                            if let Ok(mut r) = peer.other_run.lock() {
                                r.get_or_insert(run);
                            }
                        }
                    })
                    .wait()
                    .map_err(|e| format!("watching {key}: {}", crate::in_words(&e)))?,
            );
        }
        {
            let peer = peer.clone();
            let key = ready_key(run, other);
            watch.push(
                liveliness
                    .declare_subscriber(key.clone())
                    .history(true)
                    .callback(move |s| {
                        peer.ready
                            .store(s.kind() == SampleKind::Put, Ordering::Release);
                    })
                    .wait()
                    .map_err(|e| format!("watching {key}: {}", crate::in_words(&e)))?,
            );
        }
        if other == "ground" {
            let peer = peer.clone();
            let key = started_key(run);
            watch.push(
                liveliness
                    .declare_subscriber(key.clone())
                    .history(true)
                    .callback(move |s| {
                        if s.kind() == SampleKind::Put {
                            peer.ground_started.store(true, Ordering::Release);
                        }
                    })
                    .wait()
                    .map_err(|e| format!("watching {key}: {}", crate::in_words(&e)))?,
            );
        }
        Ok(Link {
            peer,
            _present: present,
            ready: None,
            started: None,
            _watch: watch,
            run: run.to_string(),
            part,
        })
    }

    /// Says that the ground part has started (once; the ground's gateway only).
    pub fn declare_started(&mut self, session: &zenoh::Session) -> Result<(), String> {
        if self.started.is_none() {
            self.started = Some(token(session, started_key(&self.run))?);
        }
        Ok(())
    }

    /// Says that every local port of this part is connected (once).
    pub fn declare_ready(&mut self, session: &zenoh::Session) -> Result<(), String> {
        if self.ready.is_none() {
            self.ready = Some(token(session, ready_key(&self.run, self.part))?);
        }
        Ok(())
    }
}

/// A liveliness token on `key`, alive until dropped (or the session goes).
fn token(
    session: &zenoh::Session,
    key: String,
) -> Result<zenoh::liveliness::LivelinessToken, String> {
    session
        .liveliness()
        .declare_token(key.clone())
        .wait()
        .map_err(|e| {
            format!(
                "declaring the liveliness token {key}: {}",
                crate::in_words(&e)
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_run_is_read_from_a_part_key_and_nothing_else() {
        assert_eq!(
            run_of("igc/r1-x/part/vehicle", "vehicle").as_deref(),
            Some("r1-x")
        );
        assert_eq!(run_of("igc/r1/part/ground", "vehicle"), None);
        assert_eq!(run_of("igc/r1/ready/vehicle", "vehicle"), None);
        assert_eq!(run_of("igc//part/vehicle", "vehicle"), None);
        assert_eq!(run_of("igc/a/b/part/vehicle", "vehicle"), None);
        assert_eq!(part_key("r1", "ground"), "igc/r1/part/ground");
        assert_eq!(stop_key("r1"), "igc/r1/stop");
    }
}
