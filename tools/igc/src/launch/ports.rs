//! The launcher's own iceoryx2 side of a run: its claim on the run id, its node, a view of the
//! four topics and of every wake service (to see when all ports are connected), the notifier
//! for START and STOP, the heartbeat watches, and iceoryx2's cleanup of dead nodes.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventCreateError;
use iceoryx2::service::port_factory::event::PortFactory as EventService;
use igc::msg::{self, service, ActuatorMsg, FieldMsg, SensorMsg, SetpointMsg, StateMsg};
use igc_runtime::error::Context;
use igc_runtime::heartbeat::Watch;
use igc_runtime::ipc::{self, process, topology, Inbox, Res, Topic, Waker};
use igc_runtime::part::{Part, GATEWAY};

/// The launcher's node name within its run.
const LAUNCH: &str = "launch";

/// Every node a run's processes make (`igc-<run>-<name>`): the six, the launcher, telemetry,
/// and the bridge's reader thread (`processes/hil/src/link.rs`). The leftovers check matches
/// names exactly: a prefix would take run `a-b`'s nodes for run `a`'s.
const RUN_NODES: [&str; 10] = [
    process::PLANT,
    process::ESTIMATOR,
    process::GUIDANCE,
    process::OUTER,
    process::INNER,
    process::RECORDER,
    LAUNCH,
    super::GCS,
    "plant-link",
    GATEWAY,
];

pub struct Ports {
    run: String,
    /// The part of a split set this launch runs (`None`: the whole set).
    part: Option<Part>,
    /// Split set: the gateway says here when the other part is ready (`wake::LINK_UP`).
    pub inbox: Option<Inbox>,
    // Fields drop in this order: every port before the node that made it.
    pub waker: Waker,
    wake_services: Vec<iceoryx2::service::port_factory::event::PortFactory<ipc::Svc>>,
    state: Topic<StateMsg>,
    field: Topic<FieldMsg>,
    setpoint: Topic<SetpointMsg>,
    actuator: Topic<ActuatorMsg>,
    /// `igc/sensors` when the set flies on its estimator (its one subscriber: the estimator),
    /// and `igc/truth` when the plant's slot publishes its truth (the recorder).
    sensors: Option<Topic<SensorMsg>>,
    truth: Option<Topic<StateMsg>>,
    /// Held for the whole run: only one launch at a time has the run id.
    _claim: EventService<ipc::Svc>,
    node: Node<ipc::Svc>,
}

