//! Publishing results over iceoryx2 shared memory (`shared/docs/DESIGN.md`, "Publishing"):
//! one publish-subscribe service per result kind under a prefix (default `tagsight/`):
//! `reads`, `identities`, `trajectories`, `positions`, `orientations`, `status`, `roi_events`.
//! Implements no thesis equation; it carries what the tasks computed.
//!
//! - [`payload`]: the `#[repr(C)]` payloads and the plain conversions to and from
//!   [`crate::results`] (and to the JSON lines `tagsight subscribe` prints).
//! - [`publisher`]: [`Publisher`], an iceoryx2 node with one publisher per service (`!Send`).
//! - [`thread`]: [`PublisherThread`], a dedicated OS thread owning a [`Publisher`], fed through
//!   a bounded channel by cloneable [`PublishHandle`]s that never block.
//! - [`subscriber`]: [`AnySubscriber`], one service opened for reading, decoded (for
//!   `tagsight subscribe`, the tests and the latency benchmark).
//!
//! Overflow: every service is created with iceoryx2's *safe overflow*: a subscriber whose
//! buffer is full loses its oldest sample to the newest one, and the publisher neither blocks
//! nor fails. The wire format, the service and type names and these semantics are documented
//! for C and Python readers in `docs/IPC.md`.

pub mod payload;
pub mod publisher;
pub mod subscriber;
pub mod thread;

pub use payload::{PayloadKind, LAYOUT_VERSION};
pub use publisher::Publisher;
pub use subscriber::{AnySubscriber, Received};
pub use thread::{PublishCounters, PublishHandle, PublishStats, PublisherThread, SendOutcome};

/// The iceoryx2 release the services are built with; a subscriber must use the same release
/// (the Python package `iceoryx2==0.10.0`, the C/C++ bindings of 0.10.0).
pub const ICEORYX2_VERSION: &str = "0.10.0";

/// The default service prefix.
pub const DEFAULT_PREFIX: &str = "tagsight/";

/// How the services are created.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PublishSettings {
    /// Prepended to every service name; a `/` is added when it does not end in one (an empty
    /// prefix adds nothing). Default [`DEFAULT_PREFIX`].
    pub prefix: String,
    /// Samples a subscriber that connects late receives at once (the newest ones), per
    /// service. Default 1: a new subscriber sees the last status and the last result of each
    /// kind at once.
    pub history: usize,
    /// Subscribers per service at most. Default 8 (iceoryx2's default).
    pub max_subscribers: usize,
    /// Samples a subscriber's buffer holds before its oldest is overwritten. Default 64:
    /// about 60 ms of reads at 1000 reads/s.
    pub subscriber_buffer: usize,
    /// Results and statuses waiting for the publisher thread at most; more are dropped and
    /// counted. Default 1024.
    pub queue_capacity: usize,
}

impl Default for PublishSettings {
    fn default() -> Self {
        Self {
            prefix: DEFAULT_PREFIX.to_owned(),
            history: 1,
            max_subscribers: 8,
            subscriber_buffer: 64,
            queue_capacity: 1024,
        }
    }
}

impl PublishSettings {
    /// Every problem with the settings, each naming its field; empty when they are usable.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.max_subscribers == 0 {
            out.push("max_subscribers must be at least 1".to_owned());
        }
        if self.subscriber_buffer == 0 {
            out.push("subscriber_buffer must be at least 1".to_owned());
        }
        if self.history > self.subscriber_buffer {
            out.push(format!(
                "history ({}) must not exceed subscriber_buffer ({}): a subscriber's buffer \
                 must hold the whole history",
                self.history, self.subscriber_buffer
            ));
        }
        if self.queue_capacity == 0 {
            out.push("queue_capacity must be at least 1".to_owned());
        }
        for k in PayloadKind::ALL {
            let name = service_name(&self.prefix, k);
            if let Err(e) = iceoryx2::prelude::ServiceName::new(&name) {
                out.push(format!(
                    "prefix {:?}: service name {name:?}: {e}",
                    self.prefix
                ));
                break;
            }
        }
        out
    }
}

/// The full service name of `kind` under `prefix` (`tagsight/reads`).
pub fn service_name(prefix: &str, kind: PayloadKind) -> String {
    if prefix.is_empty() || prefix.ends_with('/') {
        format!("{prefix}{}", kind.service())
    } else {
        format!("{prefix}/{}", kind.service())
    }
}

