//! Who holds a port: the processes behind a service's publishers and servers, as iceoryx2
//! lists them (`dynreg status`, and the error naming who took a single-writer slot).

use core::fmt::Debug;

use dynreg_messages::service::{ControlService, Topic};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use super::{ControlFactory, DataFactory, Payload, Ports, PortsError, Svc};

/// A process holding a port of a service, as iceoryx2 lists it (`dynreg status` shows who
/// writes each single-writer topic).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortHolder {
    /// The node's name (`dynreg.<instance>.<stage>` for dynreg processes), when readable.
    pub node: Option<String>,
    /// The node's process.
    pub pid: Option<u32>,
    /// False when the process died without releasing the port (iceoryx2 cleans it up when
    /// the next process opens the service).
    pub alive: bool,
}

impl core::fmt::Display for PortHolder {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.node.as_deref().unwrap_or("an unnamed node"))?;
        if let Some(pid) = self.pid {
            write!(f, " (pid {pid})")?;
        }
        if !self.alive {
            f.write_str(" (dead)")?;
        }
        Ok(())
    }
}

pub(super) fn holders_text(holders: &[PortHolder]) -> String {
    if holders.is_empty() {
        return "another process".into();
    }
    holders
        .iter()
        .map(|h| h.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The processes behind `node_ids` among a service's nodes.
pub(super) fn holders_of<F: PortFactory<Service = Svc>>(
    factory: &F,
    node_ids: &[iceoryx2::identifiers::UniqueNodeId],
) -> Vec<PortHolder> {
    let mut holders = Vec::new();
    // A failed listing leaves the holders unnamed; the caller still reports the port taken.
    let _ = factory.nodes(|state| {
        let (id, details, alive) = match &state {
            NodeState::Alive(v) => (*v.id(), v.details().clone(), true),
            NodeState::Dead(v) => (*v.id(), v.details().clone(), false),
            NodeState::Inaccessible(id) | NodeState::Undefined(id) => (*id, None, false),
        };
        if node_ids.contains(&id) {
            holders.push(PortHolder {
                node: details.as_ref().map(|d| d.name().to_string()),
                pid: details.as_ref().map(|d| d.process_id().value() as u32),
                alive,
            });
        }
        CallbackProgression::Continue
    });
    holders
}

pub(super) fn publisher_holders<T: Payload>(data: &DataFactory<T>) -> Vec<PortHolder> {
    let mut ids = Vec::new();
    data.dynamic_config().list_publishers(|d| {
        ids.push(d.node_id);
        CallbackProgression::Continue
    });
    holders_of(data, &ids)
}

pub(super) fn server_holders(factory: &ControlFactory) -> Vec<PortHolder> {
    let mut ids = Vec::new();
    factory.dynamic_config().list_servers(|d| {
        ids.push(d.node_id);
        CallbackProgression::Continue
    });
    holders_of(factory, &ids)
}

impl Ports {
    /// The processes holding a publisher on `topic` (`T` is the topic's payload type).
    pub fn publishers<T: Payload>(&self, topic: Topic) -> Result<Vec<PortHolder>, PortsError> {
        let (_, data) = self.data_service::<T>(topic)?;
        Ok(publisher_holders(&data))
    }

    /// The processes holding the server of a control service.
    pub fn servers(&self, which: ControlService) -> Result<Vec<PortHolder>, PortsError> {
        let (_, factory) = self.control_service(which)?;
        Ok(server_holders(&factory))
    }
}
