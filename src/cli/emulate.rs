//! `tagsight emulate`: an emulated Impinj R420 ([`llrp::emulator`]) listening for one LLRP
//! client at a time, inventorying a [`SimpleField`] of static tags, until SIGINT or SIGTERM.
//! The fault-injection switches (`--drop-connection-after`, `--stop-keepalives-after`,
//! `--malformed-report-after`, `--error-message-after`, `--response-delay-ms`) set the
//! library's [`FaultPlan`] and [`llrp::emulator::Faults`].
//!
//! The address it bound is printed on stderr as `listening on ADDR` (with `--listen
//! 127.0.0.1:0` the port is the one the OS chose), so that scripts and tests can connect.
//!
//! With `--tls-cert` and `--tls-key` it speaks LLRP over TLS only (as a reader's port 5085
//! does); `--tls-client-ca` makes it demand a client certificate issued by those CAs.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::Duration;

use llrp::emulator::{EmulatorConfig, FaultPlan, Region, SimpleField};
use llrp::tls::{certificates_from_pem_or_der, private_key_from_pem, TlsServer, TlsServerSettings};

use super::signal::Shutdown;
use super::CliError;

/// Read interval of one tag alone in the field, µs: an R420 reads a single tag on one antenna
/// 69.7 times a second, median interval 14.0 ms (`shared/docs/impinj-llrp-notes.md`, "Read
/// rate").
pub const SINGLE_TAG_READ_INTERVAL_US: u64 = 14_000;

/// Which hop table (regulatory region) the emulated reader uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum HopTable {
    /// China 920–925 MHz: 16 channels from 920.625 MHz, 250 kHz apart, in sequence.
    China,
    /// FCC part 15.247: 50 channels 902.75–927.25 MHz in a real R420's pseudo-random order.
    Fcc,
}

impl From<HopTable> for Region {
    fn from(h: HopTable) -> Self {
        match h {
            HopTable::China => Region::China,
            HopTable::Fcc => Region::Fcc,
        }
    }
}

/// Arguments of `tagsight emulate`.
#[derive(Debug, Clone, clap::Args)]
pub struct EmulateArgs {
    /// Address to listen on (port 0: any free port; the bound address is printed on stderr).
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:5084")]
    pub listen: String,
    /// Hop table of the emulated reader.
    #[arg(long, value_enum, default_value_t = HopTable::China)]
    pub hop_table: HopTable,
    /// Number of tags in the field (EPCs 300833b2ddd90140 followed by the tag number).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    pub tags: u32,
    /// Seed of the tags' distances from the antennas.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Antenna ports of the emulated reader (an R420 has 4).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u16).range(1..=4))]
    pub antennas: u16,
    /// Drop each client's connection, without a goodbye, SECS after it connected (a link
    /// failure: the client must notice and reconnect; every new connection is dropped again).
    #[arg(long, value_name = "SECS", value_parser = parse_delay, help_heading = FAULTS)]
    pub drop_connection_after: Option<Duration>,
    /// Send no KEEPALIVE from SECS after each client connected (0: none at all), whatever its
    /// KeepaliveSpec asks: a link whose keepalives stop while the socket stays open.
    #[arg(long, value_name = "SECS", value_parser = parse_delay, help_heading = FAULTS)]
    pub stop_keepalives_after: Option<Duration>,
    /// Send one malformed RO_ACCESS_REPORT (a TagReportData longer than its message; the
    /// framing stays intact) SECS after each client connected.
    #[arg(long, value_name = "SECS", value_parser = parse_delay, help_heading = FAULTS)]
    pub malformed_report_after: Option<Duration>,
    /// Send one ERROR_MESSAGE (R_DeviceError, "emulated device fault") SECS after each client
    /// connected.
    #[arg(long, value_name = "SECS", value_parser = parse_delay, help_heading = FAULTS)]
    pub error_message_after: Option<Duration>,
    /// Handle every request MS milliseconds after it arrived (a slow reader: each response
    /// that much late; reports and keepalives go on meanwhile).
    #[arg(long, value_name = "MS", help_heading = FAULTS)]
    pub response_delay_ms: Option<u64>,
    /// Serve LLRP over TLS with this certificate chain (PEM, leaf first, or one DER
    /// certificate); needs --tls-key. Plain TCP is then not served.
    #[arg(long, value_name = "FILE", requires = "tls_key", help_heading = TLS)]
    pub tls_cert: Option<PathBuf>,
    /// The private key of --tls-cert (PEM: PKCS#8, PKCS#1 or SEC1, unencrypted).
    #[arg(long, value_name = "FILE", requires = "tls_cert", help_heading = TLS)]
    pub tls_key: Option<PathBuf>,
    /// Demand a client certificate issued by one of these CAs (PEM; a self-signed client
    /// certificate is its own CA).
    #[arg(long, value_name = "FILE", requires = "tls_cert", help_heading = TLS)]
    pub tls_client_ca: Option<PathBuf>,
}

