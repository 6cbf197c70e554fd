//! LLRP over TLS (LLRP 1.0.1 section 18.2; LLRP 1.1 section 20.2): the client's and the
//! emulator's TLS, with rustls and its ring provider.
//!
//! LLRP itself has no authentication: whoever reaches a reader's port 5084 can reconfigure it,
//! and whoever sits on the path reads and alters every report. The standard lets both ends
//! speak TLS instead, by default on port [`LLRP_TLS_PORT`] (5085, IANA "llrp" over TLS), and
//! leaves how the certificates are provisioned to the vendor. A reader usually presents a
//! self-signed certificate of its own; the client trusts the reader in one of two ways
//! ([`ReaderTrust`]):
//!
//! - **Pinned**: the reader must present exactly one of the given certificates (byte for byte)
//!   and prove in the handshake that it holds that certificate's private key. No CA, host name
//!   or validity period is checked: the pinned certificate *is* the reader's identity, as an
//!   SSH host key is. This is what a reader's self-signed certificate calls for (it names no
//!   host the client can check, and nobody vouches for it).
//! - **Authorities**: the reader's certificate must chain to one of the given CA certificates,
//!   be valid now and name the server name (webpki, as a browser checks a web server).
//!
//! A client certificate and key ([`ClientIdentity`]) are sent when the reader asks for one.
//! There is never a fallback to plaintext: a client configured for TLS either completes the
//! handshake or fails with a [`crate::client::ClientError::Tls`] that says why
//! ([`describe_handshake_error`]).
//!
//! The certificate and key parsers ([`certificates_from_pem_or_der`],
//! [`private_key_from_pem`]) take bytes: the caller reads the files (and names them in its
//! errors). [`LlrpStream`] is the byte stream the client and the emulator frame LLRP on:
//! plain TCP, or TLS over TCP.

use std::fmt;
use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};

use rustls::client::danger::{HandshakeSignatureValid, ServerCertVerified, ServerCertVerifier};
use rustls::crypto::{CryptoProvider, WebPkiSupportedAlgorithms};
use rustls::pki_types::pem::PemObject;
use rustls::pki_types::UnixTime;
use rustls::{CertificateError, DigitallySignedStruct, OtherError, RootCertStore, SignatureScheme};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;

pub use rustls::pki_types::{CertificateDer, PrivateKeyDer, ServerName};

/// LLRP's TLS port (LLRP 1.0.1 section 18.2.1: "The default port for TLS-LLRP connections is
/// 5085, as established by IANA").
pub const LLRP_TLS_PORT: u16 = 5085;

/// The crypto provider every TLS configuration here is built with: ring (TLS 1.3 and 1.2
/// suites with AES-GCM and ChaCha20-Poly1305, X25519 and the NIST curves). rustls 0.23.48
/// deprecated it for having no post-quantum key exchange, which only its aws-lc-rs provider
/// has; aws-lc-rs needs cmake and nasm to build, and a reader on a wired LAN that offers
/// post-quantum groups is not known (docs/SECURITY.md), so ring it is.
#[allow(deprecated)]
pub fn provider() -> Arc<CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

// ---------------------------------------------------------------------------------------------
// Certificates and keys from bytes
// ---------------------------------------------------------------------------------------------

/// Why certificate or key bytes are not usable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PemError {
    /// The text has PEM markers but a section is broken (what and where, from the parser).
    #[error("not valid PEM: {0}")]
    Malformed(String),
    /// No section of the kind wanted (`CERTIFICATE`, or a private key).
    #[error("{}", missing_text(.0))]
    Missing(&'static str),
    /// A certificate that rustls/webpki cannot parse as X.509.
    #[error("certificate {index} (0-based) is not a valid X.509 certificate: {reason}")]
    BadCertificate {
        /// Which certificate of the file.
        index: usize,
        /// The parser's reason.
        reason: String,
    },
}

