//! `[reader.tls]`: every bad value or file is a problem naming its key and the file, what is
//! valid builds the client's TLS, the port defaults to 5085, and the table round-trips.

use std::path::Path;

use super::*;

/// A `[reader.tls]` table using every key but `ca_file` (which excludes the pinned file), with
/// the files [`write_reader_and_client_certificates`] writes under `cal/`.
pub(super) const TLS_SECTION: &str = "[reader.tls]\nenabled = true\npinned_certificate_file = \"cal/reader.pem\"\nserver_name = \"reader-1.gantry.example\"\nclient_certificate_file = \"cal/client.pem\"\nclient_key_file = \"cal/client.key\"\n";

/// Writes `reader.pem` (a self-signed reader certificate), `client.pem` and `client.key` (a
/// client certificate and its key), `other.key` (another key) and `ca.pem` (a CA certificate)
/// into `dir`.
pub(super) fn write_reader_and_client_certificates(dir: &Path) {
    let reader = rcgen::generate_simple_self_signed(vec!["speedwayr-10-00-00".into()]).unwrap();
    std::fs::write(dir.join("reader.pem"), reader.cert.pem()).unwrap();
    let client = rcgen::generate_simple_self_signed(vec!["tagsight-host".into()]).unwrap();
    std::fs::write(dir.join("client.pem"), client.cert.pem()).unwrap();
    std::fs::write(dir.join("client.key"), client.signing_key.serialize_pem()).unwrap();
    let other = rcgen::KeyPair::generate().unwrap();
    std::fs::write(dir.join("other.key"), other.serialize_pem()).unwrap();
    let mut ca = rcgen::CertificateParams::new(Vec::<String>::new()).unwrap();
    ca.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    let ca_key = rcgen::KeyPair::generate().unwrap();
    std::fs::write(dir.join("ca.pem"), ca.self_signed(&ca_key).unwrap().pem()).unwrap();
}

fn tls_dir() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    std::fs::create_dir(d.path().join("cal")).unwrap();
    write_reader_and_client_certificates(&d.path().join("cal"));
    d
}

fn config(dir: &Path, address: &str, tls: &str) -> Result<Config, ConfigError> {
    let text = format!(
        "[reader]\naddress = \"{address}\"\nantennas = [1]\n[reader.tls]\n{tls}\n[[tasks]]\nkind = \"reads\"\n"
    );
    Config::from_toml_str(&text, Path::new("tls.toml"), dir)
}

/// The problems of a `[reader.tls]` table.
fn tls_problems(dir: &Path, tls: &str) -> Vec<Problem> {
    match config(dir, "192.0.2.10", tls) {
        Ok(_) => panic!("expected an invalid configuration:\n{tls}"),
        Err(ConfigError::Invalid { problems, .. }) => problems,
        Err(e) => panic!("expected Invalid, got {e}"),
    }
}

#[track_caller]
fn one_problem(dir: &Path, tls: &str, key: &str, needles: &[&str]) {
    let ps = tls_problems(dir, tls);
    let p = ps
        .iter()
        .find(|p| p.key == key)
        .unwrap_or_else(|| panic!("no problem with {key}; got {ps:#?}"));
    for n in needles {
        assert!(p.message.contains(n), "{key}: {:?} lacks {n:?}", p.message);
    }
    assert!(p.line_col.is_some(), "{key} is located in the file: {p:?}");
}

#[test]
fn a_pinned_reader_certificate_builds_tls_on_port_5085() {
    let d = tls_dir();
    let c = config(
        d.path(),
        "192.0.2.10",
        "enabled = true\npinned_certificate_file = \"cal/reader.pem\"",
    )
    .unwrap();
    let r = &c.reader;
    assert_eq!(r.port, 5085, "LLRP over TLS without a port: 5085");
    let tls = r.tls.as_ref().expect("TLS on");
    assert_eq!(
        tls.trust,
        TlsTrustFile::Pinned(d.path().join("cal/reader.pem"))
    );
    assert_eq!(tls.effective_server_name, "192.0.2.10");
    assert_eq!(tls.trusted_fingerprints.len(), 1);
    assert!(r.client_config().tls.is_some());
    assert!(c.to_string().contains(&tls.trusted_fingerprints[0]), "{c}");
    // An explicit port stays.
    let c = config(
        d.path(),
        "192.0.2.10:7000",
        "enabled = true\npinned_certificate_file = \"cal/reader.pem\"",
    )
    .unwrap();
    assert_eq!(c.reader.port, 7000);
}

