//! The daemon's actor graph (`shared/docs/DESIGN.md`, "The flow" and "Actors"): sources →
//! sync → task actors → publisher, over bounded [`inbox::Inbox`]es with a stated policy per
//! edge, one stop signal, and a counter for every drop, late sample and restart
//! ([`counters`]).
//!
//! - [`inbox`]: the bounded queue (drop-oldest for live sources, lossless for replay).
//! - [`graph`]: the sync actor and the task threads, wired; [`graph::Graph`].
//! - [`source`]: replay and live reader feeding the graph.
//! - [`task`]: the [`task::Task`] trait, the restart-on-panic loop, the `reads` task.
//! - [`status`]: the status service's content from the counters.

pub mod app;
pub mod collect;
pub mod counters;
pub mod focus;
pub mod graph;
pub mod inbox;
pub mod mvo;
pub mod notify;
pub mod orien3d;
pub mod source;
pub mod status;
pub mod task;
