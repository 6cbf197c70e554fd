//! The daemon's actor graph (`shared/docs/DESIGN.md`, "The flow" and "Actors"): sources →
//! sync → task actors → publisher, over bounded [`inbox::Inbox`]es with a stated policy per
//! edge, one stop signal, and a counter for every drop, late sample and restart
//! ([`counters`]).

pub mod counters;
pub mod inbox;
