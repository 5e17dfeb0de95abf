//! What the bridge did: the link's counters on stderr and in `OUT/hil.json`.

use crate::link::Totals;
use igc::scenario::{ActuatorOutput, PeerIds};
use igc_mavlink::hil::{self, Counters, PeerHeard, StateSource};
use igc_mavlink::state_filter::FilterReport;
use igc_runtime::ipc::Res;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

/// The fail-safe after a lost link.
#[derive(Debug, Default, Clone, Serialize)]
pub struct LinkLoss {
    pub reason: String,
    /// Plant time and sequence number of the last state received.
    pub t: f64,
    pub seq: u64,
    /// Wall time from the last state received to the detection, ms.
    pub detected_after_ms: f64,
    /// States republished with LINK_LOST, commands not sent.
    pub republished: u64,
    pub withheld_commands: u64,
}

#[derive(Debug, Default, Serialize)]
pub struct Report {
    pub link: String,
    pub state_source: StateSource,
    pub counters: Counters,
    pub ignored: u64,
    pub states_published: u64,
    /// Commands sent to the peer (the command guard's idle ones included).
    pub commands_sent: u64,
    pub messages_sent: u64,
    pub heartbeats_received: u64,
    /// `MAV_CMD_SET_MESSAGE_INTERVAL` requests for the state message (sent until one came).
    pub interval_requests: u64,
    /// The peer's system and component ids, configured or first heard (`hil.peer_ids`).
    pub peer: Option<PeerHeard>,
    /// The peer's stamp of its first state, us: plant time is its stamps less this.
    pub time_base_usec: Option<u64>,
    /// Every message taken from the peer, by name.
    pub messages_received: BTreeMap<String, u64>,
    /// Of those, what the set does not use (all but the state message in use and
    /// HEARTBEAT, and `HIL_SENSOR` and `HIL_GPS` with the estimator): counted, not an error.
    /// Without the estimator `HIL_SENSOR` and `HIL_GPS` are parsed into samples
    /// (`counters.sensor_samples`, `counters.gnss_samples`) and not flown on.
    pub unused_messages: BTreeMap<String, u64>,
    /// How the run ended, when not by a lost link or a failure.
    pub end: Option<String>,
    /// Lockstep: state received -> its command sent (the stack's response), mean and max, us.
    pub response_mean_us: f64,
    pub response_max_us: f64,
    /// Lockstep: command sent -> next state received (the link and the peer's step), us.
    pub round_trip_mean_us: f64,
    pub round_trip_max_us: f64,
    pub link_lost: Option<LinkLoss>,
    /// `hil.state_filter = "estimator"`: what the bridge gave the estimator of the peer's
    /// sensors (the filter's own counts: `estimator.json`).
    pub sensors: Option<crate::sensors::SensorsReport>,
    /// Torque mode's `HIL_ACTUATOR_CONTROLS` convention and PX4's `THR_MDL_FAC`.
    pub actuator_output: ActuatorOutput,
    pub thrust_model_factor: f64,
    /// `hil.state_filter`: its parameters, steady-state gains and measured latency.
    pub state_filter: FilterReport,
    #[serde(skip)]
    pub response: Stat,
    #[serde(skip)]
    pub round_trip: Stat,
}

/// Mean and max of a wall-time interval.
#[derive(Debug, Default, Clone, Copy)]
pub struct Stat {
    n: u64,
    sum_us: f64,
    max_us: f64,
}

impl Stat {
    pub fn add(&mut self, d: Duration) {
        let us = d.as_secs_f64() * 1e6;
        self.n += 1;
        self.sum_us += us;
        self.max_us = self.max_us.max(us);
    }

    fn mean_us(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum_us / self.n as f64
        }
    }
}

impl Report {
    pub fn new(link: &str, state_source: StateSource) -> Report {
        Report {
            link: link.to_string(),
            state_source,
            ..Report::default()
        }
    }