impl Ports {
    /// Opens the launcher's node before any child, so that it sees every port they open.
    /// What a set killed with `kill -9` left behind (this run id's or another's) goes first.
    /// Fails at once, naming the other launch, if the run id is in use.
    /// `part`: one part of a split set, whose `members` are its processes and its gateway.
    /// `sensed`: the plant's slot publishes `igc/sensors` (and `igc/truth`), the estimator
    /// the states.
    pub fn open(
        run: &str,
        part: Option<Part>,
        members: &[&'static str],
        sensed: super::Sensed,
    ) -> Res<Ports> {
        remove_dead_nodes();
        // The launcher handles SIGINT/SIGTERM itself: iceoryx2 must not take them over.
        let node = ipc::node(run, LAUNCH)?;
        let claim = claim_run(&node, run)?;
        // Those that listen for START and STOP (telemetry is not woken: nothing waits for it).
        let woken: Vec<&'static str> = members
            .iter()
            .copied()
            .filter(|&p| p != super::GCS)
            .collect();
        let wake_services = woken
            .iter()
            .map(|p| ipc::wake_service(&node, run, p))
            .collect::<Result<_, _>>()?;
        let inbox = match part {
            Some(_) => Some(Inbox::new(&node, run, LAUNCH)?),
            None => None,
        };
        Ok(Ports {
            run: run.to_string(),
            part,
            inbox,
            waker: Waker::new(&node, run, &woken)?,
            wake_services,
            state: ipc::topic(&node, run, service::STATE)?,
            field: ipc::topic(&node, run, service::FIELD)?,
            setpoint: ipc::topic(&node, run, service::SETPOINT)?,
            actuator: ipc::topic(&node, run, service::ACTUATOR)?,
            sensors: sensed
                .estimator
                .then(|| ipc::topic(&node, run, service::SENSORS))
                .transpose()?,
            truth: sensed
                .truth
                .then(|| ipc::topic(&node, run, service::TRUTH))
                .transpose()?,
            _claim: claim,
            node,
        })
    }

    /// Every publisher, subscriber and wake-up listener of the set is there.
    pub fn connected(&self) -> bool {
        topic_connected(&self.state, service::STATE, self.part)
            && topic_connected(&self.field, service::FIELD, self.part)
            && topic_connected(&self.setpoint, service::SETPOINT, self.part)
            && topic_connected(&self.actuator, service::ACTUATOR, self.part)
            && self.sensors.as_ref().is_none_or(one_to_one)
            && self.truth.as_ref().is_none_or(one_to_one)
            && self
                .wake_services
                .iter()
                .all(|w| w.dynamic_config().number_of_listeners() >= 1)
    }

    /// The part of a split set this launch runs (`None`: the whole set).
    pub fn part(&self) -> Option<Part> {
        self.part
    }

    /// A watch on the heartbeats of `process`, opened before the process starts.
    pub fn watch(&self, process: &str) -> Res<Watch> {
        Watch::new(&self.node, &self.run, process)
    }
}

/// `igc/<run>/launch`, created exclusively (iceoryx2 lets exactly one creator succeed): the
/// launch that has it owns the run id until its node goes (a killed launcher's with the
/// dead-node cleanup). A second launch with the same id fails here, before it starts anything.
fn claim_run(node: &Node<ipc::Svc>, run: &str) -> Res<EventService<ipc::Svc>> {
    let name = ipc::service_name(run, LAUNCH)?;
    match node.service_builder(&name).event().create() {
        Ok(claim) => Ok(claim),
        Err(
            EventCreateError::AlreadyExists | EventCreateError::IsBeingCreatedByAnotherInstance,
        ) => Err(in_use(node, run).into()),
        Err(e) => Err(e).context(format!("claiming the run id {run} (service {name})")),
    }
}

/// Run `run` is another launch's: which one.
fn in_use(own: &Node<ipc::Svc>, run: &str) -> String {
    let launcher = ipc::node_name(run, LAUNCH);
    let mut pids = Vec::new();
    let _ = Node::<ipc::Svc>::list(own.config(), |state| {
        if let NodeState::Alive(view) = state {
            let named = view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == launcher);
            if named && view.id() != own.id() {
                if let Ok(pid) = view.id().pid::<ipc::Svc>() {
                    pids.push(pid.value().to_string());
                }
            }
        }
        CallbackProgression::Continue
    });
    let holder = match pids.as_slice() {
        [] => "another launch (its launcher is gone: try again in a moment)".to_string(),
        _ => format!("another launch (launcher pid {})", pids.join(", ")),
    };
    format!(
        "run id {run} is in use by {holder}: give this launch another --run-id, or leave \
         --run-id out for a fresh one"
    )
}

/// A topic with its one publisher and its one subscriber.
fn one_to_one<T: msg::Wire>(topic: &Topic<T>) -> bool {
    let dc = topic.dynamic_config();
    dc.number_of_publishers() >= 1 && dc.number_of_subscribers() >= 1
}

fn topic_connected<T: msg::Wire>(topic: &Topic<T>, name: &str, part: Option<Part>) -> bool {
    let Some((publishers, subscribers)) = required(name, part) else {
        return true;
    };
    let dc = topic.dynamic_config();
    dc.number_of_publishers() >= publishers && dc.number_of_subscribers() >= subscribers
}

