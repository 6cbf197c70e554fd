//! [`AnySubscriber`]: one tagsight service opened for reading, each sample checked and decoded
//! into the JSON object `docs/IPC.md` describes. For `tagsight subscribe` and the tests; no
//! thesis equation lives here.
//!
//! A subscriber only *opens* a service (it never creates one): the daemon owns the services
//! and their settings, and a service created by a subscriber with iceoryx2's defaults would
//! keep the daemon from opening it with its own.

use core::fmt::Debug;

use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use serde_json::Value;

use super::payload::{self, DecodeError, PayloadKind};
use super::PublishSettings;
use super::{service_name, PublishError};

/// One sample as received.
#[derive(Debug, Clone, PartialEq)]
pub struct Received {
    /// `header.sequence` as found in the sample.
    pub sequence: u64,
    /// The decoded sample (`service`, header fields, then the payload's fields).
    pub json: Value,
}

struct Sub<T: Debug + ZeroCopySend + 'static> {
    // Field order is drop order: the port before the service.
    port: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    _service: PortFactory<ipc::Service, T, ()>,
}

impl<T: Debug + ZeroCopySend + 'static> Sub<T> {
    fn open(
        node: &Node<ipc::Service>,
        name: &str,
        create_with: Option<&PublishSettings>,
    ) -> Result<Self, PublishError> {
        let service = match create_with {
            Some(settings) => super::publisher::open_or_create_service::<T>(node, settings, name)?,
            None => {
                let sname = ServiceName::new(name).map_err(|error| PublishError::ServiceName {
                    service: name.to_owned(),
                    error,
                })?;
                node.service_builder(&sname)
                    .publish_subscribe::<T>()
                    .open()
                    .map_err(|error| PublishError::Open {
                        service: name.to_owned(),
                        error,
                    })?
            }
        };
        let port = service.subscriber_builder().create().map_err(|error| {
            PublishError::SubscriberPort {
                service: name.to_owned(),
                error,
            }
        })?;
        Ok(Self {
            port,
            _service: service,
        })
    }

    fn receive(
        &self,
        name: &str,
        sequence_of: impl Fn(&T) -> u64,
        to_json: impl Fn(&T) -> Result<Value, DecodeError>,
    ) -> Result<Option<Received>, PublishError> {
        let Some(sample) = self.port.receive().map_err(|error| PublishError::Receive {
            service: name.to_owned(),
            error,
        })?
        else {
            return Ok(None);
        };
        let p: &T = &sample;
        let sequence = sequence_of(p);
        let json = to_json(p).map_err(|error| PublishError::Decode {
            service: name.to_owned(),
            sequence,
            error,
        })?;
        Ok(Some(Received { sequence, json }))
    }
}

enum Inner {
    Read(Sub<payload::ReadPayload>),
    Identity(Sub<payload::IdentityPayload>),
    Trajectory(Sub<payload::TrajectoryPayload>),
    Position(Sub<payload::PositionPayload>),
    Orientation(Sub<payload::OrientationPayload>),
    Status(Sub<payload::StatusPayload>),
    RoiEvent(Sub<payload::RoiEventPayload>),
}

/// A subscriber to one tagsight service, of whichever kind.
pub struct AnySubscriber {
    kind: PayloadKind,
    name: String,
    inner: Inner,
}

impl Debug for AnySubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AnySubscriber")
            .field("service", &self.name)
            .finish()
    }
}

impl AnySubscriber {
    /// Opens the service of `kind` under `prefix` on `node` and subscribes to it.
    ///
    /// # Errors
    /// [`PublishError::Open`] (its `error` is `DoesNotExist` while no daemon publishes there,
    /// see [`Self::is_not_there_yet`]), or a subscriber-port failure.
    pub fn open(
        node: &Node<ipc::Service>,
        prefix: &str,
        kind: PayloadKind,
    ) -> Result<Self, PublishError> {
        Self::open_with(node, &service_name(prefix, kind), kind, None)
    }

    /// Like [`open`](Self::open), but creates the service (with the attributes the daemon's
    /// publisher gives it under `settings`) when no daemon runs yet, so that nothing the daemon
    /// publishes after it starts is missed.
    ///
    /// # Errors
    /// [`PublishError::Service`] when the service exists with other attributes, or a
    /// subscriber-port failure.
    pub fn open_or_create(
        node: &Node<ipc::Service>,
        settings: &PublishSettings,
        kind: PayloadKind,
    ) -> Result<Self, PublishError> {
        Self::open_with(
            node,
            &service_name(&settings.prefix, kind),
            kind,
            Some(settings),
        )
    }

    fn open_with(
        node: &Node<ipc::Service>,
        name: &str,
        kind: PayloadKind,
        create: Option<&PublishSettings>,
    ) -> Result<Self, PublishError> {
        let inner = match kind {
            PayloadKind::Read => Inner::Read(Sub::open(node, name, create)?),
            PayloadKind::Identity => Inner::Identity(Sub::open(node, name, create)?),
            PayloadKind::Trajectory => Inner::Trajectory(Sub::open(node, name, create)?),
            PayloadKind::Position => Inner::Position(Sub::open(node, name, create)?),
            PayloadKind::Orientation => Inner::Orientation(Sub::open(node, name, create)?),
            PayloadKind::Status => Inner::Status(Sub::open(node, name, create)?),
            PayloadKind::RoiEvent => Inner::RoiEvent(Sub::open(node, name, create)?),
        };
        Ok(Self {
            kind,
            name: name.to_owned(),
            inner,
        })
    }

    /// Whether an open failed only because the service does not exist (yet): worth retrying.
    pub fn is_not_there_yet(e: &PublishError) -> bool {
        matches!(
            e,
            PublishError::Open {
                error: PublishSubscribeOpenError::DoesNotExist,
                ..
            }
        )
    }

    /// The service's kind.
    pub fn kind(&self) -> PayloadKind {
        self.kind
    }

    /// The full service name.
    pub fn service(&self) -> &str {
        &self.name
    }

    /// The next sample, decoded; `None` when none is waiting.
    ///
    /// # Errors
    /// [`PublishError::Receive`] from iceoryx2; [`PublishError::Decode`] for a sample that
    /// does not decode (it is consumed: the next call returns the next one).
    pub fn receive(&self) -> Result<Option<Received>, PublishError> {
        let n = &self.name;
        match &self.inner {
            Inner::Read(s) => s.receive(n, |p| p.header.sequence, payload::read_json),
            Inner::Identity(s) => s.receive(n, |p| p.header.sequence, payload::identity_json),
            Inner::Trajectory(s) => s.receive(n, |p| p.header.sequence, payload::trajectory_json),
            Inner::Position(s) => s.receive(n, |p| p.header.sequence, payload::position_json),
            Inner::Orientation(s) => s.receive(n, |p| p.header.sequence, payload::orientation_json),
            Inner::Status(s) => s.receive(n, |p| p.header.sequence, payload::status_json),
            Inner::RoiEvent(s) => s.receive(n, |p| p.header.sequence, payload::roi_event_json),
        }
    }
}
