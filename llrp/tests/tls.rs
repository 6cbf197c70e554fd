//! LLRP over TLS, client against the emulator over loopback, with certificates made here
//! (rcgen): a pinned self-signed reader certificate, a CA-issued one checked by name, a client
//! certificate the reader demands; and every way it must fail, each with a message that says
//! why and never a plaintext fallback.

use std::time::Duration;

use llrp::client::{ClientConfig, ClientError, InventorySettings, Session};
use llrp::emulator::{self, EmulatorConfig, EmulatorHandle, SimpleField};
use llrp::tls::{
    certificates_from_pem_or_der, private_key_from_pem, sha256_fingerprint, ClientIdentity,
    ReaderTrust, TlsClientSettings, TlsServer, TlsServerSettings,
};
use rcgen::{BasicConstraints, CertificateParams, IsCa, KeyPair};

/// A self-signed certificate for `names` and its key, as PEM.
fn self_signed(names: &[&str]) -> (String, String) {
    let names: Vec<String> = names.iter().map(|s| (*s).to_owned()).collect();
    let ck = rcgen::generate_simple_self_signed(names).unwrap();
    (ck.cert.pem(), ck.signing_key.serialize_pem())
}

fn server(cert_pem: &str, key_pem: &str, client_cas: Option<&str>) -> TlsServer {
    TlsServerSettings {
        chain: certificates_from_pem_or_der(cert_pem.as_bytes()).unwrap(),
        key: private_key_from_pem(key_pem.as_bytes()).unwrap(),
        client_authorities: client_cas.map(|p| certificates_from_pem_or_der(p.as_bytes()).unwrap()),
    }
    .build()
    .unwrap()
}

async fn emulator(tls: Option<TlsServer>) -> EmulatorHandle {
    let cfg = EmulatorConfig {
        tls,
        ..EmulatorConfig::default()
    };
    emulator::spawn("127.0.0.1:0", cfg, Box::new(SimpleField::new(3, 7, 2_000)))
        .await
        .expect("bind loopback")
}

fn client(emu: &EmulatorHandle, tls: Option<TlsClientSettings>) -> ClientConfig {
    let mut c = ClientConfig::new(emu.addr.to_string());
    c.connect_timeout = Duration::from_secs(3);
    c.response_timeout = Duration::from_secs(2);
    c.inventory = InventorySettings {
        antennas: vec![1],
        ..InventorySettings::default()
    };
    c.tls = tls.map(|t| t.build().expect("client TLS settings"));
    c
}

fn pinned(cert_pem: &str) -> TlsClientSettings {
    TlsClientSettings {
        trust: ReaderTrust::Pinned(certificates_from_pem_or_der(cert_pem.as_bytes()).unwrap()),
        server_name: "127.0.0.1".into(),
        identity: None,
    }
}

async fn reads_with_phase(cfg: &ClientConfig) -> Vec<llrp::TagRead> {
    let mut s = Session::start(cfg, None).await.expect("TLS session");
    let mut reads = Vec::new();
    while reads.len() < 20 {
        tokio::time::timeout(Duration::from_secs(5), s.next_reads(&mut reads))
            .await
            .expect("reads within 5 s")
            .expect("session alive");
    }
    s.stop().await.expect("clean stop over TLS");
    reads
}

async fn start_error(cfg: &ClientConfig) -> ClientError {
    match Session::start(cfg, None).await {
        Ok(_) => panic!("the session started"),
        Err(e) => e,
    }
}

#[tokio::test]
async fn a_pinned_reader_certificate_gives_reads_with_phase() {
    let (cert, key) = self_signed(&["speedwayr-10-01-02"]);
    let emu = emulator(Some(server(&cert, &key, None))).await;
    let reads = reads_with_phase(&client(&emu, Some(pinned(&cert)))).await;
    assert!(reads.iter().all(|r| r
        .phase_rad
        .is_some_and(|p| (0.0..std::f64::consts::TAU).contains(&p))));
    assert!(reads
        .iter()
        .all(|r| r.rssi_dbm.is_some() && r.antenna == Some(1)));
    emu.shutdown().await;
}

#[tokio::test]
async fn another_certificate_than_the_pinned_one_is_refused_naming_both_fingerprints() {
    let (cert, key) = self_signed(&["reader"]);
    let (other, _) = self_signed(&["reader"]);
    let emu = emulator(Some(server(&cert, &key, None))).await;
    let e = start_error(&client(&emu, Some(pinned(&other)))).await;
    let msg = e.to_string();
    assert!(matches!(e, ClientError::Tls(_)), "{e:?}");
    let presented =
        sha256_fingerprint(certificates_from_pem_or_der(cert.as_bytes()).unwrap()[0].as_ref());
    let wanted =
        sha256_fingerprint(certificates_from_pem_or_der(other.as_bytes()).unwrap()[0].as_ref());
    assert!(msg.contains("is not the pinned one"), "{msg}");
    assert!(msg.contains(&presented) && msg.contains(&wanted), "{msg}");
    assert!(
        msg.contains(&emu.addr.to_string()),
        "names the reader: {msg}"
    );
    emu.shutdown().await;
}

