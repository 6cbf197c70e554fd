//! [`Publisher`]: one iceoryx2 node (`ipc` service type) with one publisher port per service.
//! It is `!Send` (iceoryx2's `ipc` ports are single-threaded); [`super::PublisherThread`] gives
//! it a thread of its own. No thesis equation lives here.
//!
//! Every service is opened or created with safe overflow on and the publisher's backpressure
//! strategy `DiscardData`, so a subscriber that reads slowly or never loses its own oldest
//! samples and never slows or fails the publisher (`docs/IPC.md`, "Overflow and history").
//! When the `Publisher` is dropped its ports, services and node go, and with the last user of
//! a service its shared memory and files go too.

use core::fmt::Debug;

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::payload::{self, EncodeError, Payload, PayloadKind};
use super::{service_name, PublishError, PublishSettings};
use crate::results::{Status, TaskResult};

type IpcPublisher<T> = iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>;

/// One service and its publisher port. Field order is drop order: the port before the service.
struct Port<T: Debug + ZeroCopySend + 'static> {
    publisher: IpcPublisher<T>,
    /// Owns the service for the port's lifetime (never read).
    _service: PortFactory<ipc::Service, T, ()>,
    name: String,
    sequence: u64,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Port<T> {
    fn open(
        node: &Node<ipc::Service>,
        settings: &PublishSettings,
        kind: PayloadKind,
    ) -> Result<Self, PublishError> {
        let name = service_name(&settings.prefix, kind);
        let service = open_or_create_service::<T>(node, settings, &name)?;
        let publisher = service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|error| PublishError::PublisherPort {
                service: name.clone(),
                error,
            })?;
        Ok(Self {
            publisher,
            _service: service,
            name,
            sequence: 0,
        })
    }

    /// Sends one payload; the sequence moves on only when it went out.
    fn send(&mut self, value: T) -> Result<usize, PublishError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|error| PublishError::Loan {
                service: self.name.clone(),
                error,
            })?;
        let reached = sample
            .write_payload(value)
            .send()
            .map_err(|error| PublishError::Send {
                service: self.name.clone(),
                error,
            })?;
        self.sequence = self.sequence.wrapping_add(1);
        Ok(reached)
    }

    fn rejected(&self, error: EncodeError) -> PublishError {
        PublishError::Rejected {
            service: self.name.clone(),
            error,
        }
    }

    fn update_connections(&self) {
        // A failure here is about one subscriber's connection; the next send retries it.
        let _ = self.publisher.update_connections();
    }
}

/// Opens the service `name` with the attributes the daemon gives it (safe overflow, history,
/// subscriber buffer, subscribers, one publisher), creating it when it does not exist yet: the
/// daemon's publisher and a subscriber that starts first ([`super::AnySubscriber::open_or_create`])
/// end up on the same service, whichever comes first.
///
/// # Errors
/// [`PublishError::ServiceName`], [`PublishError::Service`] (e.g. an existing service with
/// other attributes).
pub(crate) fn open_or_create_service<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    settings: &PublishSettings,
    name: &str,
) -> Result<PortFactory<ipc::Service, T, ()>, PublishError> {
    let sname = ServiceName::new(name).map_err(|error| PublishError::ServiceName {
        service: name.to_owned(),
        error,
    })?;
    node.service_builder(&sname)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .history_size(settings.history)
        .subscriber_max_buffer_size(settings.subscriber_buffer)
        .max_subscribers(settings.max_subscribers)
        .max_publishers(1)
        .open_or_create()
        .map_err(|error| PublishError::Service {
            service: name.to_owned(),
            error,
        })
}

/// An iceoryx2 node publishing the seven tagsight services. `!Send`: create and use it on one
/// thread (or use [`super::PublisherThread`]).
pub struct Publisher {
    reads: Port<payload::ReadPayload>,
    identities: Port<payload::IdentityPayload>,
    trajectories: Port<payload::TrajectoryPayload>,
    positions: Port<payload::PositionPayload>,
    orientations: Port<payload::OrientationPayload>,
    status: Port<payload::StatusPayload>,
    roi_events: Port<payload::RoiEventPayload>,
    // Last: dropped after every port and service it created.
    node: Node<ipc::Service>,
}