fn missing_text(kind: &str) -> String {
    let der = if kind == "CERTIFICATE" {
        ", or one DER certificate"
    } else {
        ""
    };
    format!("holds no {kind}: expected a PEM file with a \"-----BEGIN {kind}-----\" section{der}")
}

/// Every certificate of a PEM file (`-----BEGIN CERTIFICATE-----` sections, in file order; other
/// sections are skipped), or the one certificate of a DER file. Each is checked to parse as
/// X.509.
///
/// # Errors
/// [`PemError::Malformed`], [`PemError::Missing`] (no certificate at all),
/// [`PemError::BadCertificate`].
pub fn certificates_from_pem_or_der(
    bytes: &[u8],
) -> Result<Vec<CertificateDer<'static>>, PemError> {
    let certs: Vec<CertificateDer<'static>> = if looks_like_pem(bytes) {
        CertificateDer::pem_slice_iter(bytes)
            .collect::<Result<_, _>>()
            .map_err(|e| PemError::Malformed(e.to_string()))?
    } else if bytes.first() == Some(&0x30) {
        // A DER SEQUENCE: one certificate as some readers' web pages hand it out.
        vec![CertificateDer::from(bytes.to_vec())]
    } else {
        Vec::new()
    };
    if certs.is_empty() {
        return Err(PemError::Missing("CERTIFICATE"));
    }
    for (index, c) in certs.iter().enumerate() {
        // Parsing it as a trust anchor parses the whole certificate (webpki).
        let mut store = RootCertStore::empty();
        store.add(c.clone()).map_err(|e| PemError::BadCertificate {
            index,
            reason: e.to_string(),
        })?;
    }
    Ok(certs)
}

/// The first private key of a PEM file: PKCS#8 (`PRIVATE KEY`), PKCS#1 (`RSA PRIVATE KEY`) or
/// SEC1 (`EC PRIVATE KEY`). An encrypted key is not supported.
///
/// # Errors
/// [`PemError::Malformed`], [`PemError::Missing`].
pub fn private_key_from_pem(bytes: &[u8]) -> Result<PrivateKeyDer<'static>, PemError> {
    use rustls::pki_types::pem::Error as E;
    if !looks_like_pem(bytes) {
        return Err(PemError::Missing("PRIVATE KEY"));
    }
    match PrivateKeyDer::from_pem_slice(bytes) {
        Ok(k) => Ok(k),
        Err(E::NoItemsFound) => Err(PemError::Missing("PRIVATE KEY")),
        Err(e) => Err(PemError::Malformed(e.to_string())),
    }
}

fn looks_like_pem(bytes: &[u8]) -> bool {
    bytes.windows(11).any(|w| w == b"-----BEGIN ")
}

/// SHA-256 of a certificate's DER bytes as `openssl x509 -noout -fingerprint -sha256` prints
/// it: upper-case hex pairs joined by colons.
pub fn sha256_fingerprint(cert: &[u8]) -> String {
    let d = ring::digest::digest(&ring::digest::SHA256, cert);
    d.as_ref()
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(":")
}

// ---------------------------------------------------------------------------------------------
// Client
// ---------------------------------------------------------------------------------------------