/// The `--help` heading of the TLS options.
const TLS: &str = "LLRP over TLS";

/// Largest certificate or key file read, bytes.
const MAX_TLS_FILE_BYTES: u64 = 1 << 20;

/// The bytes of `--option FILE`, or a [`CliError::TlsOptions`] naming both.
fn tls_file(option: &str, path: &Path) -> Result<Vec<u8>, CliError> {
    match crate::bounded_read::read_capped(path, MAX_TLS_FILE_BYTES) {
        Ok(Ok(b)) => Ok(b),
        Ok(Err(t)) => Err(CliError::TlsOptions(format!(
            "{option}: {}: {} bytes, larger than the limit of {MAX_TLS_FILE_BYTES}",
            path.display(),
            t.size
        ))),
        Err(e) => Err(CliError::TlsOptions(format!(
            "{option}: {}: cannot read: {e}",
            path.display()
        ))),
    }
}

/// The `--help` heading of the fault-injection switches.
const FAULTS: &str = "Fault injection (each client, timed from its connection)";

/// A finite number of seconds, zero or more (the fault switches).
fn parse_delay(s: &str) -> Result<Duration, String> {
    let secs: f64 = s
        .parse()
        .map_err(|e| format!("{s:?} is not a number: {e}"))?;
    if secs.is_nan() || secs < 0.0 {
        return Err(format!("{s} is not a number of seconds, 0 or more"));
    }
    Duration::try_from_secs_f64(secs).map_err(|e| format!("{s} seconds: {e}"))
}

impl EmulateArgs {
    /// The TLS server `--tls-*` ask for; `None` without `--tls-cert`.
    ///
    /// # Errors
    /// [`CliError::TlsOptions`] naming the option and file: unreadable, no certificate or key
    /// in it, a key that is not the certificate's.
    pub fn tls_server(&self) -> Result<Option<TlsServer>, CliError> {
        let (Some(cert), Some(key)) = (&self.tls_cert, &self.tls_key) else {
            return Ok(None);
        };
        let bad = |option: &str, path: &Path, e: &dyn std::fmt::Display| {
            CliError::TlsOptions(format!("{option}: {}: {e}", path.display()))
        };
        let chain = certificates_from_pem_or_der(&tls_file("--tls-cert", cert)?)
            .map_err(|e| bad("--tls-cert", cert, &e))?;
        let pk = private_key_from_pem(&tls_file("--tls-key", key)?)
            .map_err(|e| bad("--tls-key", key, &e))?;
        let client_authorities = match &self.tls_client_ca {
            Some(p) => Some(
                certificates_from_pem_or_der(&tls_file("--tls-client-ca", p)?)
                    .map_err(|e| bad("--tls-client-ca", p, &e))?,
            ),
            None => None,
        };
        TlsServerSettings {
            chain,
            key: pk,
            client_authorities,
        }
        .build()
        .map(Some)
        .map_err(|e| {
            CliError::TlsOptions(format!(
                "--tls-cert {} / --tls-key {}: {e}",
                cert.display(),
                key.display()
            ))
        })
    }

    /// The fault plan the switches ask for.
    pub fn fault_plan(&self) -> FaultPlan {
        FaultPlan {
            drop_connection_after: self.drop_connection_after,
            stop_keepalives_after: self.stop_keepalives_after,
            malformed_report_after: self.malformed_report_after,
            error_message_after: self.error_message_after,
        }
    }
}

