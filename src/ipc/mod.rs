//! The shared-memory edge: iceoryx2 services, the real-time daemon around the controller,
//! and the simulated robot driver and Mocap as separate processes.

pub mod daemon;
pub mod launch;
pub mod messages;
pub mod session;
pub mod sim;

use std::fmt::Debug;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

/// Errors at the IPC edge, as messages that name the service at fault.
pub type IpcResult<T> = Result<T, String>;

/// Removes what dead processes left in shared memory (a killed peer's ports), so that a
/// restarted peer can take their place.
pub fn clean_dead_nodes() {
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

pub fn node(name: &str) -> IpcResult<Node<ipc::Service>> {
    let n: NodeName = name
        .try_into()
        .map_err(|e| format!("node name {name:?}: {e:?}"))?;
    NodeBuilder::new()
        .name(&n)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| format!("cannot create the iceoryx2 node {name}: {e:?}"))
}

/// Opens (or creates) a publish–subscribe service with the settings every robcap process
/// uses for it, so that any start order works. `max_publishers` = 1 makes a second
/// publisher (a second daemon) fail.
fn service<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    max_publishers: usize,
) -> IpcResult<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>>
{
    let sn: ServiceName = name
        .try_into()
        .map_err(|e| format!("service name {name:?}: {e:?}"))?;
    node.service_builder(&sn)
        .publish_subscribe::<T>()
        .max_publishers(max_publishers)
        .max_subscribers(8)
        .history_size(0)
        .subscriber_max_buffer_size(16)
        .open_or_create()
        .map_err(|e| format!("service {name}: {e:?} (a peer built with another message schema, or with other service settings?)"))
}

pub fn publisher<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    max_publishers: usize,
) -> IpcResult<Publisher<ipc::Service, T, ()>> {
    service::<T>(node, name, max_publishers)?.publisher_builder().create().map_err(|e| format!("service {name}: cannot publish: {e:?} (another process already publishes here — is a second instance running?)"))
}

pub fn subscriber<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    max_publishers: usize,
) -> IpcResult<Subscriber<ipc::Service, T, ()>> {
    service::<T>(node, name, max_publishers)?
        .subscriber_builder()
        .create()
        .map_err(|e| format!("service {name}: cannot subscribe: {e:?}"))
}

/// The latest of everything waiting on a subscriber (older samples are dropped: a control
/// loop wants the newest state).
pub fn latest<T: Debug + ZeroCopySend + Copy + 'static>(
    sub: &Subscriber<ipc::Service, T, ()>,
) -> Option<T> {
    let mut last = None;
    while let Ok(Some(s)) = sub.receive() {
        last = Some(*s);
    }
    last
}