/// Which reader certificates the client accepts (see the module docs).
#[derive(Debug, Clone)]
pub enum ReaderTrust {
    /// The reader presents one of these certificates exactly, and holds its key.
    Pinned(Vec<CertificateDer<'static>>),
    /// The reader's certificate chains to one of these CAs, is valid now and names the server.
    Authorities(Vec<CertificateDer<'static>>),
}

/// A client certificate chain (leaf first) and its private key.
#[derive(Debug)]
pub struct ClientIdentity {
    /// The certificate chain, leaf first.
    pub chain: Vec<CertificateDer<'static>>,
    /// The leaf's private key.
    pub key: PrivateKeyDer<'static>,
}

impl Clone for ClientIdentity {
    fn clone(&self) -> Self {
        Self {
            chain: self.chain.clone(),
            key: self.key.clone_key(),
        }
    }
}

/// What the client's TLS needs.
#[derive(Debug, Clone)]
pub struct TlsClientSettings {
    /// How the reader is trusted.
    pub trust: ReaderTrust,
    /// The name sent in SNI and, with [`ReaderTrust::Authorities`], checked against the
    /// reader's certificate: a DNS name or an IP address.
    pub server_name: String,
    /// Sent when the reader asks for a client certificate.
    pub identity: Option<ClientIdentity>,
}

/// Why a TLS configuration cannot be built from the settings.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TlsSetupError {
    /// The server name is neither a DNS name nor an IP address.
    #[error("server name {name:?} is neither a DNS name nor an IP address")]
    ServerName {
        /// What was given.
        name: String,
    },
    /// No certificate to trust.
    #[error("no certificate to trust")]
    NoTrust,
    /// A CA certificate rustls refuses as a trust anchor.
    #[error("CA certificate {index} (0-based) is not usable as a trust anchor: {reason}")]
    Authority {
        /// Which one.
        index: usize,
        /// Why.
        reason: String,
    },
    /// The client certificate and key do not fit (mismatched, unsupported key type, empty
    /// chain).
    #[error("client certificate and key: {0}")]
    Identity(String),
    /// The emulator's certificate and key do not fit.
    #[error("server certificate and key: {0}")]
    ServerIdentity(String),
    /// Anything else rustls refused.
    #[error("{0}")]
    Other(String),
}

/// A ready TLS client configuration (cheap to clone).
#[derive(Clone)]
pub struct TlsClient {
    connector: tokio_rustls::TlsConnector,
    server_name: ServerName<'static>,
    trust: &'static str,
}

impl fmt::Debug for TlsClient {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("TlsClient")
            .field("server_name", &self.server_name)
            .field("trust", &self.trust)
            .finish_non_exhaustive()
    }
}

impl TlsClientSettings {
    /// Builds the client configuration: TLS 1.2 and 1.3, ring's cipher suites.
    ///
    /// # Errors
    /// [`TlsSetupError`]: a bad server name, no or unusable certificates to trust, a client
    /// certificate that does not match its key.
    pub fn build(&self) -> Result<TlsClient, TlsSetupError> {
        let server_name = ServerName::try_from(self.server_name.clone()).map_err(|_| {
            TlsSetupError::ServerName {
                name: self.server_name.clone(),
            }
        })?;
        let provider = provider();
        let builder = rustls::ClientConfig::builder_with_provider(provider.clone())
            .with_safe_default_protocol_versions()
            .map_err(|e| TlsSetupError::Other(e.to_string()))?;
        let (builder, trust) = match &self.trust {
            ReaderTrust::Pinned(certs) => {
                if certs.is_empty() {
                    return Err(TlsSetupError::NoTrust);
                }
                let verifier = PinnedReaderVerifier {
                    pinned: certs.clone(),
                    algorithms: provider.signature_verification_algorithms,
                };
                (
                    builder
                        .dangerous()
                        .with_custom_certificate_verifier(Arc::new(verifier)),
                    "pinned",
                )
            }
            ReaderTrust::Authorities(cas) => {
                if cas.is_empty() {
                    return Err(TlsSetupError::NoTrust);
                }
                let mut roots = RootCertStore::empty();
                for (index, c) in cas.iter().enumerate() {
                    roots.add(c.clone()).map_err(|e| TlsSetupError::Authority {
                        index,
                        reason: e.to_string(),
                    })?;
                }
                (builder.with_root_certificates(roots), "authorities")
            }
        };
        let config = match &self.identity {
            Some(id) => builder
                .with_client_auth_cert(id.chain.clone(), id.key.clone_key())
                .map_err(|e| TlsSetupError::Identity(describe_setup_error(&e)))?,
            None => builder.with_no_client_auth(),
        };
        Ok(TlsClient {
            connector: tokio_rustls::TlsConnector::from(Arc::new(config)),
            server_name,
            trust,
        })
    }
}

