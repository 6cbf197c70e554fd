//! The systemd files: `systemd-analyze verify` passes on the unit (with no warning at all),
//! its hardening keeps the exposure `systemd-analyze security` reports at or below 2.0, and
//! systemd-sysusers / systemd-tmpfiles accept `tagsight.sysusers` / `tagsight.tmpfiles` and
//! create the user (in group video) and iceoryx2's shared directory, in a scratch root.
//!
//! Each test is skipped, with the reason printed, only when the systemd tool it runs is not
//! installed (`make deps` installs Debian's `systemd` package).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::BIN;

fn systemd_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("systemd")
        .join(name)
}

/// Whether `tool` runs; prints why the test is skipped when it does not.
fn have(tool: &str) -> bool {
    match Command::new(tool).arg("--version").output() {
        Ok(o) if o.status.success() => true,
        _ => {
            eprintln!("SKIPPED: {tool} is not installed (Debian package `systemd`; `make deps`)");
            false
        }
    }
}

const INSTALLED_BIN: &str = "/usr/local/bin/tagsight";

/// The unit with its binary paths pointed at the binary cargo built (verify checks that each
/// Exec*= program exists and is executable), in a scratch directory.
fn unit_for_verify() -> (tempfile::TempDir, PathBuf) {
    let unit = std::fs::read_to_string(systemd_file("tagsight.service")).unwrap();
    assert!(unit.contains(INSTALLED_BIN));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tagsight.service");
    std::fs::write(&path, unit.replace(INSTALLED_BIN, BIN)).unwrap();
    (dir, path)
}

#[test]
fn systemd_analyze_verify_passes_without_warnings() {
    if !have("systemd-analyze") {
        return;
    }
    let (_dir, unit) = unit_for_verify();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&unit)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "verify failed: {stderr}");
    // An unknown or misspelt key is only a warning to verify: treat every warning as a failure.
    assert!(stderr.trim().is_empty(), "verify warned: {stderr}");
}

