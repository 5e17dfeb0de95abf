//! The topics the gateway can carry, their Zenoh keys, and which way each goes for a part of a
//! split set.

use iceoryx2::prelude::EventId;
use igc::msg::service;
use std::fmt;

/// A topic of the run (a publish-subscribe service `igc/<run>/<topic>`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    /// The plant's states (`igc/<run>/state`).
    State,
    /// Guidance's field samples.
    Field,
    /// The outer loop's setpoints.
    Setpoint,
    /// The inner loop's commands.
    Actuator,
    /// The live parameter changes in force (`igc/<run>/params`).
    Params,
    /// A ground station's parameter requests (`igc/<run>/params/request`).
    ParamRequest,
    /// The recorder's heartbeats (`igc/<run>/heartbeat/recorder`): in lockstep the plant
    /// paces itself to the recorder's progress, which crosses the link to it.
    RecorderBeat,
}

impl Topic {
    /// Every topic, in the order of the flags' help.
    pub const ALL: [Topic; 7] = [
        Topic::State,
        Topic::Field,
        Topic::Setpoint,
        Topic::Actuator,
        Topic::Params,
        Topic::ParamRequest,
        Topic::RecorderBeat,
    ];

    /// The name in flags and keys (`params/request` for the requests).
    pub fn name(self) -> &'static str {
        self.service().trim_start_matches("igc/")
    }

    /// The iceoryx2 service, without the run (`igc::msg::service`).
    pub fn service(self) -> &'static str {
        match self {
            Topic::State => service::STATE,
            Topic::Field => service::FIELD,
            Topic::Setpoint => service::SETPOINT,
            Topic::Actuator => service::ACTUATOR,
            Topic::Params => service::PARAMS,
            Topic::ParamRequest => service::PARAM_REQUEST,
            Topic::RecorderBeat => "igc/heartbeat/recorder",
        }
    }

    /// The topic named `s` (as [`Topic::name`] says it); an error lists the names.
    pub fn parse(s: &str) -> Result<Topic, String> {
        Topic::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown topic `{s}`: expected one of {}",
                    Topic::ALL.map(Topic::name).join(", ")
                )
            })
    }
}

impl fmt::Display for Topic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The Zenoh key of `topic` in run `run`: `igc/<run>/<topic>`. A run id is ASCII letters,
/// digits, `-` and `_` (`igc_runtime::args::check_run_id`), so the key has no wildcard.
pub fn key(run: &str, topic: Topic) -> String {
    format!("igc/{run}/{}", topic.name())
}

/// `state,params`: a comma-separated list of topics, each at most once (empty: none).
pub fn parse_list(s: &str) -> Result<Vec<Topic>, String> {
    let mut v: Vec<Topic> = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let t = Topic::parse(part)?;
        if v.contains(&t) {
            return Err(format!("topic `{t}` is given twice"));
        }
        v.push(t);
    }
    Ok(v)
}

pub use igc_runtime::part::Part;

/// Which way each topic goes for a part.
pub trait Routes {
    /// The topics this part sends to the other.
    fn exports(self) -> Vec<Topic>;
    /// The topics this part takes from the other.
    fn imports(self) -> Vec<Topic>;
}

impl Routes for Part {
    /// What this part's gateway sends to the other part: what its own processes publish and
    /// the other part's processes read.
    fn exports(self) -> Vec<Topic> {
        match self {
            // Guidance, outer and recorder read states; the recorder reads commands and params.
            Part::Vehicle => vec![Topic::State, Topic::Actuator, Topic::Params],
            // The inner loop reads setpoints; the plant's slot reads parameter requests.
            // (`field` stays on the ground: only the outer loop and the recorder read it.)
            // The recorder's progress, which the plant paces itself to in lockstep.
            Part::Ground => vec![Topic::Setpoint, Topic::ParamRequest, Topic::RecorderBeat],
        }
    }

    /// What it receives: what the other part exports.
    fn imports(self) -> Vec<Topic> {
        self.other().exports()
    }
}

/// The processes a producer of `topic` wakes when it publishes a sample (`runtime/src/executor`):
/// the plant wakes the inner loop at every state and the outer loop (with guidance) at every
/// outer tick; the outer loop wakes the inner one with each setpoint. Topics read by polling wake
/// no one.
pub fn woken_by(topic: Topic) -> &'static [&'static str] {
    use igc_runtime::ipc::process;
    match topic {
        Topic::State => &[process::INNER, process::OUTER],
        Topic::Field => &[process::OUTER],
        Topic::Setpoint => &[process::INNER],
        Topic::Actuator => &[process::PLANT],
        Topic::Params | Topic::ParamRequest | Topic::RecorderBeat => &[],
    }
}

