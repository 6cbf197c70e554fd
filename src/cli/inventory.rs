//! `tagsight inventory`: one LLRP [`Session`] against a reader (or the emulator), one output
//! line per tag read on stdout ([`super::output`]), until `--duration`, `--count` or
//! SIGINT/SIGTERM; then a clean stop (STOP_ROSPEC, DELETE_ROSPEC, CLOSE_CONNECTION). With
//! `--pcap` the whole conversation is also written as a pcap file ([`PcapTap`]).

use std::io::{self, Write};
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::time::Duration;

use llrp::client::{ClientConfig, InventorySettings, PcapTap, Session, Tap};
use tokio::time::Instant;

use super::output::{Format, ReadWriter};
use super::signal::Shutdown;
use super::tls_args::ReaderTlsArgs;
use super::CliError;

pub use crate::source::LLRP_PORT;

/// Arguments of `tagsight inventory`.
#[derive(Debug, Clone, clap::Args)]
pub struct InventoryArgs {
    /// The reader: HOST or HOST:PORT (port 5084 when omitted, 5085 with --tls-*; IPv6 as
    /// [ADDR]:PORT).
    #[arg(long, value_name = "HOST[:PORT]")]
    pub reader: String,
    /// Stop after this many seconds (fractions allowed).
    #[arg(long, value_name = "SECS", value_parser = parse_seconds)]
    pub duration: Option<Duration>,
    /// Antenna ports to use, comma-separated (default: all the reader has).
    #[arg(long, value_name = "N,...", value_delimiter = ',')]
    pub antennas: Vec<u16>,
    /// Reader mode by its ModeIdentifier (1000 = AutoSet Dense Reader).
    #[arg(long, value_name = "ID", default_value_t = 1000)]
    pub mode_id: u32,
    /// Transmit power, dBm (default: the reader's maximum).
    #[arg(long, value_name = "DBM", allow_negative_numbers = true)]
    pub power_dbm: Option<f64>,
    /// Gen2 session, 0..=3.
    #[arg(long, value_name = "S", default_value_t = 2,
          value_parser = clap::value_parser!(u8).range(0..=3))]
    pub session: u8,
    /// ImpinjInventorySearchMode: 0 reader selected, 1 single target, 2 dual target, 3 single
    /// target with suppression.
    #[arg(long, value_name = "N", default_value_t = 2,
          value_parser = clap::value_parser!(u16).range(0..=3))]
    pub search_mode: u16,
    /// Also write the LLRP conversation to this pcap file (opens in Wireshark).
    #[arg(long, value_name = "FILE")]
    pub pcap: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Json)]
    pub format: Format,
    /// Stop after this many tag reads.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub count: Option<u64>,
    /// LLRP over TLS.
    #[command(flatten)]
    pub tls: ReaderTlsArgs,
}

/// A positive, finite number of seconds (`--duration`).
pub(crate) fn parse_seconds(s: &str) -> Result<Duration, String> {
    let secs: f64 = s
        .parse()
        .map_err(|e| format!("{s:?} is not a number: {e}"))?;
    if secs.is_nan() || secs <= 0.0 {
        return Err(format!("{s} is not a positive number of seconds"));
    }
    Duration::try_from_secs_f64(secs).map_err(|e| format!("{s} seconds: {e}"))
}

/// `HOST[:PORT]` as `host:port` for `TcpStream::connect`: the LLRP port is added when none is
/// given; a bare IPv6 address is bracketed.
pub fn reader_address(s: &str) -> String {
    reader_address_or_port(s, LLRP_PORT)
}

/// [`reader_address`] with `port` added when none is given (5085 for LLRP over TLS).
pub fn reader_address_or_port(s: &str, port: u16) -> String {
    if s.parse::<SocketAddr>().is_ok() {
        return s.to_owned();
    }
    if let Ok(IpAddr::V6(ip)) = s.parse::<IpAddr>() {
        return format!("[{ip}]:{port}");
    }
    if s.starts_with('[') && s.ends_with(']') {
        return format!("{s}:{port}");
    }
    match s.rsplit_once(':') {
        Some((host, p)) if !host.contains(':') && p.parse::<u16>().is_ok() => s.to_owned(),
        _ => format!("{s}:{port}"),
    }
}

/// The client configuration `args` ask for.
///
/// # Errors
/// [`CliError::TlsOptions`] when a `--tls-*` option is wrong.
pub fn client_config(args: &InventoryArgs) -> Result<ClientConfig, CliError> {
    let mut cfg = ClientConfig::new(reader_address_or_port(
        &args.reader,
        args.tls.default_port(),
    ));
    cfg.tls = args.tls.client(&args.reader)?;
    cfg.inventory = InventorySettings {
        antennas: args.antennas.clone(),
        power_dbm: args.power_dbm,
        mode_identifier: args.mode_id,
        session: args.session,
        search_mode: Some(args.search_mode),
        ..InventorySettings::default()
    };
    Ok(cfg)
}

/// Why the read loop ended.
#[derive(Debug)]
enum End {
    /// `--count` or `--duration` reached, or a signal: stop cleanly.
    Done,
    /// The consumer closed stdout: stop cleanly, quietly.
    ConsumerGone,
    /// The session failed: nothing to stop.
    Failed(llrp::client::ClientError),
    /// Writing stdout failed otherwise: stop cleanly, then report.
    Output(io::Error),
}

