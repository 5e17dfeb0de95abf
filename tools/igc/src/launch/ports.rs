//! The launcher's own iceoryx2 side of a run: its node, a view of the four topics and of every
//! wake service (to see when all ports are connected), the notifier for START and STOP, the
//! heartbeat watches, and iceoryx2's cleanup of dead nodes.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use igc::msg::{self, service, ActuatorMsg, FieldMsg, SetpointMsg, StateMsg};
use igc_runtime::heartbeat::Watch;
use igc_runtime::ipc::{self, process, topology, Res, Topic, Waker};

pub struct Ports {
    run: String,
    // Fields drop in this order: every port before the node that made it.
    pub waker: Waker,
    wake_services: Vec<iceoryx2::service::port_factory::event::PortFactory<ipc::Svc>>,
    state: Topic<StateMsg>,
    field: Topic<FieldMsg>,
    setpoint: Topic<SetpointMsg>,
    actuator: Topic<ActuatorMsg>,
    node: Node<ipc::Svc>,
}

impl Ports {
    /// Opens the launcher's node before any child, so that it sees every port they open.
    /// What a set killed with `kill -9` left behind (this run id's or another's) goes first.
    pub fn open(run: &str) -> Res<Ports> {
        remove_dead_nodes();
        // The launcher handles SIGINT/SIGTERM itself: iceoryx2 must not take them over.
        let node = ipc::node(run, "launch")?;
        let wake_services = process::ALL
            .iter()
            .map(|p| ipc::wake_service(&node, run, p))
            .collect::<Result<_, _>>()?;
        Ok(Ports {
            run: run.to_string(),
            waker: Waker::new(&node, run, &process::ALL)?,
            wake_services,
            state: ipc::topic(&node, run, service::STATE)?,
            field: ipc::topic(&node, run, service::FIELD)?,
            setpoint: ipc::topic(&node, run, service::SETPOINT)?,
            actuator: ipc::topic(&node, run, service::ACTUATOR)?,
            node,
        })
    }

    /// Every publisher, subscriber and wake-up listener of the set is there.
    pub fn connected(&self) -> bool {
        topic_connected(&self.state, service::STATE)
            && topic_connected(&self.field, service::FIELD)
            && topic_connected(&self.setpoint, service::SETPOINT)
            && topic_connected(&self.actuator, service::ACTUATOR)
            && self
                .wake_services
                .iter()
                .all(|w| w.dynamic_config().number_of_listeners() >= 1)
    }

    /// A watch on the heartbeats of `process`, opened before the process starts.
    pub fn watch(&self, process: &str) -> Res<Watch> {
        Watch::new(&self.node, &self.run, process)
    }
}

fn topic_connected<T: msg::Wire>(topic: &Topic<T>, name: &str) -> bool {
    let subscribers = topology::SUBSCRIBERS
        .iter()
        .find(|(t, _)| *t == name)
        .map_or(0, |(_, s)| s.len());
    let dc = topic.dynamic_config();
    dc.number_of_publishers() >= 1 && dc.number_of_subscribers() >= subscribers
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
    let node_prefix = format!("igc-{run}-");
    let service_prefix = format!("igc/{run}/");
    let mut left = Vec::new();
    Node::<ipc::Svc>::list(config, |state| {
        match state {
            NodeState::Dead(view) => {
                let _ = view.try_remove_stale_resources();
            }
            NodeState::Alive(view) => {
                if let Some(d) = view.details() {
                    if d.name().as_str().starts_with(&node_prefix) {
                        left.push(format!("node {}", d.name().as_str()));
                    }
                }
            }
            _ => {}
        }
        CallbackProgression::Continue
    })?;
    ipc::Svc::list(config, |s| {
        let name = s.static_details.name().as_str();
        if name.starts_with(&service_prefix) {
            left.push(format!("service {name}"));
        }
        CallbackProgression::Continue
    })?;
    Ok(left)
}