#[tokio::test]
async fn tls_to_a_plaintext_port_and_plaintext_to_a_tls_port_fail_saying_so() {
    let (cert, key) = self_signed(&["reader"]);
    let plain = emulator(None).await;
    let e = start_error(&client(&plain, Some(pinned(&cert)))).await;
    assert!(matches!(e, ClientError::Tls(_)), "{e:?}");
    // The emulator answers a TLS hello as a real reader would a bad LLRP header: it closes
    // (or, had its ConnectionAttemptEvent gone out first, rustls finds no TLS record in it).
    let m = e.to_string();
    assert!(
        m.contains("a plaintext LLRP port") || m.contains("does not speak TLS"),
        "{m}"
    );
    plain.shutdown().await;

    let tls = emulator(Some(server(&cert, &key, None))).await;
    let mut cfg = client(&tls, None);
    cfg.response_timeout = Duration::from_millis(500);
    let e = start_error(&cfg).await;
    assert!(matches!(e, ClientError::NoConnectionEvent(_)), "{e:?}");
    assert!(e.to_string().contains("over TLS"), "{e}");
    tls.shutdown().await;
}

/// A CA, and a reader certificate it issued for `name` (a DNS name or an IP address).
fn ca_and_reader(name: &str) -> (String, String, String) {
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let ca_key = KeyPair::generate().unwrap();
    let ca = ca_params.self_signed(&ca_key).unwrap();
    let issuer = rcgen::Issuer::new(ca_params, ca_key);
    let reader_key = KeyPair::generate().unwrap();
    let reader = CertificateParams::new(vec![name.to_owned()])
        .unwrap()
        .signed_by(&reader_key, &issuer)
        .unwrap();
    (ca.pem(), reader.pem(), reader_key.serialize_pem())
}

#[tokio::test]
async fn a_ca_issued_reader_certificate_is_checked_against_the_server_name() {
    let (ca, cert, key) = ca_and_reader("reader-7.gantry.example");
    let emu = emulator(Some(server(&cert, &key, None))).await;
    let by_ca = |name: &str| TlsClientSettings {
        trust: ReaderTrust::Authorities(certificates_from_pem_or_der(ca.as_bytes()).unwrap()),
        server_name: name.into(),
        identity: None,
    };
    let reads = reads_with_phase(&client(&emu, Some(by_ca("reader-7.gantry.example")))).await;
    assert!(reads.iter().all(|r| r.phase_rad.is_some()));

    let e = start_error(&client(&emu, Some(by_ca("reader-8.gantry.example")))).await;
    assert!(
        e.to_string().contains("does not name the server name"),
        "{e}"
    );

    // A CA that did not issue it.
    let (other_ca, _, _) = ca_and_reader("reader-7.gantry.example");
    let mut s = by_ca("reader-7.gantry.example");
    s.trust = ReaderTrust::Authorities(certificates_from_pem_or_der(other_ca.as_bytes()).unwrap());
    let e = start_error(&client(&emu, Some(s))).await;
    assert!(e.to_string().contains("not issued by a trusted CA"), "{e}");
    emu.shutdown().await;
}

#[tokio::test]
async fn a_reader_that_demands_a_client_certificate_gets_ours_and_refuses_none() {
    let (cert, key) = self_signed(&["reader"]);
    let (client_cert, client_key) = self_signed(&["tagsight-host"]);
    let emu = emulator(Some(server(&cert, &key, Some(&client_cert)))).await;

    let e = start_error(&client(&emu, Some(pinned(&cert)))).await;
    assert!(matches!(e, ClientError::Tls(_)), "{e:?}");
    assert!(e.to_string().contains("wants a client certificate"), "{e}");

    let mut with_identity = pinned(&cert);
    with_identity.identity = Some(ClientIdentity {
        chain: certificates_from_pem_or_der(client_cert.as_bytes()).unwrap(),
        key: private_key_from_pem(client_key.as_bytes()).unwrap(),
    });
    let reads = reads_with_phase(&client(&emu, Some(with_identity))).await;
    assert!(reads.iter().all(|r| r.phase_rad.is_some()));
    assert!(
        emu.stats
            .tls_handshakes_failed
            .load(std::sync::atomic::Ordering::Relaxed)
            >= 1,
        "the reader counted the client without a certificate"
    );
    emu.shutdown().await;
}