    /// Completes the report with the link's `totals`, says it on stderr, writes `out/hil.json`.
    pub fn write(&mut self, totals: Totals, out: &Path) -> Res<()> {
        let c = totals.counters;
        self.counters = c;
        self.ignored = c.ignored();
        self.heartbeats_received = c.heartbeats;
        self.messages_sent = totals.messages_sent;
        self.interval_requests = totals.interval_requests;
        self.peer = totals.peer;
        self.time_base_usec = totals.time_base_usec;
        let mut used = vec![hil::state_message_name(self.state_source), "HEARTBEAT"];
        if self.sensors.is_some() {
            used.extend(["HIL_SENSOR", "HIL_GPS"]);
        }
        for (name, n) in &totals.messages {
            self.messages_received.insert(name.to_string(), *n);
            if !used.contains(name) {
                self.unused_messages.insert(name.to_string(), *n);
            }
        }
        self.response_mean_us = self.response.mean_us();
        self.response_max_us = self.response.max_us;
        self.round_trip_mean_us = self.round_trip.mean_us();
        self.round_trip_max_us = self.round_trip.max_us;
        igc::say!(
            "hil: link {}: {} states accepted, {} commands sent; ignored {} (bad frames {}, \
             MAVLink 1 {}, unparseable {}, wrong system {}, invalid values {}, out of order {}, \
             unsupported frame {}), garbage bytes {}",
            self.link,
            c.states,
            self.commands_sent,
            c.ignored(),
            c.bad_frames,
            c.mavlink1,
            c.unparseable,
            c.wrong_system,
            c.invalid_values,
            c.out_of_order,
            c.unsupported_frame,
            c.garbage_bytes
        );
        if let Some(p) = self.peer {
            let unused: Vec<String> = self
                .unused_messages
                .iter()
                .map(|(name, n)| format!("{name} {n}"))
                .collect();
            igc::say!(
                "hil: peer system {} component {} ({}); not used (counted): {}",
                p.system_id,
                p.component_id,
                match p.ids {
                    PeerIds::Configured => "configured",
                    PeerIds::FirstHeard => "first heard",
                },
                if unused.is_empty() {
                    "nothing".to_string()
                } else {
                    unused.join(", ")
                }
            );
        }
        std::fs::create_dir_all(out)?;
        let path = out.join("hil.json");
        std::fs::write(&path, serde_json::to_string_pretty(self)? + "\n")
            .map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_has_the_means_and_counters_it_was_given() {
        let out = std::env::temp_dir().join(format!("igc-hil-report-{}", std::process::id()));
        let mut report = Report::new("tcpout:127.0.0.1:4560", StateSource::Odometry);
        report.response.add(Duration::from_micros(10));
        report.response.add(Duration::from_micros(30));
        report.states_published = 3;
        let totals = Totals {
            counters: Counters {
                states: 3,
                wrong_system: 2,
                ..Counters::default()
            },
            messages_sent: 5,
            messages: [("ODOMETRY", 3), ("HEARTBEAT", 1), ("SYSTEM_TIME", 2)]
                .into_iter()
                .collect(),
            ..Totals::default()
        };
        report.write(totals, &out).unwrap();
        let text = std::fs::read_to_string(out.join("hil.json")).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["states_published"], 3);
        assert_eq!(v["messages_sent"], 5);
        assert_eq!(v["ignored"], 2);
        assert!(
            (v["response_mean_us"].as_f64().unwrap() - 20.0).abs() < 1e-9,
            "{v}"
        );
        assert!(
            (v["response_max_us"].as_f64().unwrap() - 30.0).abs() < 1e-9,
            "{v}"
        );
        assert_eq!(v["round_trip_mean_us"], 0.0, "no samples: zero, not NaN");
        assert!(v["link_lost"].is_null());
        assert_eq!(v["messages_received"]["ODOMETRY"], 3);
        let unused = v["unused_messages"].as_object().unwrap();
        assert_eq!(unused.len(), 1, "{v}");
        assert_eq!(unused["SYSTEM_TIME"], 2);
        let _ = std::fs::remove_dir_all(&out);
    }
}