/// The wake-up services the gateway listens on for its exports: those of the processes its
/// exported topics' producers wake that do not run on this part (`part`: `None`, any of them).
/// Such a wake-up tells the gateway that a sample is ready as it would have told the consumer:
/// on the vehicle, the plant's outer tick (the state the outer loop computes from); on the
/// ground, the outer loop's setpoint. Samples that wake no absent process (the states between
/// ticks, the commands, the parameters) go at the gateway's next poll.
pub fn stand_ins(part: Option<Part>, exports: &[Topic]) -> Vec<&'static str> {
    let mut v: Vec<&'static str> = Vec::new();
    for &t in exports {
        for &p in woken_by(t) {
            let here = part.is_some_and(|part| part.processes().contains(&p));
            if !here && !v.contains(&p) {
                v.push(p);
            }
        }
    }
    v
}

/// The local processes woken when an imported sample of `topic` is published into the run, and
/// with which event: those the producer would have woken had it been on this host
/// (`runtime/src/executor`). States also raise the outer tick on every `divider`-th state
/// (see [`wakes`]).
pub fn consumer_of(topic: Topic) -> Option<(&'static str, EventId)> {
    use igc_runtime::ipc::{process, wake};
    let (p, e) = match topic {
        Topic::State => (process::INNER, wake::STATE),
        Topic::Field => (process::OUTER, wake::FIELD),
        Topic::Setpoint => (process::INNER, wake::SETPOINT),
        Topic::Actuator => (process::PLANT, wake::ACTUATOR),
        // Read by polling (the plant's slot drains requests each step, observers each drain).
        Topic::Params | Topic::ParamRequest | Topic::RecorderBeat => return None,
    };
    Some((p, e))
}

/// The wake-ups an imported sample of `topic` (sequence number `seq`) owes: its consumer's,
/// and for a state on every `divider`-th one the outer tick, as the plant raises it (without
/// allocating: this runs for every imported sample).
pub fn wakes(
    topic: Topic,
    seq: u64,
    divider: u64,
) -> impl Iterator<Item = (&'static str, EventId)> {
    use igc_runtime::ipc::{process, wake};
    let tick = topic == Topic::State && divider > 0 && seq.is_multiple_of(divider);
    let ticks = [
        (process::GUIDANCE, wake::OUTER_TICK),
        (process::OUTER, wake::OUTER_TICK),
    ];
    consumer_of(topic)
        .into_iter()
        .chain(ticks.into_iter().filter(move |_| tick))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_part_stands_in_for_the_absent_consumer_of_what_it_exports() {
        use igc_runtime::ipc::process::{INNER, OUTER};
        let v = Part::Vehicle;
        assert_eq!(stand_ins(Some(v), &v.exports()), vec![OUTER]);
        let g = Part::Ground;
        assert_eq!(stand_ins(Some(g), &g.exports()), vec![INNER]);
        assert_eq!(stand_ins(None, &[Topic::State]), vec![INNER, OUTER]);
        assert!(stand_ins(None, &[Topic::Params, Topic::RecorderBeat]).is_empty());
    }

    #[test]
    fn topic_names_are_the_service_names_and_parse_back() {
        for t in Topic::ALL {
            assert_eq!(Topic::parse(t.name()), Ok(t));
            assert_eq!(format!("igc/{}", t.name()), t.service());
        }
        assert_eq!(key("r1", Topic::ParamRequest), "igc/r1/params/request");
        assert_eq!(key("r1", Topic::State), "igc/r1/state");
    }

    #[test]
    fn lists_are_checked_and_name_the_bad_entry() {
        assert_eq!(
            parse_list("state, params"),
            Ok(vec![Topic::State, Topic::Params])
        );
        assert_eq!(parse_list(""), Ok(vec![]));
        let e = parse_list("state,stat").unwrap_err();
        assert!(e.contains("`stat`") && e.contains("setpoint"), "{e}");
        assert!(parse_list("state,state").unwrap_err().contains("twice"));
    }

    #[test]
    fn the_parts_export_what_the_other_imports_and_nothing_twice() {
        for p in [Part::Vehicle, Part::Ground] {
            assert_eq!(p.imports(), p.other().exports());
            assert!(p.exports().iter().all(|t| !p.imports().contains(t)));
        }
        assert!(Part::Vehicle.imports().contains(&Topic::Setpoint));
        assert!(Part::Ground.imports().contains(&Topic::State));
    }

    #[test]
    fn a_state_wakes_the_inner_loop_and_on_a_tick_guidance_and_outer() {
        assert_eq!(wakes(Topic::State, 3, 10).count(), 1);
        let w: Vec<_> = wakes(Topic::State, 20, 10).collect();
        assert_eq!(w.len(), 3);
        assert!(w.iter().any(|(p, _)| *p == "guidance"));
    }
}