impl Publisher {
    /// Creates the node (named `tagsight publisher <prefix>`, no signal handlers: the daemon
    /// owns SIGINT/SIGTERM) and opens or creates every service.
    ///
    /// # Errors
    /// [`PublishError::Settings`] for unusable settings; otherwise the iceoryx2 failure,
    /// naming the service (an existing service with other settings or another payload type,
    /// a second publisher on the same prefix, permissions).
    pub fn new(settings: &PublishSettings) -> Result<Self, PublishError> {
        let problems = settings.problems();
        if !problems.is_empty() {
            return Err(PublishError::Settings(problems));
        }
        let node_name = format!("tagsight publisher {}", settings.prefix);
        let nn = NodeName::new(&node_name).map_err(|_| {
            PublishError::Settings(vec![format!(
                "prefix {:?} makes an invalid node name",
                settings.prefix
            )])
        })?;
        let node = NodeBuilder::new()
            .name(&nn)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|error| PublishError::Node {
                name: node_name.clone(),
                error,
            })?;
        Ok(Self {
            reads: Port::open(&node, settings, PayloadKind::Read)?,
            identities: Port::open(&node, settings, PayloadKind::Identity)?,
            trajectories: Port::open(&node, settings, PayloadKind::Trajectory)?,
            positions: Port::open(&node, settings, PayloadKind::Position)?,
            orientations: Port::open(&node, settings, PayloadKind::Orientation)?,
            status: Port::open(&node, settings, PayloadKind::Status)?,
            roi_events: Port::open(&node, settings, PayloadKind::RoiEvent)?,
            node,
        })
    }

    /// Publishes one result on its service. Returns how many subscribers it reached.
    ///
    /// # Errors
    /// [`PublishError::Rejected`] when the result holds NaN/∞ (nothing is sent, the sequence
    /// does not move); [`PublishError::Loan`]/[`PublishError::Send`] from iceoryx2.
    pub fn publish(&mut self, r: &TaskResult) -> Result<usize, PublishError> {
        let kind = payload::kind_of(r);
        let seq = self.sequence(kind);
        let encoded = payload::encode(r, seq).map_err(|e| self.rejected(kind, e))?;
        match encoded {
            Payload::Read(p) => self.reads.send(p),
            Payload::Identity(p) => self.identities.send(p),
            Payload::Trajectory(p) => self.trajectories.send(*p),
            Payload::Position(p) => self.positions.send(p),
            Payload::Orientation(p) => self.orientations.send(p),
            Payload::RoiEvent(p) => self.roi_events.send(p),
        }
    }

    /// Publishes a status on `status`. Returns how many subscribers it reached.
    ///
    /// # Errors
    /// As [`Self::publish`].
    pub fn publish_status(&mut self, s: &Status) -> Result<usize, PublishError> {
        let p =
            payload::from_status(s, self.status.sequence).map_err(|e| self.status.rejected(e))?;
        self.status.send(p)
    }

    /// Connects subscribers that arrived since the last send and hands them the history.
    /// Sending does this too; call it when idle so that a late subscriber need not wait for
    /// the next sample.
    pub fn update_connections(&self) {
        self.reads.update_connections();
        self.identities.update_connections();
        self.trajectories.update_connections();
        self.positions.update_connections();
        self.orientations.update_connections();
        self.status.update_connections();
        self.roi_events.update_connections();
    }

    /// The sequence number the next sample of `kind` will carry.
    pub fn sequence(&self, kind: PayloadKind) -> u64 {
        match kind {
            PayloadKind::Read => self.reads.sequence,
            PayloadKind::Identity => self.identities.sequence,
            PayloadKind::Trajectory => self.trajectories.sequence,
            PayloadKind::Position => self.positions.sequence,
            PayloadKind::Orientation => self.orientations.sequence,
            PayloadKind::Status => self.status.sequence,
            PayloadKind::RoiEvent => self.roi_events.sequence,
        }
    }

    /// The full service names, in [`PayloadKind::ALL`] order.
    pub fn service_names(&self) -> [&str; 7] {
        [
            &self.reads.name,
            &self.identities.name,
            &self.trajectories.name,
            &self.positions.name,
            &self.orientations.name,
            &self.status.name,
            &self.roi_events.name,
        ]
    }

    /// The iceoryx2 node's name.
    pub fn node_name(&self) -> String {
        self.node.name().as_str().to_owned()
    }

    fn rejected(&self, kind: PayloadKind, error: EncodeError) -> PublishError {
        match kind {
            PayloadKind::Read => self.reads.rejected(error),
            PayloadKind::Identity => self.identities.rejected(error),
            PayloadKind::Trajectory => self.trajectories.rejected(error),
            PayloadKind::Position => self.positions.rejected(error),
            PayloadKind::Orientation => self.orientations.rejected(error),
            PayloadKind::Status => self.status.rejected(error),
            PayloadKind::RoiEvent => self.roi_events.rejected(error),
        }
    }
}

impl std::fmt::Debug for Publisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher")
            .field("services", &self.service_names())
            .finish()
    }
}
