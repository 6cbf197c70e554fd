//! `[reader]`: the Impinj R420 and how the LLRP client drives it: address, antenna ports,
//! transmit power, reader mode (by name or ModeIdentifier), Impinj search mode, Gen2 session,
//! the regulatory region expected, timeouts, keepalive and reconnection backoff. Validated into
//! [`ReaderSettings`], which maps onto [`llrp::client::ClientConfig`] with
//! [`ReaderSettings::client_config`]; [`ReaderSettings::check_capabilities`] checks the region
//! against what the reader reports when it connects. Mode names and numbers, search modes and
//! ports are the R420's (`shared/docs/impinj-llrp-notes.md`). `[reader.tls]` ([`ReaderTlsFile`]
//! -> [`ReaderTls`]): LLRP over TLS, its certificate files read and checked here, so that a
//! bad one stops `check-config` as it would `run` (docs/SECURITY.md). No thesis equation here.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use llrp::client::{ClientConfig, InventorySettings};
use llrp::params::capabilities::{communications_standard as cs, ReaderCapabilities};
use llrp::params::custom::search_mode;
use llrp::tls::{
    certificates_from_pem_or_der, private_key_from_pem, sha256_fingerprint, ClientIdentity,
    ReaderTrust, TlsClient, TlsClientSettings, TlsSetupError, LLRP_TLS_PORT,
};
use serde::{Deserialize, Serialize};

use super::{antenna_keys, duration_ms, Check};

/// LLRP's TCP port.
pub const DEFAULT_PORT: u16 = 5084;
/// Largest certificate or key file read, bytes.
pub const MAX_TLS_FILE_BYTES: u64 = 1 << 20;
/// The R420's antenna ports.
pub const R420_PORTS: std::ops::RangeInclusive<u16> = 1..=4;
/// The R420's transmit power range, dBm (its power table runs from 10.0 to 32.5 dBm in 0.25 dB
/// steps; the reader's capabilities have the last word at connect).
pub const R420_POWER_DBM: (f64, f64) = (10.0, 32.5);

/// Reader modes by name and ModeIdentifier, as on Speedway readers (R420 notes, "Reader
/// modes"); the reader's own mode table has the last word when it connects.
pub const READER_MODES: &[(&str, u32)] = &[
    ("max-throughput", 0),
    ("hybrid", 1),
    ("dense-reader-m4", 2),
    ("dense-reader-m8", 3),
    ("max-miller", 4),
    ("dense-reader-m4-two", 5),
    ("autoset-dense", 1000),
    ("autoset-static", 1002),
    ("autoset-static-fast", 1003),
    ("autoset-static-drm", 1004),
];

fn mode_names() -> String {
    READER_MODES
        .iter()
        .map(|(n, id)| format!("{n} ({id})"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A reader mode: its ModeIdentifier (what the R420 expects in `C1G2RFControl.ModeIndex`).
/// Written in the file as a name from [`READER_MODES`] or as the number itself (for a mode
/// the list lacks, such as newer firmware's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReaderMode(pub u32);

impl ReaderMode {
    /// AutoSet Dense Reader (1000): the thesis' mode for RF-Focus (Sec. 3.5.1), and the client's
    /// default.
    pub const AUTOSET_DENSE: ReaderMode = ReaderMode(1000);

    /// The mode of this name in [`READER_MODES`].
    pub fn from_name(name: &str) -> Option<Self> {
        READER_MODES
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, id)| ReaderMode(*id))
    }

    /// Its name in [`READER_MODES`], if it has one.
    pub fn name(self) -> Option<&'static str> {
        READER_MODES
            .iter()
            .find(|(_, id)| *id == self.0)
            .map(|(n, _)| *n)
    }
}

impl fmt::Display for ReaderMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.name() {
            Some(n) => write!(f, "{n} ({})", self.0),
            None => write!(f, "{}", self.0),
        }
    }
}

impl Serialize for ReaderMode {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.name() {
            Some(n) => s.serialize_str(n),
            None => s.serialize_u32(self.0),
        }
    }
}

impl<'de> Deserialize<'de> for ReaderMode {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = ReaderMode;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(
                    f,
                    "a reader mode name ({}) or a ModeIdentifier number",
                    mode_names()
                )
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<ReaderMode, E> {
                ReaderMode::from_name(v).ok_or_else(|| {
                    E::custom(format!(
                        "unknown reader mode `{v}`: expected one of {} or a ModeIdentifier number",
                        mode_names()
                    ))
                })
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<ReaderMode, E> {
                u32::try_from(v).map(ReaderMode).map_err(|_| {
                    E::custom(format!(
                        "ModeIdentifier {v} is out of range: expected 0..={}",
                        u32::MAX
                    ))
                })
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<ReaderMode, E> {
                self.visit_i64(i64::try_from(v).unwrap_or(i64::MAX))
            }
        }
        d.deserialize_any(V)
    }
}