impl TlsClient {
    /// Runs the TLS handshake over a connected socket.
    ///
    /// # Errors
    /// The handshake's I/O error; [`describe_handshake_error`] words it.
    pub async fn handshake(&self, tcp: TcpStream) -> io::Result<LlrpStream> {
        let s = self
            .connector
            .connect(self.server_name.clone(), tcp)
            .await?;
        Ok(LlrpStream::Tls(Box::new(tokio_rustls::TlsStream::Client(
            s,
        ))))
    }

    /// `"pinned"` or `"authorities"`: how the reader is trusted (for logs).
    pub fn trust(&self) -> &'static str {
        self.trust
    }
}

fn describe_setup_error(e: &rustls::Error) -> String {
    match e {
        rustls::Error::InconsistentKeys(rustls::InconsistentKeys::KeyMismatch) => {
            "the private key is not the certificate's (their public keys differ)".to_owned()
        }
        other => other.to_string(),
    }
}

/// The reader presented a certificate that is not pinned.
#[derive(Debug)]
struct NotPinned {
    presented: String,
    pinned: Vec<String>,
}

impl fmt::Display for NotPinned {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "the reader's certificate (SHA-256 {}) is not the pinned one (SHA-256 {})",
            self.presented,
            self.pinned.join(" or ")
        )
    }
}

impl std::error::Error for NotPinned {}

/// Accepts the pinned certificates only; the handshake signature is checked against the
/// pinned certificate's key, so a reader that merely copied the certificate is refused.
#[derive(Debug)]
struct PinnedReaderVerifier {
    pinned: Vec<CertificateDer<'static>>,
    algorithms: WebPkiSupportedAlgorithms,
}

impl ServerCertVerifier for PinnedReaderVerifier {
    fn verify_server_cert(
        &self,
        end_entity: &CertificateDer<'_>,
        _intermediates: &[CertificateDer<'_>],
        _server_name: &ServerName<'_>,
        _ocsp_response: &[u8],
        _now: UnixTime,
    ) -> Result<ServerCertVerified, rustls::Error> {
        if self
            .pinned
            .iter()
            .any(|p| p.as_ref() == end_entity.as_ref())
        {
            return Ok(ServerCertVerified::assertion());
        }
        Err(rustls::Error::InvalidCertificate(CertificateError::Other(
            OtherError(Arc::new(NotPinned {
                presented: sha256_fingerprint(end_entity),
                pinned: self.pinned.iter().map(|c| sha256_fingerprint(c)).collect(),
            })),
        )))
    }

    fn verify_tls12_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        rustls::crypto::verify_tls12_signature(message, cert, dss, &self.algorithms)
    }

    fn verify_tls13_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        rustls::crypto::verify_tls13_signature(message, cert, dss, &self.algorithms)
    }

    fn supported_verify_schemes(&self) -> Vec<SignatureScheme> {
        self.algorithms.supported_schemes()
    }
}

