//! `llrp`: the EPCglobal Low Level Reader Protocol 1.0.1 as spoken by the Impinj R420, with the
//! Impinj extensions for RF phase, peak RSSI and Doppler. No maintained Rust LLRP crate exists,
//! so this one is written from the standard (`shared/spec/llrp-1.0.1.txt`) and checked against
//! bytes captured from real readers and against independent decoders (tshark, sllurp).
//!
//! Modules:
//! - [`error`]: typed decoding errors with byte offset and parameter path.
//! - [`wire`]: the binary encoding's primitives: bounds-checked reader, TLV/TV headers.
//! - [`params`]: every parameter of an inventory session, Impinj custom ones included.
//! - [`message`]: the message header and every message of an inventory session.
//! - [`framer`]: streaming framing of a TCP byte stream into messages (tokio-util codec).
//! - [`fast`]: RO_ACCESS_REPORT bytes straight to [`TagRead`]s, no allocation per read.
//! - [`tagread`]: [`TagRead`], one tag observation in physical units.
//! - [`client`]: the async client (tokio): configure, inventory, keepalive watchdog, reconnect.
//! - [`emulator`]: an LLRP server that behaves like an R420, with fault switches.
//! - [`clock`]: injected time: the system clock, or the simulator's virtual clock.
//! - [`capture`]: pcap/pcapng of an LLRP TCP conversation: writer and reassembling reader.
//! - [`tls`]: LLRP over TLS (port 5085): the client's trust (pinned reader certificate or CAs),
//!   the emulator's server side, certificate and key parsing, the plain-or-TLS stream.
//!
//! Every message and parameter type implements `serde::Serialize` (for `tagsight decode` and
//! any other JSON view), byte strings as lower-case hex ([`wire::serialize_hex`]).

pub mod capture;
pub mod client;
pub mod clock;
pub mod emulator;
pub mod error;
pub mod fast;
pub mod framer;
pub mod message;
pub mod params;
pub mod tagread;
pub mod tls;
pub mod wire;

pub use error::{DecodeError, DecodeErrorKind, DecodeResult};
pub use message::{Message, MessageBody};
pub use tagread::{Epc, TagRead};