/// The Impinj inventory search mode (ImpinjInventorySearchMode, R420 notes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SearchMode {
    /// 0: the reader chooses.
    ReaderSelected,
    /// 1: single target (tags answer once per inventory round, then stay quiet).
    SingleTarget,
    /// 2: dual target (A and B flags alternate: a static tag keeps answering). The client's
    /// default: phase tracking needs a tag to keep answering.
    #[default]
    DualTarget,
    /// 3: single target with suppression (TagFocus).
    SingleTargetWithSuppression,
}

impl SearchMode {
    /// The ImpinjInventorySearchMode value.
    pub fn code(self) -> u16 {
        match self {
            SearchMode::ReaderSelected => search_mode::READER_SELECTED,
            SearchMode::SingleTarget => search_mode::SINGLE_TARGET,
            SearchMode::DualTarget => search_mode::DUAL_TARGET,
            SearchMode::SingleTargetWithSuppression => search_mode::SINGLE_TARGET_WITH_SUPPRESSION,
        }
    }

    /// The name as written in the file.
    pub fn name(self) -> &'static str {
        match self {
            SearchMode::ReaderSelected => "reader-selected",
            SearchMode::SingleTarget => "single-target",
            SearchMode::DualTarget => "dual-target",
            SearchMode::SingleTargetWithSuppression => "single-target-with-suppression",
        }
    }
}

/// The regulatory region the reader is expected to operate in; checked against its
/// RegulatoryCapabilities when it connects ([`ReaderSettings::check_capabilities`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Region {
    /// China 920-925 MHz (the thesis' band, Sec. 3.5.1): CountryCode 156. Readers report no
    /// CommunicationsStandard for it (LLRP lists none), so the country code decides.
    China,
    /// US FCC part 15 (902-928 MHz): CommunicationsStandard 1.
    Fcc,
    /// ETSI EN 302 208 or EN 300 220 (865-868 MHz): CommunicationsStandard 2 or 3.
    Etsi,
    /// Australia LIPD 1 W or 4 W: CommunicationsStandard 4 or 5.
    Australia,
    /// Japan ARIB STD T89: CommunicationsStandard 6.
    Japan,
    /// Hong Kong OFTA 1049: CommunicationsStandard 7.
    HongKong,
    /// Taiwan DGT LP0002: CommunicationsStandard 8.
    Taiwan,
    /// Korea MIC Article 5-2: CommunicationsStandard 9.
    Korea,
}

/// ISO 3166 numeric code of China.
const COUNTRY_CHINA: u16 = 156;

impl Region {
    /// The name as written in the file.
    pub fn name(self) -> &'static str {
        match self {
            Region::China => "china",
            Region::Fcc => "fcc",
            Region::Etsi => "etsi",
            Region::Australia => "australia",
            Region::Japan => "japan",
            Region::HongKong => "hong-kong",
            Region::Taiwan => "taiwan",
            Region::Korea => "korea",
        }
    }

    /// Whether a reader reporting this CountryCode and CommunicationsStandard operates in this
    /// region.
    pub fn matches(self, country_code: u16, communications_standard: u16) -> bool {
        match self {
            Region::China => country_code == COUNTRY_CHINA,
            Region::Fcc => communications_standard == cs::US_FCC_PART_15,
            Region::Etsi => matches!(communications_standard, cs::ETSI_302_208 | cs::ETSI_300_220),
            Region::Australia => matches!(
                communications_standard,
                cs::AUSTRALIA_LIPD_1W | cs::AUSTRALIA_LIPD_4W
            ),
            Region::Japan => communications_standard == cs::JAPAN_ARIB_STD_T89,
            Region::HongKong => communications_standard == cs::HONG_KONG_OFTA_1049,
            Region::Taiwan => communications_standard == cs::TAIWAN_DGT_LP0002,
            Region::Korea => communications_standard == cs::KOREA_MIC_ARTICLE_5_2,
        }
    }
}