/// Runs the command (see the module docs).
///
/// # Errors
/// The [`llrp::client::ClientError`] of a failed session (connection refused, ROSpec rejected,
/// ...), [`CliError::Pcap`] when the capture cannot be written, [`CliError::Output`],
/// [`CliError::Signal`], [`CliError::Interrupted`] on a second signal during the stop.
pub async fn run(args: InventoryArgs) -> Result<(), CliError> {
    let mut shutdown = Shutdown::new().map_err(CliError::Signal)?;
    let cfg = client_config(&args)?;
    let pcap = match &args.pcap {
        Some(path) => Some((
            path.clone(),
            PcapTap::create(path).map_err(|error| CliError::Pcap {
                path: path.clone(),
                error,
            })?,
        )),
        None => None,
    };
    let tap = pcap
        .as_ref()
        .map(|(_, t)| Box::new(t.clone()) as Box<dyn Tap>);
    tracing::info!(reader = %cfg.addr, tls = cfg.tls.is_some(), "connecting");
    let started = tokio::select! {
        r = Session::start(&cfg, tap) => r,
        // Dropping the setup future drops the connection; the capture gets its FIN exchange.
        _ = shutdown.recv() => return finish_pcap(pcap.as_ref()),
    };
    let mut session = match started {
        Ok(s) => s,
        Err(e) => {
            let _ = finish_pcap(pcap.as_ref());
            return Err(e.into());
        }
    };
    // The tap met the connection during setup: an address it cannot record (IPv6) or a write
    // error shows now, and is better reported before the inventory than after it.
    if pcap.as_ref().is_some_and(|(_, t)| t.error().is_some()) {
        let _ = session.stop().await;
        return finish_pcap(pcap.as_ref());
    }
    tracing::info!(
        hop_table_channels = session.info().hop_table_khz.len(),
        "inventory running"
    );
    let mut out = ReadWriter::new(io::stdout(), args.format);
    let (end, printed) = stream_reads(&mut session, &args, &mut out, &mut shutdown).await;
    tracing::info!(
        reads = printed,
        decode_errors = session.decode_errors(),
        "stopping"
    );
    let result = match end {
        End::Failed(e) => {
            drop(session);
            Err(CliError::Client(e))
        }
        End::Done | End::ConsumerGone | End::Output(_) => {
            let stopped = tokio::select! {
                r = session.stop() => r.map_err(CliError::from),
                _ = shutdown.recv() => Err(CliError::Interrupted),
            };
            match end {
                End::Output(e) => Err(CliError::Output(e)),
                _ => stopped,
            }
        }
    };
    let pcap_result = finish_pcap(pcap.as_ref());
    result.and(pcap_result)
}

/// Prints reads until `--count`, `--duration`, a signal, a session failure or a write error.
/// Returns why it ended and how many reads it printed.
async fn stream_reads<W: Write>(
    session: &mut Session,
    args: &InventoryArgs,
    out: &mut ReadWriter<W>,
    shutdown: &mut Shutdown,
) -> (End, u64) {
    let deadline = args.duration.map(|d| Instant::now() + d);
    let mut printed = 0u64;
    let mut reads = Vec::new();
    if let Err(e) = out.header() {
        return (write_end(e), printed);
    }
    loop {
        tokio::select! {
            r = session.next_reads(&mut reads) => {
                if let Err(e) = r {
                    return (End::Failed(e), printed);
                }
            }
            () = sleep_until(deadline) => return (End::Done, printed),
            signal = shutdown.recv() => {
                tracing::info!(signal, "stopping on signal");
                return (End::Done, printed);
            }
        }
        for r in reads.drain(..) {
            if let Err(e) = out.write(&r) {
                return (write_end(e), printed);
            }
            printed += 1;
            if args.count.is_some_and(|n| printed >= n) {
                return (End::Done, printed);
            }
        }
    }
}

fn write_end(e: io::Error) -> End {
    if e.kind() == io::ErrorKind::BrokenPipe {
        End::ConsumerGone
    } else {
        End::Output(e)
    }
}

async fn sleep_until(deadline: Option<Instant>) {
    match deadline {
        Some(d) => tokio::time::sleep_until(d).await,
        None => std::future::pending().await,
    }
}

fn finish_pcap<W: Write + Send + 'static>(
    pcap: Option<&(PathBuf, PcapTap<W>)>,
) -> Result<(), CliError> {
    let Some((path, tap)) = pcap else {
        return Ok(());
    };
    tap.finish().map(drop).map_err(|error| CliError::Pcap {
        path: path.clone(),
        error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reader_address_adds_the_llrp_port_only_when_missing() {
        assert_eq!(reader_address("192.168.1.20"), "192.168.1.20:5084");
        assert_eq!(reader_address("192.168.1.20:1234"), "192.168.1.20:1234");
        assert_eq!(reader_address("speedway-1"), "speedway-1:5084");
        assert_eq!(reader_address("speedway-1:5085"), "speedway-1:5085");
        assert_eq!(reader_address("fe80::1"), "[fe80::1]:5084");
        assert_eq!(reader_address("[fe80::1]"), "[fe80::1]:5084");
        assert_eq!(reader_address("[::1]:7000"), "[::1]:7000");
        assert_eq!(reader_address("host:notaport"), "host:notaport:5084");
    }

    #[test]
    fn seconds_must_be_positive_and_finite() {
        assert_eq!(parse_seconds("1.5"), Ok(Duration::from_millis(1500)));
        assert!(parse_seconds("0").is_err());
        assert!(parse_seconds("-1").is_err());
        assert!(parse_seconds("nan").is_err());
        assert!(parse_seconds("inf").is_err());
        assert!(parse_seconds("ten").is_err());
    }
}