/// Words a failed handshake for an operator: what rustls said, and what it most likely means
/// for an LLRP reader at `addr`.
pub fn describe_handshake_error(addr: &str, e: &io::Error) -> String {
    use rustls::AlertDescription as A;
    let inner = e.get_ref().and_then(|i| i.downcast_ref::<rustls::Error>());
    let hint = match inner {
        Some(rustls::Error::InvalidCertificate(CertificateError::Other(o))) => {
            return format!("{addr}: TLS handshake refused: {}", o.0);
        }
        Some(rustls::Error::InvalidCertificate(
            CertificateError::UnknownIssuer
            | CertificateError::BadSignature
            | CertificateError::UnsupportedSignatureAlgorithmContext { .. },
        )) => {
            "the reader's certificate was not issued by a trusted CA (pin the reader's own \
             certificate instead when it is self-signed)"
        }
        Some(rustls::Error::InvalidCertificate(CertificateError::NotValidForName))
        | Some(rustls::Error::InvalidCertificate(CertificateError::NotValidForNameContext {
            ..
        })) => "the reader's certificate does not name the server name asked for",
        Some(rustls::Error::InvalidCertificate(
            CertificateError::Expired | CertificateError::ExpiredContext { .. },
        )) => "the reader's certificate has expired",
        Some(rustls::Error::InvalidMessage(_))
        | Some(rustls::Error::InappropriateMessage { .. }) => {
            "the peer does not speak TLS here: is this a plaintext LLRP port? (LLRP over TLS is \
             port 5085 by default)"
        }
        Some(rustls::Error::AlertReceived(A::CertificateRequired | A::BadCertificate)) => {
            "the reader wants a client certificate it accepts"
        }
        Some(rustls::Error::AlertReceived(A::ProtocolVersion)) => {
            "the reader offers no TLS version this client speaks (1.2 or 1.3)"
        }
        Some(rustls::Error::AlertReceived(A::HandshakeFailure)) => {
            "the reader and this client share no cipher suite, or the reader refused the client"
        }
        Some(rustls::Error::PeerIncompatible(_)) => {
            "the reader's TLS is incompatible with this client (TLS 1.2 or 1.3, ring's suites)"
        }
        Some(_) => "",
        None if e.kind() == io::ErrorKind::UnexpectedEof
            || e.kind() == io::ErrorKind::ConnectionReset =>
        {
            "the peer closed the connection during the handshake: a plaintext LLRP port does \
             so on a TLS hello (LLRP over TLS is port 5085 by default), a TLS reader when it \
             wants a client certificate it did not get"
        }
        None => "",
    };
    if hint.is_empty() {
        format!("{addr}: TLS handshake failed: {e}")
    } else {
        format!("{addr}: TLS handshake failed: {e}: {hint}")
    }
}

/// Words an I/O error of an established TLS session when TLS itself failed (an alert from the
/// reader, a record that does not decrypt); `None` for a plain socket error. With TLS 1.3 a
/// reader refuses a client certificate only after the client's side of the handshake is done,
/// so its alert arrives here, on the first read.
pub fn describe_session_error(addr: &str, e: &io::Error) -> Option<String> {
    use rustls::AlertDescription as A;
    let inner = e.get_ref()?.downcast_ref::<rustls::Error>()?;
    let hint = match inner {
        rustls::Error::AlertReceived(A::CertificateRequired | A::BadCertificate) => {
            ": the reader wants a client certificate it accepts (reader.tls.client_certificate_file)"
        }
        rustls::Error::AlertReceived(A::UnknownCA | A::AccessDenied) => {
            ": the reader does not accept this client's certificate"
        }
        _ => "",
    };
    Some(format!("{addr}: TLS session failed: {inner}{hint}"))
}

// ---------------------------------------------------------------------------------------------
// Server (the emulator)
// ---------------------------------------------------------------------------------------------

/// What the emulator's TLS needs.
#[derive(Debug)]
pub struct TlsServerSettings {
    /// The server's certificate chain, leaf first.
    pub chain: Vec<CertificateDer<'static>>,
    /// Its private key.
    pub key: PrivateKeyDer<'static>,
    /// When set, a client must present a certificate issued by one of these CAs (or one of
    /// these self-signed certificates).
    pub client_authorities: Option<Vec<CertificateDer<'static>>>,
}

/// A ready TLS server configuration (cheap to clone).
#[derive(Clone)]
pub struct TlsServer {
    acceptor: tokio_rustls::TlsAcceptor,
}

impl fmt::Debug for TlsServer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("TlsServer").finish_non_exhaustive()
    }
}