#[test]
fn verify_catches_a_missing_binary() {
    // The test above can fail: the same check on a unit whose binary does not exist.
    if !have("systemd-analyze") {
        return;
    }
    let unit = std::fs::read_to_string(systemd_file("tagsight.service")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tagsight.service");
    std::fs::write(&path, unit.replace(INSTALLED_BIN, "/nonexistent/tagsight")).unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .output()
        .unwrap();
    assert!(!out.status.success());
}

#[test]
fn the_unit_runs_the_installed_daemon_on_the_installed_config() {
    let unit = std::fs::read_to_string(systemd_file("tagsight.service")).unwrap();
    let lines: Vec<&str> = unit.lines().map(str::trim).collect();
    for want in [
        "Type=notify",
        "NotifyAccess=main",
        "ExecStartPre=/usr/local/bin/tagsight check-config /etc/tagsight/tagsight.toml",
        "ExecStart=/usr/local/bin/tagsight run --config /etc/tagsight/tagsight.toml",
        "ExecReload=/bin/kill -HUP $MAINPID",
        "Restart=on-failure",
        "RestartPreventExitStatus=78",
        "User=tagsight",
        "SupplementaryGroups=video",
        "PrivateTmp=yes",
        "BindPaths=/tmp/iceoryx2",
        "ReadWritePaths=/dev/shm",
        "DeviceAllow=char-video4linux rw",
        "CapabilityBoundingSet=",
    ] {
        assert!(lines.contains(&want), "the unit lacks {want:?}");
    }
    // The directory the unit binds is the one tmpfiles creates, and it is (re)created before
    // the first sandboxed command, which needs it to exist.
    let pre: Vec<&&str> = lines
        .iter()
        .filter(|l| l.starts_with("ExecStartPre="))
        .collect();
    assert_eq!(
        pre.first().map(|l| **l),
        Some("ExecStartPre=+/usr/bin/systemd-tmpfiles --create tagsight.conf")
    );
    let tmpfiles = std::fs::read_to_string(systemd_file("tagsight.tmpfiles")).unwrap();
    assert!(tmpfiles
        .lines()
        .any(|l| l.starts_with("d /tmp/iceoryx2 1777 ")));
    // ExecStartPre's command exists in this binary and passes on the shipped config.
    let out = Command::new(BIN)
        .args(["check-config"])
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/tagsight.toml"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_hardening_keeps_the_exposure_at_or_below_2() {
    if !have("systemd-analyze") {
        return;
    }
    let (_dir, unit) = unit_for_verify();
    // --threshold is the exposure times ten; above it, the command fails.
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=yes", "--threshold=20"])
        .arg(&unit)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let summary = stdout.lines().last().unwrap_or("");
    assert!(out.status.success(), "exposure above 2.0: {summary}");
    assert!(summary.contains("Overall exposure level"), "{stdout}");
}

#[test]
fn sysusers_and_tmpfiles_create_the_user_and_the_iceoryx2_directory() {
    if !have("systemd-sysusers") || !have("systemd-tmpfiles") {
        return;
    }
    let root = tempfile::tempdir().unwrap();
    let etc = root.path().join("etc");
    std::fs::create_dir(&etc).unwrap();
    std::fs::write(etc.join("passwd"), "root:x:0:0:root:/root:/bin/sh\n").unwrap();
    std::fs::write(etc.join("group"), "root:x:0:\nvideo:x:44:\n").unwrap();
    let out = Command::new("systemd-sysusers")
        .arg(format!("--root={}", root.path().display()))
        .arg(systemd_file("tagsight.sysusers"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let passwd = std::fs::read_to_string(etc.join("passwd")).unwrap();
    let user: Vec<&str> = passwd
        .lines()
        .find(|l| l.starts_with("tagsight:"))
        .expect("no tagsight user")
        .split(':')
        .collect();
    assert_eq!(user[5], "/var/lib/tagsight");
    assert_eq!(user[6], "/usr/sbin/nologin");
    let uid: u32 = user[2].parse().unwrap();
    assert!(uid > 0 && uid < 1000, "not a system user: uid {uid}");
    let group = std::fs::read_to_string(etc.join("group")).unwrap();
    let video = group.lines().find(|l| l.starts_with("video:")).unwrap();
    assert!(
        video.ends_with(":tagsight"),
        "tagsight is not in video: {video}"
    );

    let out = Command::new("systemd-tmpfiles")
        .arg(format!("--root={}", root.path().display()))
        .arg("--create")
        .arg(systemd_file("tagsight.tmpfiles"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    use std::os::unix::fs::PermissionsExt;
    let meta = std::fs::metadata(root.path().join("tmp/iceoryx2")).unwrap();
    assert!(meta.is_dir());
    assert_eq!(meta.permissions().mode() & 0o7777, 0o1777);
}

#[test]
fn make_install_stages_every_file_and_keeps_an_existing_config() {
    if Command::new("make").arg("--version").output().is_err() {
        eprintln!("SKIPPED: make is not installed");
        return;
    }
    let stage = tempfile::tempdir().unwrap();
    let install = || {
        let out = Command::new("make")
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .arg("--no-print-directory")
            .arg("install-files")
            .arg(format!("DESTDIR={}", stage.path().display()))
            .arg(format!("INSTALL_BIN={BIN}"))
            .env_remove("MAKEFLAGS")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    install();
    let at = |p: &str| stage.path().join(p.trim_start_matches('/'));
    for f in [
        "/usr/local/bin/tagsight",
        "/usr/local/lib/systemd/system/tagsight.service",
        "/usr/local/lib/sysusers.d/tagsight.conf",
        "/usr/local/lib/tmpfiles.d/tagsight.conf",
        "/etc/tagsight/tagsight.toml",
        "/etc/tagsight/tagsight.toml.example",
        "/etc/tagsight/calibration/camera.toml",
        "/etc/tagsight/calibration/belt_plane.toml",
        "/etc/tagsight/calibration/antennas.toml",
        "/etc/tagsight/calibration/phase_offsets.toml",
    ] {
        assert!(at(f).is_file(), "make install did not stage {f}");
    }
    // The installed configuration is valid where it lies (its calibration files beside it).
    let out = Command::new(BIN)
        .arg("check-config")
        .arg(at("/etc/tagsight/tagsight.toml"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The staged unit verifies, pointed at the staged binary.
    if have("systemd-analyze") {
        let unit = std::fs::read_to_string(at("/usr/local/lib/systemd/system/tagsight.service"))
            .unwrap()
            .replace(INSTALLED_BIN, at(INSTALLED_BIN).to_str().unwrap());
        let path = stage.path().join("tagsight.service");
        std::fs::write(&path, unit).unwrap();
        let out = Command::new("systemd-analyze")
            .arg("verify")
            .arg(&path)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success() && stderr.trim().is_empty(), "{stderr}");
    }
    // Installing again keeps an edited configuration.
    std::fs::write(at("/etc/tagsight/tagsight.toml"), "# edited\n").unwrap();
    let said = install();
    assert!(said.contains("keeping the existing"), "{said}");
    assert_eq!(
        std::fs::read_to_string(at("/etc/tagsight/tagsight.toml")).unwrap(),
        "# edited\n"
    );
}