/// `[reader]` as written. Defaults are the LLRP client's own ([`ClientConfig::new`],
/// [`InventorySettings::default`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReaderFile {
    /// `address`: host name or IP address, optionally `:port` (`192.0.2.10`,
    /// `reader.local:5084`, `[2001:db8::1]:5084`); the port defaults to 5084. Required.
    pub address: String,
    /// `antennas`: the antenna ports to inventory, each 1..=4 on an R420, no repeats. Required.
    pub antennas: Vec<u16>,
    /// `power_dbm`: transmit power for every antenna, dBm, 10.0..=32.5 (absent: the reader's
    /// maximum). The reader uses the highest power-table entry not above it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub power_dbm: Option<f64>,
    /// `reader_mode`: a name from [`READER_MODES`] or a ModeIdentifier number (default
    /// `"autoset-dense"`, 1000).
    #[serde(default = "default_mode")]
    pub reader_mode: ReaderMode,
    /// `search_mode`: `"reader-selected"`, `"single-target"`, `"dual-target"` (default) or
    /// `"single-target-with-suppression"`.
    #[serde(default)]
    pub search_mode: SearchMode,
    /// `session`: Gen2 session 0..=3 (default 2).
    #[serde(default = "default_session")]
    pub session: u8,
    /// `tag_population`: expected number of tags in the field, sizes the Gen2 Q, 1..=65535
    /// (default 32).
    #[serde(default = "default_tag_population")]
    pub tag_population: u16,
    /// `report_every_n_tags`: the reader sends a report after this many tag reads, 1..=65535
    /// (default 1: every read at once, lowest latency).
    #[serde(default = "default_report_every_n_tags")]
    pub report_every_n_tags: u16,
    /// `hop_table_id`: the frequency hop table, 1..=255 (absent: the first the reader lists).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hop_table_id: Option<u16>,
    /// `expected_region`: `"china"`, `"fcc"`, `"etsi"`, `"australia"`, `"japan"`,
    /// `"hong-kong"`, `"taiwan"` or `"korea"`; checked against the reader's capabilities at
    /// connect (absent: not checked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expected_region: Option<Region>,
    /// `reset_to_factory_defaults`: send SET_READER_CONFIG with ResetToFactoryDefault first
    /// (default false).
    #[serde(default)]
    pub reset_to_factory_defaults: bool,
    /// `connect_timeout_ms`: TCP connect timeout, ms, 100..=600000 (default 5000).
    #[serde(default = "default_connect_timeout_ms")]
    pub connect_timeout_ms: u64,
    /// `response_timeout_ms`: how long each LLRP request waits for its response, ms,
    /// 100..=600000 (default 5000).
    #[serde(default = "default_response_timeout_ms")]
    pub response_timeout_ms: u64,
    /// `keepalive_interval_ms`: KEEPALIVE period asked of the reader, ms, 0 (off) or
    /// 100..=600000 (default 2000).
    #[serde(default = "default_keepalive_interval_ms")]
    pub keepalive_interval_ms: u64,
    /// `keepalive_misses`: missed keepalive periods after which the link is declared dead and
    /// the client reconnects, 1..=100 (default 3).
    #[serde(default = "default_keepalive_misses")]
    pub keepalive_misses: u32,
    /// `backoff_initial_ms`: first reconnection delay, ms, 1..=3600000 (default 500); it
    /// doubles, with jitter, after each failure.
    #[serde(default = "default_backoff_initial_ms")]
    pub backoff_initial_ms: u64,
    /// `backoff_max_ms`: longest reconnection delay, ms, backoff_initial_ms..=3600000 (default
    /// 30000).
    #[serde(default = "default_backoff_max_ms")]
    pub backoff_max_ms: u64,
    /// `antenna_power_dbm`: per-antenna transmit power overriding `power_dbm`, a table of port
    /// = dBm (`{ 1 = 30.0, 2 = 28.5 }`), ports from `antennas`, 10.0..=32.5 dBm.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub antenna_power_dbm: BTreeMap<String, f64>,
    /// `[reader.tls]`: LLRP over TLS (absent: plain TCP).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tls: Option<ReaderTlsFile>,
}

/// `[reader.tls]` as written: LLRP over TLS (LLRP 1.0.1 section 18.2). With `enabled = true`
/// exactly one of `pinned_certificate_file` and `ca_file` is required; the other keys are
/// optional. While `enabled = false` the section is kept but nothing in it is read.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReaderTlsFile {
    /// `enabled`: speak TLS to the reader (default false). With it, `reader.address` without a
    /// port means port 5085.
    #[serde(default)]
    pub enabled: bool,
    /// `pinned_certificate_file`: the reader's own certificate (PEM, or one DER certificate),
    /// as the reader presents it: the reader must present exactly this one (or one of several
    /// in the file) and hold its key. No CA, name or expiry check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pinned_certificate_file: Option<PathBuf>,
    /// `ca_file`: CA certificates (PEM); the reader's certificate must be issued by one of
    /// them, be valid now and name `server_name`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ca_file: Option<PathBuf>,
    /// `server_name`: the DNS name or IP address sent in SNI and, with `ca_file`, checked
    /// against the certificate (default: the host of `reader.address`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub server_name: Option<String>,
    /// `client_certificate_file`: this host's certificate chain (PEM, leaf first), for a
    /// reader that asks for one; needs `client_key_file`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub client_certificate_file: Option<PathBuf>,
    /// `client_key_file`: the private key of `client_certificate_file` (PEM: PKCS#8, PKCS#1
    /// or SEC1, unencrypted); needs `client_certificate_file`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub client_key_file: Option<PathBuf>,
}