impl TlsServerSettings {
    /// Builds the server configuration.
    ///
    /// # Errors
    /// [`TlsSetupError::ServerIdentity`] (certificate and key do not fit),
    /// [`TlsSetupError::Authority`] (an unusable client CA).
    pub fn build(&self) -> Result<TlsServer, TlsSetupError> {
        let provider = provider();
        let builder = rustls::ServerConfig::builder_with_provider(provider.clone())
            .with_safe_default_protocol_versions()
            .map_err(|e| TlsSetupError::Other(e.to_string()))?;
        let builder = match &self.client_authorities {
            Some(cas) => {
                let mut roots = RootCertStore::empty();
                for (index, c) in cas.iter().enumerate() {
                    roots.add(c.clone()).map_err(|e| TlsSetupError::Authority {
                        index,
                        reason: e.to_string(),
                    })?;
                }
                let verifier = rustls::server::WebPkiClientVerifier::builder_with_provider(
                    Arc::new(roots),
                    provider,
                )
                .build()
                .map_err(|e| TlsSetupError::Other(e.to_string()))?;
                builder.with_client_cert_verifier(verifier)
            }
            None => builder.with_no_client_auth(),
        };
        let config = builder
            .with_single_cert(self.chain.clone(), self.key.clone_key())
            .map_err(|e| TlsSetupError::ServerIdentity(describe_setup_error(&e)))?;
        Ok(TlsServer {
            acceptor: tokio_rustls::TlsAcceptor::from(Arc::new(config)),
        })
    }
}

impl TlsServer {
    /// Runs the server side of the handshake over an accepted socket.
    ///
    /// # Errors
    /// The handshake's I/O error.
    pub async fn handshake(&self, tcp: TcpStream) -> io::Result<LlrpStream> {
        let s = self.acceptor.accept(tcp).await?;
        Ok(LlrpStream::Tls(Box::new(tokio_rustls::TlsStream::Server(
            s,
        ))))
    }
}

// ---------------------------------------------------------------------------------------------
// The stream
// ---------------------------------------------------------------------------------------------

/// An LLRP byte stream: plain TCP, or TLS over TCP.
#[derive(Debug)]
pub enum LlrpStream {
    /// Plain TCP (port 5084).
    Tcp(TcpStream),
    /// TLS over TCP (port 5085), client or server side.
    Tls(Box<tokio_rustls::TlsStream<TcpStream>>),
}

impl LlrpStream {
    /// Whether the stream is TLS.
    pub fn is_tls(&self) -> bool {
        matches!(self, LlrpStream::Tls(_))
    }
}

impl AsyncRead for LlrpStream {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        match self.get_mut() {
            LlrpStream::Tcp(s) => Pin::new(s).poll_read(cx, buf),
            LlrpStream::Tls(s) => Pin::new(s.as_mut()).poll_read(cx, buf),
        }
    }
}

