//! The `--tls-*` options of the commands that connect to a reader (`inventory`, `record`):
//! the same settings as the daemon's `[reader.tls]` (docs/SECURITY.md), checked by the same
//! code, each problem named by its option and file, exit 78 as a bad configuration is.

use std::path::{Path, PathBuf};

use llrp::tls::{TlsClient, LLRP_TLS_PORT};

use super::CliError;
use crate::config::reader::{split_address, DEFAULT_PORT};
use crate::config::ReaderTlsFile;

/// `--tls-*`: LLRP over TLS, on when a pinned certificate or a CA file is given.
#[derive(Debug, Clone, Default, clap::Args)]
#[command(next_help_heading = "LLRP over TLS (docs/SECURITY.md)")]
pub struct ReaderTlsArgs {
    /// Speak TLS and pin the reader's own certificate (PEM, or one DER certificate): the reader
    /// must present exactly it. The reader's port defaults to 5085.
    #[arg(long, value_name = "FILE", group = "tls_trust")]
    pub tls_pinned_cert: Option<PathBuf>,
    /// Speak TLS and trust a reader certificate these CAs (PEM) issued for --tls-server-name.
    /// The reader's port defaults to 5085.
    #[arg(long, value_name = "FILE", group = "tls_trust")]
    pub tls_ca: Option<PathBuf>,
    /// The TLS server name: sent in SNI and, with --tls-ca, checked against the certificate
    /// (default: the reader's host).
    #[arg(long, value_name = "NAME", requires = "tls_trust")]
    pub tls_server_name: Option<String>,
    /// This host's certificate (PEM), for a reader that asks for one.
    #[arg(long, value_name = "FILE", requires_all = ["tls_trust", "tls_client_key"])]
    pub tls_client_cert: Option<PathBuf>,
    /// The private key of --tls-client-cert (PEM, unencrypted).
    #[arg(long, value_name = "FILE", requires = "tls_client_cert")]
    pub tls_client_key: Option<PathBuf>,
}

/// The option each `[reader.tls]` key stands for.
const OPTIONS: &[(&str, &str)] = &[
    ("reader.tls.pinned_certificate_file", "--tls-pinned-cert"),
    ("reader.tls.ca_file", "--tls-ca"),
    ("reader.tls.server_name", "--tls-server-name"),
    ("reader.tls.client_certificate_file", "--tls-client-cert"),
    ("reader.tls.client_key_file", "--tls-client-key"),
    ("reader.tls", "--tls-*"),
];

impl ReaderTlsArgs {
    /// Whether TLS is asked for.
    pub fn enabled(&self) -> bool {
        self.tls_pinned_cert.is_some() || self.tls_ca.is_some()
    }

    /// The port a `--reader` without one means: 5085 with TLS, 5084 without.
    pub fn default_port(&self) -> u16 {
        if self.enabled() {
            LLRP_TLS_PORT
        } else {
            DEFAULT_PORT
        }
    }

    /// The client's TLS for a reader given as `reader` (`HOST[:PORT]`), or `None` without
    /// `--tls-*`. Relative paths are taken from the working directory.
    ///
    /// # Errors
    /// [`CliError::TlsOptions`] naming every option that is wrong, with its file.
    pub fn client(&self, reader: &str) -> Result<Option<TlsClient>, CliError> {
        if !self.enabled() {
            return Ok(None);
        }
        let host = split_address(reader)
            .map(|(h, _)| h)
            .unwrap_or_else(|_| reader.to_owned());
        let section = ReaderTlsFile {
            enabled: true,
            pinned_certificate_file: self.tls_pinned_cert.clone(),
            ca_file: self.tls_ca.clone(),
            server_name: self.tls_server_name.clone(),
            client_certificate_file: self.tls_client_cert.clone(),
            client_key_file: self.tls_client_key.clone(),
        };
        match section.build(&host, Path::new("")) {
            Ok(tls) => Ok(tls.map(|t| t.client)),
            Err(problems) => {
                let lines: Vec<String> = problems
                    .iter()
                    .map(|p| {
                        let option = OPTIONS
                            .iter()
                            .find(|(k, _)| *k == p.key)
                            .map_or(p.key.as_str(), |(_, o)| *o);
                        format!("{option}: {}", p.message)
                    })
                    .collect();
                Err(CliError::TlsOptions(lines.join("; ")))
            }
        }
    }
}