/// How the reader is trusted, by file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TlsTrustFile {
    /// `pinned_certificate_file`.
    Pinned(PathBuf),
    /// `ca_file`.
    Authorities(PathBuf),
}

/// `[reader.tls]`, validated: the files (resolved), what they hold (SHA-256 fingerprints) and
/// the client's TLS built from them. Two are equal when their files, names and certificates'
/// fingerprints are (the built client follows from those).
#[derive(Debug, Clone)]
pub struct ReaderTls {
    /// Pinned certificate or CA file.
    pub trust: TlsTrustFile,
    /// `server_name` as written (`None`: the reader's host).
    pub server_name: Option<String>,
    /// The name used: `server_name`, or the reader's host.
    pub effective_server_name: String,
    /// Client certificate and key files.
    pub client_files: Option<(PathBuf, PathBuf)>,
    /// SHA-256 fingerprints of the pinned or CA certificates, in file order.
    pub trusted_fingerprints: Vec<String>,
    /// SHA-256 fingerprint of the client certificate (the leaf).
    pub client_fingerprint: Option<String>,
    /// The client configuration.
    pub client: TlsClient,
}

impl PartialEq for ReaderTls {
    fn eq(&self, o: &Self) -> bool {
        self.trust == o.trust
            && self.server_name == o.server_name
            && self.effective_server_name == o.effective_server_name
            && self.client_files == o.client_files
            && self.trusted_fingerprints == o.trusted_fingerprints
            && self.client_fingerprint == o.client_fingerprint
    }
}

impl ReaderTls {
    /// As written in the file (paths resolved).
    pub fn to_file(&self) -> ReaderTlsFile {
        let (pinned, ca) = match &self.trust {
            TlsTrustFile::Pinned(p) => (Some(p.clone()), None),
            TlsTrustFile::Authorities(p) => (None, Some(p.clone())),
        };
        ReaderTlsFile {
            enabled: true,
            pinned_certificate_file: pinned,
            ca_file: ca,
            server_name: self.server_name.clone(),
            client_certificate_file: self.client_files.as_ref().map(|(c, _)| c.clone()),
            client_key_file: self.client_files.as_ref().map(|(_, k)| k.clone()),
        }
    }

    /// One line for `check-config`'s summary.
    pub fn summary(&self) -> String {
        let trust = match &self.trust {
            TlsTrustFile::Pinned(p) => format!(
                "pinned certificate {} (SHA-256 {})",
                p.display(),
                self.trusted_fingerprints.join(", ")
            ),
            TlsTrustFile::Authorities(p) => {
                format!("CAs of {} as {}", p.display(), self.effective_server_name)
            }
        };
        match &self.client_fingerprint {
            Some(f) => format!("TLS, {trust}; client certificate SHA-256 {f}"),
            None => format!("TLS, {trust}"),
        }
    }
}

/// Reads and parses one certificate file of `[reader.tls]`, pushing a problem naming `key`
/// and the file when it cannot be had.
fn certificate_file(
    c: &mut super::Check,
    key: &str,
    path: &Path,
) -> Option<Vec<llrp::tls::CertificateDer<'static>>> {
    let bytes = tls_file_bytes(c, key, path)?;
    match certificates_from_pem_or_der(&bytes) {
        Ok(v) => Some(v),
        Err(e) => {
            c.push(key, format!("{}: {e}", path.display()));
            None
        }
    }
}

fn tls_file_bytes(c: &mut super::Check, key: &str, path: &Path) -> Option<Vec<u8>> {
    match crate::bounded_read::read_capped(path, MAX_TLS_FILE_BYTES) {
        Ok(Ok(b)) => Some(b),
        Ok(Err(t)) => {
            c.push(
                key,
                format!(
                    "{}: {} bytes, larger than the limit of {MAX_TLS_FILE_BYTES} for a \
                     certificate or key file",
                    path.display(),
                    t.size
                ),
            );
            None
        }
        Err(e) => {
            c.push(key, format!("{}: cannot read: {e}", path.display()));
            None
        }
    }
}

impl ReaderTlsFile {
    /// The client's TLS from this section alone (for commands that take the same settings as
    /// options, not from a file): `Ok(None)` when disabled, else every problem found, each with
    /// its `reader.tls.*` key.
    ///
    /// # Errors
    /// The problems, as [`ReaderTlsFile`]'s validation reports them in a configuration.
    pub fn build(
        &self,
        host: &str,
        base_dir: &Path,
    ) -> Result<Option<ReaderTls>, Vec<super::Problem>> {
        let mut c = super::Check::default();
        let tls = self.validate(&mut c, host, base_dir);
        if c.problems.is_empty() {
            Ok(tls)
        } else {
            Err(c.problems)
        }
    }