/// The emulator's read slot for `tags` tags, µs. [`SimpleField`] reads its tags in turn, one
/// per slot, so a slot of 14 ms / N reads each tag about every 14 ms: what a single tag alone
/// gets on a real R420 ([`SINGLE_TAG_READ_INTERVAL_US`]). The aggregate rate therefore grows
/// with N, which a real reader's does not: with 40 tags the thesis saw each tag about every
/// 80 ms (R420 notes, "Habits seen on real readers"), this field reads each every 14 ms. It is a
/// protocol stand-in; read scheduling that models the reader belongs to the scene simulator.
pub fn slot_us(tags: u32) -> u64 {
    (SINGLE_TAG_READ_INTERVAL_US / u64::from(tags.max(1))).max(1)
}

/// Runs the emulator until SIGINT or SIGTERM, then shuts it down (closing any client). A
/// second signal during the shutdown exits at once.
///
/// # Errors
/// [`CliError::Listen`] when the address cannot be bound, [`CliError::Signal`],
/// [`CliError::Interrupted`].
pub async fn run(args: EmulateArgs) -> Result<(), CliError> {
    let tls = args.tls_server()?;
    let mut shutdown = Shutdown::new().map_err(CliError::Signal)?;
    let tags = usize::try_from(args.tags).unwrap_or(usize::MAX);
    let field = SimpleField::new(tags, args.seed, slot_us(args.tags));
    let cfg = EmulatorConfig {
        region: args.hop_table.into(),
        antennas: args.antennas,
        fault_plan: args.fault_plan(),
        tls: tls.clone(),
        ..EmulatorConfig::default()
    };
    let handle = llrp::emulator::spawn(&args.listen, cfg, Box::new(field))
        .await
        .map_err(|error| CliError::Listen {
            addr: args.listen.clone(),
            error,
        })?;
    if let Some(ms) = args.response_delay_ms {
        handle.faults.delay_responses(Duration::from_millis(ms));
    }
    // A plain line, not a log record: scripts parse it, whatever the log filter says.
    eprintln!("listening on {}", handle.addr);
    tracing::info!(
        tags = args.tags,
        antennas = args.antennas,
        hop_table = ?args.hop_table,
        slot_us = slot_us(args.tags),
        reads_per_s = 1e6 / slot_us(args.tags) as f64,
        tls = tls.is_some(),
        "emulated R420 ready"
    );
    let plan = args.fault_plan();
    if plan != FaultPlan::default() || args.response_delay_ms.is_some() {
        tracing::info!(?plan, response_delay_ms = ?args.response_delay_ms, "fault injection on");
    }
    let signal = shutdown.recv().await;
    let stats = handle.stats.clone();
    tracing::info!(
        signal,
        sessions = stats.sessions.load(Ordering::Relaxed),
        refused = stats.refused.load(Ordering::Relaxed),
        takeovers = stats.takeovers.load(Ordering::Relaxed),
        stalled_clients = stats.stalled_clients.load(Ordering::Relaxed),
        reads_sent = stats.reads_sent.load(Ordering::Relaxed),
        reads_dropped = stats.reads_dropped.load(Ordering::Relaxed),
        reads_skipped = stats.reads_skipped.load(Ordering::Relaxed),
        tls_handshakes_failed = stats.tls_handshakes_failed.load(Ordering::Relaxed),
        "shutting down"
    );
    tokio::select! {
        () = handle.shutdown() => Ok(()),
        _ = shutdown.recv() => Err(CliError::Interrupted),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_delays_take_zero_and_fractions_and_refuse_negatives() {
        assert_eq!(parse_delay("0"), Ok(Duration::ZERO));
        assert_eq!(parse_delay("0.25"), Ok(Duration::from_millis(250)));
        assert!(parse_delay("-1").is_err());
        assert!(parse_delay("NaN").is_err());
        assert!(parse_delay("soon").is_err());
    }

    #[test]
    fn one_tag_is_read_every_14_ms_whatever_the_population() {
        assert_eq!(slot_us(1), 14_000);
        assert_eq!(slot_us(5), 2_800);
        assert_eq!(slot_us(7) * 7, 14_000);
        assert_eq!(slot_us(10_000), 1);
    }
}