impl AsyncWrite for LlrpStream {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        match self.get_mut() {
            LlrpStream::Tcp(s) => Pin::new(s).poll_write(cx, buf),
            LlrpStream::Tls(s) => Pin::new(s.as_mut()).poll_write(cx, buf),
        }
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        match self.get_mut() {
            LlrpStream::Tcp(s) => Pin::new(s).poll_flush(cx),
            LlrpStream::Tls(s) => Pin::new(s.as_mut()).poll_flush(cx),
        }
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        match self.get_mut() {
            LlrpStream::Tcp(s) => Pin::new(s).poll_shutdown(cx),
            LlrpStream::Tls(s) => Pin::new(s.as_mut()).poll_shutdown(cx),
        }
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        match self.get_mut() {
            LlrpStream::Tcp(s) => Pin::new(s).poll_write_vectored(cx, bufs),
            LlrpStream::Tls(s) => Pin::new(s.as_mut()).poll_write_vectored(cx, bufs),
        }
    }

    fn is_write_vectored(&self) -> bool {
        match self {
            LlrpStream::Tcp(s) => s.is_write_vectored(),
            LlrpStream::Tls(s) => s.is_write_vectored(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pem_and_der_certificates_are_read_and_garbage_is_named() {
        let ck = rcgen::generate_simple_self_signed(vec!["reader.local".into()]).unwrap();
        let pem = ck.cert.pem();
        let der = ck.cert.der().to_vec();
        let from_pem = certificates_from_pem_or_der(pem.as_bytes()).unwrap();
        assert_eq!(from_pem.len(), 1);
        assert_eq!(from_pem[0].as_ref(), der.as_slice());
        assert_eq!(
            certificates_from_pem_or_der(&der).unwrap()[0].as_ref(),
            der.as_slice()
        );
        assert_eq!(
            certificates_from_pem_or_der(b"hello"),
            Err(PemError::Missing("CERTIFICATE"))
        );
        assert_eq!(
            certificates_from_pem_or_der(b""),
            Err(PemError::Missing("CERTIFICATE"))
        );
        // A key file given where a certificate belongs.
        let key = ck.signing_key.serialize_pem();
        assert_eq!(
            certificates_from_pem_or_der(key.as_bytes()),
            Err(PemError::Missing("CERTIFICATE"))
        );
        // PEM markers around garbage.
        let bad = "-----BEGIN CERTIFICATE-----\nMIIB!!!!\n-----END CERTIFICATE-----\n";
        assert!(matches!(
            certificates_from_pem_or_der(bad.as_bytes()),
            Err(PemError::Malformed(_))
        ));
        // Valid base64, not X.509.
        let not_x509 = "-----BEGIN CERTIFICATE-----\nMAMCAQE=\n-----END CERTIFICATE-----\n";
        assert!(matches!(
            certificates_from_pem_or_der(not_x509.as_bytes()),
            Err(PemError::BadCertificate { index: 0, .. })
        ));
        let cut = &pem[..pem.len() / 2];
        assert!(certificates_from_pem_or_der(cut.as_bytes()).is_err());
    }

    #[test]
    fn keys_are_read_from_pem_only() {
        let ck = rcgen::generate_simple_self_signed(vec!["x".into()]).unwrap();
        let key = ck.signing_key.serialize_pem();
        assert!(private_key_from_pem(key.as_bytes()).is_ok());
        assert_eq!(
            private_key_from_pem(ck.cert.pem().as_bytes()),
            Err(PemError::Missing("PRIVATE KEY"))
        );
        assert_eq!(
            private_key_from_pem(ck.signing_key.serialize_der().as_slice()),
            Err(PemError::Missing("PRIVATE KEY"))
        );
    }

    #[test]
    fn a_client_certificate_with_another_key_is_refused_at_setup() {
        let a = rcgen::generate_simple_self_signed(vec!["a".into()]).unwrap();
        let b = rcgen::generate_simple_self_signed(vec!["b".into()]).unwrap();
        let settings = TlsClientSettings {
            trust: ReaderTrust::Pinned(vec![a.cert.der().clone()]),
            server_name: "reader.local".into(),
            identity: Some(ClientIdentity {
                chain: vec![a.cert.der().clone()],
                key: private_key_from_pem(b.signing_key.serialize_pem().as_bytes()).unwrap(),
            }),
        };
        let e = settings.build().unwrap_err();
        assert!(
            matches!(&e, TlsSetupError::Identity(m) if m.contains("not the certificate's")),
            "{e}"
        );
        let bad_name = TlsClientSettings {
            server_name: "not a name!".into(),
            identity: None,
            ..settings
        };
        assert!(matches!(
            bad_name.build(),
            Err(TlsSetupError::ServerName { .. })
        ));
    }

    #[test]
    fn fingerprints_are_printed_as_openssl_does() {
        let f = sha256_fingerprint(b"abc");
        assert_eq!(
            f,
            "BA:78:16:BF:8F:01:CF:EA:41:41:40:DE:5D:AE:22:23:B0:03:61:A3:96:17:7A:9C:B4:10:FF:61:F2:00:15:AD"
        );
    }
}