    /// Checks the section and builds the client's TLS; `host` is the reader's host (the
    /// default server name), `base_dir` resolves relative paths. `None` when disabled or when a
    /// problem was pushed.
    pub(crate) fn validate(
        &self,
        c: &mut super::Check,
        host: &str,
        base_dir: &Path,
    ) -> Option<ReaderTls> {
        if !self.enabled {
            return None;
        }
        let before = c.problems.len();
        let resolve = |p: &PathBuf| base_dir.join(p);
        let trust_file = match (&self.pinned_certificate_file, &self.ca_file) {
            (Some(p), None) => Some(TlsTrustFile::Pinned(resolve(p))),
            (None, Some(p)) => Some(TlsTrustFile::Authorities(resolve(p))),
            (None, None) => {
                c.push(
                    "reader.tls",
                    "with enabled = true, give pinned_certificate_file (the reader's own \
                     certificate) or ca_file (CAs that issued it)",
                );
                None
            }
            (Some(_), Some(_)) => {
                c.push(
                    "reader.tls.ca_file",
                    "give pinned_certificate_file or ca_file, not both",
                );
                None
            }
        };
        let trust = trust_file.as_ref().and_then(|t| match t {
            TlsTrustFile::Pinned(p) => certificate_file(c, "reader.tls.pinned_certificate_file", p)
                .map(ReaderTrust::Pinned),
            TlsTrustFile::Authorities(p) => {
                certificate_file(c, "reader.tls.ca_file", p).map(ReaderTrust::Authorities)
            }
        });
        let effective_server_name = self.server_name.clone().unwrap_or_else(|| host.to_owned());
        let name_known = self.server_name.is_some() || !host.is_empty();
        if name_known && llrp::tls::ServerName::try_from(effective_server_name.clone()).is_err() {
            let (key, what) = match &self.server_name {
                Some(_) => ("reader.tls.server_name", "it"),
                None => ("reader.tls.server_name", "the host of reader.address"),
            };
            c.push(
                key,
                format!(
                    "{what} ({effective_server_name:?}) is not a DNS name or IP address a TLS \
                     server name can be; set server_name"
                ),
            );
        }
        let identity = match (&self.client_certificate_file, &self.client_key_file) {
            (None, None) => None,
            (Some(_), None) => {
                c.push(
                    "reader.tls.client_key_file",
                    "missing: client_certificate_file needs its private key",
                );
                None
            }
            (None, Some(_)) => {
                c.push(
                    "reader.tls.client_certificate_file",
                    "missing: client_key_file needs its certificate",
                );
                None
            }
            (Some(cert), Some(key)) => {
                let (cert, key) = (resolve(cert), resolve(key));
                let chain = certificate_file(c, "reader.tls.client_certificate_file", &cert);
                let pk = tls_file_bytes(c, "reader.tls.client_key_file", &key).and_then(|b| {
                    private_key_from_pem(&b)
                        .map_err(|e| {
                            c.push(
                                "reader.tls.client_key_file",
                                format!("{}: {e}", key.display()),
                            )
                        })
                        .ok()
                });
                match (chain, pk) {
                    (Some(chain), Some(pk)) => Some((cert, key, ClientIdentity { chain, key: pk })),
                    _ => None,
                }
            }
        };
        if c.problems.len() > before {
            return None;
        }
        let (trust, trust_file) = (trust?, trust_file?);
        let trusted_fingerprints = match &trust {
            ReaderTrust::Pinned(v) | ReaderTrust::Authorities(v) => {
                v.iter().map(|d| sha256_fingerprint(d)).collect()
            }
        };
        let client_fingerprint = identity
            .as_ref()
            .and_then(|(_, _, id)| id.chain.first().map(|d| sha256_fingerprint(d)));
        let client_files = identity.as_ref().map(|(c, k, _)| (c.clone(), k.clone()));
        let settings = TlsClientSettings {
            trust,
            server_name: effective_server_name.clone(),
            identity: identity.map(|(_, _, id)| id),
        };
        match settings.build() {
            Ok(client) => Some(ReaderTls {
                trust: trust_file,
                server_name: self.server_name.clone(),
                effective_server_name,
                client_files,
                trusted_fingerprints,
                client_fingerprint,
                client,
            }),
            Err(e) => {
                let (key, files) = match &e {
                    TlsSetupError::Identity(_) => (
                        "reader.tls.client_key_file",
                        client_files
                            .as_ref()
                            .map(|(c, k)| format!("{} and {}", k.display(), c.display())),
                    ),
                    TlsSetupError::Authority { .. } => {
                        ("reader.tls.ca_file", Some(trust_file_name(&trust_file)))
                    }
                    TlsSetupError::ServerName { .. } => ("reader.tls.server_name", None),
                    _ => ("reader.tls", Some(trust_file_name(&trust_file))),
                };
                match files {
                    Some(f) => c.push(key, format!("{f}: {e}")),
                    None => c.push(key, e.to_string()),
                }
                None
            }
        }
    }
}