/// The publishers and subscribers of topic `name` a launch waits for; `None`: the topic has no
/// end in this part. In a part, the gateway stands in for the other part's processes: it
/// subscribes to a local topic that the other part reads, and publishes one that the other
/// part writes and this one reads.
fn required(name: &str, part: Option<Part>) -> Option<(usize, usize)> {
    let consumers = topology::SUBSCRIBERS
        .iter()
        .find(|(t, _)| *t == name)
        .map_or(&[][..], |(_, s)| *s);
    let Some(part) = part else {
        return Some((1, consumers.len()));
    };
    let here = |p: &str| part.processes().contains(&p);
    let producer_here = topology::PUBLISHER
        .iter()
        .any(|(t, p)| *t == name && here(p));
    let local = consumers.iter().filter(|p| here(p)).count();
    let remote = consumers.len() - local;
    match (producer_here, local) {
        (true, _) => Some((1, local + usize::from(remote > 0))),
        (false, 0) => None,
        (false, _) => Some((1, local)),
    }
}

/// iceoryx2's dead-node cleanup: the resources of every dead node are removed, so publishers
/// stop waiting on a dead subscriber's queues and a restarted process opens clean services.
pub fn remove_dead_nodes() {
    let config = iceoryx2::config::Config::global_config();
    let _ = Node::<ipc::Svc>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

/// After the run (the launcher's own ports closed): removes what dead nodes left and returns
/// the nodes and services of run `run` that are still there, which should be none.
pub fn leftovers(run: &str) -> Res<Vec<String>> {
    let config = iceoryx2::config::Config::global_config();
    let run_nodes = RUN_NODES.map(|p| ipc::node_name(run, p));
    let service_prefix = format!("igc/{run}/");
    let mut left = Vec::new();
    Node::<ipc::Svc>::list(config, |state| {
        match state {
            NodeState::Dead(view) => {
                let _ = view.try_remove_stale_resources();
            }
            NodeState::Alive(view) => {
                if let Some(d) = view.details() {
                    if run_nodes.iter().any(|n| n == d.name().as_str()) {
                        left.push(format!("node {}", d.name().as_str()));
                    }
                }
            }
            _ => {}
        }
        CallbackProgression::Continue
    })
    .context("listing the iceoryx2 nodes")?;
    ipc::Svc::list(config, |s| {
        let name = s.static_details.name().as_str();
        if name.starts_with(&service_prefix) {
            left.push(format!("service {name}"));
        }
        CallbackProgression::Continue
    })
    .context("listing the iceoryx2 services")?;
    Ok(left)
}

#[cfg(test)]
mod tests {
    use super::*;
    use igc::msg::service::*;

    #[test]
    fn a_part_waits_for_its_own_ends_and_the_gateway_in_place_of_the_other_part() {
        // The whole set: every subscriber of the topology.
        assert_eq!(required(STATE, None), Some((1, 4)));
        // Vehicle: the plant's states go to the inner loop and the gateway; setpoints come
        // from the gateway to the inner loop; fields never reach it.
        assert_eq!(required(STATE, Some(Part::Vehicle)), Some((1, 2)));
        assert_eq!(required(SETPOINT, Some(Part::Vehicle)), Some((1, 1)));
        assert_eq!(required(ACTUATOR, Some(Part::Vehicle)), Some((1, 2)));
        assert_eq!(required(FIELD, Some(Part::Vehicle)), None);
        // Ground: states from the gateway to guidance, outer and recorder; fields stay; the
        // outer loop's setpoints go to the recorder and the gateway.
        assert_eq!(required(STATE, Some(Part::Ground)), Some((1, 3)));
        assert_eq!(required(FIELD, Some(Part::Ground)), Some((1, 2)));
        assert_eq!(required(SETPOINT, Some(Part::Ground)), Some((1, 2)));
        assert_eq!(required(ACTUATOR, Some(Part::Ground)), Some((1, 1)));
    }
}
