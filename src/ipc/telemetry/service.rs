//! Opening the log services (`torqueloop/<exp>/<run>/log/…`) and the nodes
//! of their ends.

use core::fmt::Debug;
use std::time::Duration;

use iceoryx2::node::{Node, node_name::NodeName};
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::ipc::endpoint::open_retrying;
use crate::ipc::error::IpcError;
use crate::ipc::names::{MAX_NODES, Svc, service_name};

/// Batches a subscriber can hold (≥ 1.6 s at 10 kHz with full batches,
/// ≥ 1.2 s at any rate with the flush timer).
pub const SUBSCRIBER_BUFFER: usize = 256;
/// Subscribers per log service (the recorder and one live monitor).
pub const MAX_LOG_SUBSCRIBERS: usize = 2;
/// Publishers per log service (a restarted controller re-attaches while
/// the dead one is not yet cleaned up).
pub const MAX_LOG_PUBLISHERS: usize = 4;

/// How long a finishing forwarder waits for the recorder's acknowledgement.
pub const ACK_TIMEOUT: Duration = Duration::from_secs(2);

pub(in crate::ipc) fn open_log_service<T: ZeroCopySend + Debug + 'static>(
    node: &Node<Svc>,
    name: &str,
    buffer: usize,
) -> Result<PubSubFactory<Svc, T, ()>, IpcError> {
    let sname = service_name(name)?;
    open_retrying(name, Duration::from_millis(2), || {
        node.service_builder(&sname)
            .publish_subscribe::<T>()
            .max_publishers(MAX_LOG_PUBLISHERS)
            .max_subscribers(MAX_LOG_SUBSCRIBERS)
            .subscriber_max_buffer_size(buffer)
            .history_size(0)
            .enable_safe_overflow(false)
            .max_nodes(MAX_NODES)
            .open_or_create()
    })
}

pub(in crate::ipc) fn log_node(name: &str) -> Result<Node<Svc>, IpcError> {
    let node_name =
        NodeName::new(name).map_err(|e| IpcError::setup(format!("node name {name:?}"), e))?;
    crate::ipc::user::node(&node_name, true, "node creation")
}