fn trust_file_name(t: &TlsTrustFile) -> String {
    match t {
        TlsTrustFile::Pinned(p) | TlsTrustFile::Authorities(p) => p.display().to_string(),
    }
}

fn client_defaults() -> ClientConfig {
    ClientConfig::new("")
}
fn default_mode() -> ReaderMode {
    ReaderMode(InventorySettings::default().mode_identifier)
}
fn default_session() -> u8 {
    InventorySettings::default().session
}
fn default_tag_population() -> u16 {
    InventorySettings::default().tag_population
}
fn default_report_every_n_tags() -> u16 {
    InventorySettings::default().report_every_n_tags
}
fn default_connect_timeout_ms() -> u64 {
    duration_ms(client_defaults().connect_timeout)
}
fn default_response_timeout_ms() -> u64 {
    duration_ms(client_defaults().response_timeout)
}
fn default_keepalive_interval_ms() -> u64 {
    duration_ms(client_defaults().keepalive_interval)
}
fn default_keepalive_misses() -> u32 {
    client_defaults().keepalive_misses
}
fn default_backoff_initial_ms() -> u64 {
    duration_ms(client_defaults().backoff_initial)
}
fn default_backoff_max_ms() -> u64 {
    duration_ms(client_defaults().backoff_max)
}

/// `[reader]`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct ReaderSettings {
    /// Host name or address (an IPv6 address without brackets).
    pub host: String,
    /// TCP port.
    pub port: u16,
    /// Antenna ports, in file order.
    pub antennas: Vec<u16>,
    /// Power for every antenna, dBm; `None`: the reader's maximum.
    pub power_dbm: Option<f64>,
    /// Per-antenna power overriding `power_dbm`, dBm.
    pub antenna_power_dbm: BTreeMap<u16, f64>,
    /// Reader mode.
    pub mode: ReaderMode,
    /// Impinj search mode.
    pub search_mode: SearchMode,
    /// Gen2 session 0..=3.
    pub session: u8,
    /// Expected tag population.
    pub tag_population: u16,
    /// Report after every N tags.
    pub report_every_n_tags: u16,
    /// Hop table; `None`: the reader's first.
    pub hop_table_id: Option<u16>,
    /// Region to check at connect.
    pub expected_region: Option<Region>,
    /// Reset to factory defaults before configuring.
    pub reset_to_factory_defaults: bool,
    /// TCP connect timeout.
    pub connect_timeout: Duration,
    /// Per-request response timeout.
    pub response_timeout: Duration,
    /// Keepalive period; zero disables.
    pub keepalive_interval: Duration,
    /// Missed keepalives before the link is dead.
    pub keepalive_misses: u32,
    /// First reconnection delay.
    pub backoff_initial: Duration,
    /// Longest reconnection delay.
    pub backoff_max: Duration,
    /// LLRP over TLS; `None`: plain TCP.
    pub tls: Option<ReaderTls>,
    /// `[reader.tls]` as written while `enabled = false` (kept so the effective file keeps it).
    pub tls_disabled: Option<ReaderTlsFile>,
}

impl ReaderSettings {
    /// `host:port` as the client connects to it (`[v6]:port` for an IPv6 address).
    pub fn addr(&self) -> String {
        if self.host.contains(':') {
            format!("[{}]:{}", self.host, self.port)
        } else {
            format!("{}:{}", self.host, self.port)
        }
    }

    /// The LLRP client's configuration: these settings, the client's defaults for the rest
    /// (ROSpecID, report fields, largest message).
    pub fn client_config(&self) -> ClientConfig {
        let mut c = ClientConfig::new(self.addr());
        c.connect_timeout = self.connect_timeout;
        c.response_timeout = self.response_timeout;
        c.keepalive_interval = self.keepalive_interval;
        c.keepalive_misses = self.keepalive_misses;
        c.reset_to_factory_defaults = self.reset_to_factory_defaults;
        c.backoff_initial = self.backoff_initial;
        c.backoff_max = self.backoff_max;
        c.tls = self.tls.as_ref().map(|t| t.client.clone());
        c.inventory = InventorySettings {
            antennas: self.antennas.clone(),
            power_dbm: self.power_dbm,
            antenna_power_dbm: self.antenna_power_dbm.clone(),
            mode_identifier: self.mode.0,
            session: self.session,
            search_mode: Some(self.search_mode.code()),
            tag_population: self.tag_population,
            report_every_n_tags: self.report_every_n_tags,
            hop_table_id: self.hop_table_id,
            ..InventorySettings::default()
        };
        c
    }