#[test]
fn a_disabled_table_reads_nothing_and_keeps_plain_tcp() {
    let d = tls_dir();
    let c = config(
        d.path(),
        "192.0.2.10",
        "enabled = false\npinned_certificate_file = \"cal/none.pem\"",
    )
    .unwrap();
    assert_eq!(c.reader.port, 5084);
    assert!(c.reader.tls.is_none() && c.reader.client_config().tls.is_none());
    assert!(c.to_string().contains("plain TCP"), "{c}");
    let again = Config::from_toml_str(&c.to_toml().unwrap(), Path::new("e.toml"), d.path());
    assert_eq!(again.unwrap(), c, "the disabled table round-trips");
}

#[test]
fn every_bad_tls_value_names_its_key_and_file() {
    let d = tls_dir();
    let p = d.path();
    one_problem(
        p,
        "enabled = true",
        "reader.tls",
        &["pinned_certificate_file", "ca_file"],
    );
    one_problem(
        p,
        "enabled = true\npinned_certificate_file = \"cal/reader.pem\"\nca_file = \"cal/ca.pem\"",
        "reader.tls.ca_file",
        &["not both"],
    );
    let missing = p.join("cal/missing.pem");
    one_problem(
        p,
        "enabled = true\npinned_certificate_file = \"cal/missing.pem\"",
        "reader.tls.pinned_certificate_file",
        &[&missing.display().to_string(), "cannot read"],
    );
    // A key where the certificate belongs, a directory, garbage.
    one_problem(
        p,
        "enabled = true\npinned_certificate_file = \"cal/client.key\"",
        "reader.tls.pinned_certificate_file",
        &["client.key", "holds no CERTIFICATE"],
    );
    one_problem(
        p,
        "enabled = true\nca_file = \"cal\"",
        "reader.tls.ca_file",
        &["cannot read"],
    );
    std::fs::write(
        p.join("cal/garbage.pem"),
        "-----BEGIN CERTIFICATE-----\n!!\n",
    )
    .unwrap();
    one_problem(
        p,
        "enabled = true\nca_file = \"cal/garbage.pem\"",
        "reader.tls.ca_file",
        &["garbage.pem", "not valid PEM"],
    );
    std::fs::write(p.join("cal/big.pem"), vec![b'a'; 2 << 20]).unwrap();
    one_problem(
        p,
        "enabled = true\npinned_certificate_file = \"cal/big.pem\"",
        "reader.tls.pinned_certificate_file",
        &["big.pem", "larger than the limit"],
    );
    one_problem(
        p,
        "enabled = true\npinned_certificate_file = \"cal/reader.pem\"\nserver_name = \"not a name\"",
        "reader.tls.server_name",
        &["not a DNS name or IP address"],
    );
    one_problem(
        p,
        "enabled = true\npinned_certificate_file = \"cal/reader.pem\"\nclient_certificate_file = \"cal/client.pem\"",
        "reader.tls.client_key_file",
        &["missing"],
    );
    one_problem(
        p,
        "enabled = true\npinned_certificate_file = \"cal/reader.pem\"\nclient_key_file = \"cal/client.key\"",
        "reader.tls.client_certificate_file",
        &["missing"],
    );
    one_problem(
        p,
        "enabled = true\npinned_certificate_file = \"cal/reader.pem\"\nclient_certificate_file = \"cal/client.pem\"\nclient_key_file = \"cal/other.key\"",
        "reader.tls.client_key_file",
        &["other.key", "client.pem", "not the certificate's"],
    );
    one_problem(
        p,
        "enabled = true\npinned_certificate_file = \"cal/reader.pem\"\nclient_certificate_file = \"cal/client.pem\"\nclient_key_file = \"cal/client.pem\"",
        "reader.tls.client_key_file",
        &["client.pem", "holds no PRIVATE KEY"],
    );
    // An unknown key in the table is a schema error naming it.
    match config(p, "192.0.2.10", "enabled = true\npinned_cert = \"x\"") {
        Err(ConfigError::Invalid { problems, .. }) => {
            assert_eq!(problems[0].key, "reader.tls.pinned_cert", "{problems:?}");
            assert!(problems[0].message.contains("pinned_certificate_file"));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn the_tls_table_round_trips_with_its_paths_resolved() {
    let d = tls_dir();
    let c = config(
        d.path(),
        "x",
        TLS_SECTION.trim_start_matches("[reader.tls]\n"),
    )
    .unwrap();
    let tls = c.reader.tls.as_ref().unwrap();
    assert!(tls.client_fingerprint.is_some());
    let text = c.to_toml().unwrap();
    let again = Config::from_toml_str(&text, Path::new("e.toml"), Path::new("/nonexistent"))
        .unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!(again, c);
    // A CA file instead of a pin.
    let c = config(
        d.path(),
        "x",
        "enabled = true\nca_file = \"cal/ca.pem\"\nserver_name = \"reader.example\"",
    )
    .unwrap();
    let again = Config::from_toml_str(&c.to_toml().unwrap(), Path::new("e.toml"), d.path());
    assert_eq!(again.unwrap(), c);
}