/// Why publishing or subscribing failed. Every variant names the service it concerns.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    /// The settings are unusable (every problem listed).
    #[error("publish settings: {}", .0.join("; "))]
    Settings(Vec<String>),
    /// The iceoryx2 node could not be created.
    #[error("iceoryx2 node {name:?}: {error}")]
    Node {
        /// The node name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        error: iceoryx2::node::NodeCreationFailure,
    },
    /// The service name is not valid for iceoryx2.
    #[error("service {service}: invalid name: {error}")]
    ServiceName {
        /// The full service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        error: iceoryx2::service::service_name::ServiceNameError,
    },
    /// The service could not be opened or created (an incompatible service of that name
    /// exists, permissions, ...).
    #[error("service {service}: cannot open or create: {error}")]
    Service {
        /// The full service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        error: iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError,
    },
    /// The service could not be opened for reading (it does not exist yet, or has another
    /// payload type).
    #[error("service {service}: cannot open: {error}")]
    Open {
        /// The full service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        error: iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError,
    },
    /// The publisher port could not be created (e.g. another daemon publishes there).
    #[error("service {service}: cannot create the publisher: {error}")]
    PublisherPort {
        /// The full service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        error: iceoryx2::port::publisher::PublisherCreateError,
    },
    /// The subscriber port could not be created (e.g. max_subscribers reached).
    #[error("service {service}: cannot create a subscriber: {error}")]
    SubscriberPort {
        /// The full service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        error: iceoryx2::port::subscriber::SubscriberCreateError,
    },
    /// No sample memory could be loaned.
    #[error("service {service}: cannot loan a sample: {error}")]
    Loan {
        /// The full service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        error: iceoryx2::port::LoanError,
    },
    /// The sample could not be sent.
    #[error("service {service}: cannot send: {error}")]
    Send {
        /// The full service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        error: iceoryx2::port::SendError,
    },
    /// Receiving failed.
    #[error("service {service}: cannot receive: {error}")]
    Receive {
        /// The full service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        error: iceoryx2::port::ReceiveError,
    },
    /// The result holds a value a payload cannot carry (NaN, ±∞): not published.
    #[error("service {service}: result rejected: {error}")]
    Rejected {
        /// The full service name.
        service: String,
        /// Which field.
        #[source]
        error: payload::EncodeError,
    },
    /// A received payload does not decode.
    #[error("service {service}: sample {sequence}: {error}")]
    Decode {
        /// The full service name.
        service: String,
        /// The sample's `header.sequence`, as found.
        sequence: u64,
        /// What is wrong, naming the field.
        #[source]
        error: payload::DecodeError,
    },
    /// The publisher thread could not be started.
    #[error("starting the publisher thread: {0}")]
    Spawn(#[source] std::io::Error),
    /// The publisher thread ended before it reported whether its services came up.
    #[error("the publisher thread ended while starting")]
    ThreadGone,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefix_gets_one_slash() {
        assert_eq!(
            service_name("tagsight/", PayloadKind::Read),
            "tagsight/reads"
        );
        assert_eq!(service_name("a/b", PayloadKind::Status), "a/b/status");
        assert_eq!(service_name("", PayloadKind::Position), "positions");
    }

    #[test]
    fn the_pinned_iceoryx2_version_is_the_same_everywhere() {
        let cargo = include_str!("../../Cargo.toml");
        let line = cargo
            .lines()
            .find(|l| l.starts_with("iceoryx2 ="))
            .expect("Cargo.toml depends on iceoryx2");
        assert!(
            line.contains(&format!("\"={ICEORYX2_VERSION}\"")),
            "Cargo.toml pins another iceoryx2: {line}"
        );
        let make = include_str!("../../Makefile");
        assert!(make.contains(&format!("ICEORYX2_VERSION := {ICEORYX2_VERSION}")));
        let python = include_str!("../../examples/subscribe.py");
        assert!(python.contains(&format!("pip install iceoryx2=={ICEORYX2_VERSION}")));
    }

    #[test]
    fn default_settings_are_usable() {
        assert_eq!(PublishSettings::default().problems(), Vec::<String>::new());
    }

    #[test]
    fn every_bad_setting_is_reported_by_name() {
        let s = PublishSettings {
            prefix: "x".repeat(400),
            history: 10,
            max_subscribers: 0,
            subscriber_buffer: 4,
            queue_capacity: 0,
        };
        let p = s.problems();
        assert_eq!(p.len(), 4, "{p:?}");
        assert!(p[0].starts_with("max_subscribers"));
        assert!(p[1].starts_with("history (10)"));
        assert!(p[2].starts_with("queue_capacity"));
        assert!(p[3].starts_with("prefix"));
    }
}