    /// Checks what the reader reported about itself against `expected_region` (other
    /// settings — mode, antennas, power, hop table — are checked by the client when it builds
    /// the ROSpec).
    ///
    /// # Errors
    /// A message naming `reader.expected_region`, what was expected and what the reader
    /// reports.
    pub fn check_capabilities(&self, caps: &ReaderCapabilities) -> Result<(), String> {
        let Some(region) = self.expected_region else {
            return Ok(());
        };
        let Some(reg) = caps.regulatory.as_ref() else {
            return Err(format!(
                "reader.expected_region: expected {}, but the reader reports no \
                 RegulatoryCapabilities",
                region.name()
            ));
        };
        if region.matches(reg.country_code, reg.communications_standard) {
            Ok(())
        } else {
            Err(format!(
                "reader.expected_region: expected {}, but the reader reports CountryCode {} and \
                 CommunicationsStandard {}",
                region.name(),
                reg.country_code,
                reg.communications_standard
            ))
        }
    }

    /// These settings as written in the file.
    pub fn to_file(&self) -> ReaderFile {
        ReaderFile {
            address: self.addr(),
            antennas: self.antennas.clone(),
            power_dbm: self.power_dbm,
            reader_mode: self.mode,
            search_mode: self.search_mode,
            session: self.session,
            tag_population: self.tag_population,
            report_every_n_tags: self.report_every_n_tags,
            hop_table_id: self.hop_table_id,
            expected_region: self.expected_region,
            reset_to_factory_defaults: self.reset_to_factory_defaults,
            connect_timeout_ms: duration_ms(self.connect_timeout),
            response_timeout_ms: duration_ms(self.response_timeout),
            keepalive_interval_ms: duration_ms(self.keepalive_interval),
            keepalive_misses: self.keepalive_misses,
            backoff_initial_ms: duration_ms(self.backoff_initial),
            backoff_max_ms: duration_ms(self.backoff_max),
            antenna_power_dbm: antenna_keys(&self.antenna_power_dbm),
            tls: match &self.tls {
                Some(t) => Some(t.to_file()),
                None => self.tls_disabled.clone(),
            },
        }
    }
}

/// Splits `address` into host and port (see [`ReaderFile::address`]); port 5084 when none is
/// given.
///
/// # Errors
/// What is wrong with it, and what is allowed.
pub fn parse_address(address: &str) -> Result<(String, u16), String> {
    split_address(address).map(|(h, p)| (h, p.unwrap_or(DEFAULT_PORT)))
}

/// Splits `address` into host and the port it gives, if any.
///
/// # Errors
/// What is wrong with it, and what is allowed.
pub fn split_address(address: &str) -> Result<(String, Option<u16>), String> {
    let a = address.trim();
    let allowed = "expected a host name or IP address with an optional :port, e.g. \
                   \"192.0.2.10\", \"reader.local:5084\" or \"[2001:db8::1]:5084\"";
    if a.is_empty() {
        return Err(format!("is empty: {allowed}"));
    }
    let (host, port) = if let Some(rest) = a.strip_prefix('[') {
        let Some((host, after)) = rest.split_once(']') else {
            return Err(format!("{address:?} has no closing ']': {allowed}"));
        };
        if host.parse::<std::net::Ipv6Addr>().is_err() {
            return Err(format!("{host:?} is not an IPv6 address: {allowed}"));
        }
        match after {
            "" => (host, None),
            p => match p.strip_prefix(':') {
                Some(p) => (host, Some(p)),
                None => return Err(format!("{address:?}: {allowed}")),
            },
        }
    } else if a.matches(':').count() > 1 {
        // A bare IPv6 address: no port possible without brackets.
        if a.parse::<std::net::Ipv6Addr>().is_err() {
            return Err(format!("{address:?} is not an IPv6 address: {allowed}"));
        }
        (a, None)
    } else {
        match a.split_once(':') {
            Some((h, p)) => (h, Some(p)),
            None => (a, None),
        }
    };
    if !host.contains(':') {
        let ok = !host.is_empty()
            && host.len() <= 253
            && host
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.' || c == '_');
        if !ok {
            return Err(format!(
                "host {host:?} is not a host name or address: {allowed}"
            ));
        }
    }
    let port = match port {
        None => None,
        Some(p) => match p.parse::<u16>() {
            Ok(p) if p > 0 => Some(p),
            _ => return Err(format!("port {p:?} is not 1..=65535: {allowed}")),
        },
    };
    Ok((host.to_owned(), port))
}

impl ReaderFile {
    /// Checks every key, pushing problems; returns the settings built from what was valid
    /// (only used when there are no problems).
    pub(crate) fn validate(&self, c: &mut Check, base_dir: &Path) -> ReaderSettings {
        let tls_on = self.tls.as_ref().is_some_and(|t| t.enabled);
        let (host, port) = match split_address(&self.address) {
            // Without a port, LLRP over TLS is on 5085 (LLRP 1.0.1 section 18.2.1).
            Ok((h, p)) => (
                h,
                p.unwrap_or(if tls_on { LLRP_TLS_PORT } else { DEFAULT_PORT }),
            ),
            Err(e) => {
                c.push("reader.address", e);
                (String::new(), DEFAULT_PORT)
            }
        };
        // With a bad address there is no host to default the server name to: that check waits.
        let tls = self
            .tls
            .as_ref()
            .and_then(|t| t.validate(c, &host, base_dir));
        let tls_disabled = self.tls.clone().filter(|t| !t.enabled);
        if self.antennas.is_empty() {
            c.push(
                "reader.antennas",
                "must list at least one antenna port (1..=4 on an R420)",
            );
        }
        for (i, a) in self.antennas.iter().enumerate() {
            let key = format!("reader.antennas[{i}]");
            if !R420_PORTS.contains(a) {
                c.push(&key, format!("{a} is not an R420 antenna port (1..=4)"));
            } else if let Some(j) = self.antennas.iter().take(i).position(|b| b == a) {
                c.push(
                    &key,
                    format!("port {a} is listed twice (also reader.antennas[{j}])"),
                );
            }
        }
        let (lo, hi) = R420_POWER_DBM;
        if let Some(p) = self.power_dbm {
            c.range_f64("reader.power_dbm", p, lo, hi, " dBm");
        }
        let mut antenna_power_dbm = BTreeMap::new();
        for (k, p) in &self.antenna_power_dbm {
            let key = format!("reader.antenna_power_dbm.{k}");
            match k.trim().parse::<u16>() {
                Ok(a) if self.antennas.contains(&a) => {
                    if c.range_f64(&key, *p, lo, hi, " dBm") {
                        antenna_power_dbm.insert(a, *p);
                    }
                }
                _ => c.push(
                    &key,
                    format!(
                        "{k:?} is not one of reader.antennas {:?}: keys are antenna ports",
                        self.antennas
                    ),
                ),
            }
        }
        c.range_u64("reader.session", u64::from(self.session), 0, 3);
        c.range_u64(
            "reader.tag_population",
            u64::from(self.tag_population),
            1,
            65_535,
        );
        c.range_u64(
            "reader.report_every_n_tags",
            u64::from(self.report_every_n_tags),
            1,
            65_535,
        );
        if let Some(h) = self.hop_table_id {
            c.range_u64("reader.hop_table_id", u64::from(h), 1, 255);
        }
        c.range_u64(
            "reader.connect_timeout_ms",
            self.connect_timeout_ms,
            100,
            600_000,
        );
        c.range_u64(
            "reader.response_timeout_ms",
            self.response_timeout_ms,
            100,
            600_000,
        );
        if self.keepalive_interval_ms != 0 {
            c.range_u64(
                "reader.keepalive_interval_ms",
                self.keepalive_interval_ms,
                100,
                600_000,
            );
        }
        c.range_u64(
            "reader.keepalive_misses",
            u64::from(self.keepalive_misses),
            1,
            100,
        );
        c.range_u64(
            "reader.backoff_initial_ms",
            self.backoff_initial_ms,
            1,
            3_600_000,
        );
        c.range_u64(
            "reader.backoff_max_ms",
            self.backoff_max_ms,
            self.backoff_initial_ms.clamp(1, 3_600_000),
            3_600_000,
        );
        ReaderSettings {
            host,
            port,
            antennas: self.antennas.clone(),
            power_dbm: self.power_dbm,
            antenna_power_dbm,
            mode: self.reader_mode,
            search_mode: self.search_mode,
            session: self.session,
            tag_population: self.tag_population,
            report_every_n_tags: self.report_every_n_tags,
            hop_table_id: self.hop_table_id,
            expected_region: self.expected_region,
            reset_to_factory_defaults: self.reset_to_factory_defaults,
            connect_timeout: Duration::from_millis(self.connect_timeout_ms),
            response_timeout: Duration::from_millis(self.response_timeout_ms),
            keepalive_interval: Duration::from_millis(self.keepalive_interval_ms),
            keepalive_misses: self.keepalive_misses,
            backoff_initial: Duration::from_millis(self.backoff_initial_ms),
            backoff_max: Duration::from_millis(self.backoff_max_ms),
            tls,
            tls_disabled,
        }
    }
}
