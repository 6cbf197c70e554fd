//! The systemd files: `systemd-analyze verify` passes on the unit (with no warning at all),
//! its hardening keeps the exposure `systemd-analyze security` reports at or below 2.0, and
//! systemd-sysusers / systemd-tmpfiles accept `tagsight.sysusers` / `tagsight.tmpfiles` and
//! create the user (in group video) and iceoryx2's shared directory, in a scratch root. The
//! unit's sandbox at run time: the daemon replays a simulated session (OpenCV decoding its
//! video, iceoryx2 publishing it to a subscriber here) as a transient unit under every
//! hardening property of the unit's `[Service]` section (`systemd-run -p`); the unit file's
//! reading into those properties is a pure function, tested everywhere.
//!
//! Each test is skipped, with the reason printed, only when the systemd tool it runs is not
//! installed (`make deps` installs Debian's `systemd` package), or, for the sandboxed run,
//! when there is no systemd service manager to run it (PID 1 is not systemd, as in a
//! container) or the test is not root.

// Waits here are bounded by wall time (never asserted on): the wall-clock lint guards the
// daemon's determinism, not a test's patience.
#![allow(clippy::disallowed_methods)]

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

// ---------------------------------------------------------------------------------------------
// The unit's sandbox at run time
// ---------------------------------------------------------------------------------------------

/// One `Key=Value` assignment of a unit file, as written (key and value trimmed).
type Assignment = (String, String);

/// The assignments of section `[section]` of a unit file, in file order, read as
/// systemd.syntax(7) says: blank lines and lines starting with `#` or `;` skipped, a line
/// ending in `\` continued on the next (the backslash becoming a space), whitespace around
/// `=` ignored. A key given twice is kept twice: systemd applies the lines in order (a list
/// such as `SystemCallFilter=` grows, an empty value resets it).
///
/// # Errors
/// A line outside any section, a line in a section that is not `Key=Value`, or a file that
/// ends inside a continued line: the message names the line.
fn section_assignments(unit: &str, section: &str) -> Result<Vec<Assignment>, String> {
    let mut out = Vec::new();
    let mut current: Option<String> = None;
    // A continued line: where it started and what it holds so far.
    let mut pending: Option<(usize, String)> = None;
    for (i, raw) in unit.lines().enumerate() {
        let line = raw.trim();
        if line.starts_with('#') || line.starts_with(';') {
            continue;
        }
        let (start, text) = match pending.take() {
            Some((start, mut so_far)) => {
                so_far.push(' ');
                so_far.push_str(line);
                (start, so_far)
            }
            None if line.is_empty() => continue,
            None => (i + 1, line.to_owned()),
        };
        if let Some(head) = text.strip_suffix('\\') {
            pending = Some((start, head.trim_end().to_owned()));
            continue;
        }
        if let Some(name) = text.strip_prefix('[').and_then(|t| t.strip_suffix(']')) {
            current = Some(name.to_owned());
            continue;
        }
        let Some(in_section) = &current else {
            return Err(format!("line {start}: {text:?} is outside any [section]"));
        };
        let Some((key, value)) = text.split_once('=') else {
            return Err(format!("line {start}: {text:?} is not Key=Value"));
        };
        if in_section == section {
            out.push((key.trim().to_owned(), value.trim().to_owned()));
        }
    }
    match pending {
        Some((start, _)) => Err(format!(
            "line {start}: continued with '\\' past the end of the file"
        )),
        None => Ok(out),
    }
}

/// The `[Service]` keys of tagsight.service that are not its sandbox, left out of the
/// sandboxed run, each with the reason. Every other key is passed, so a hardening line added
/// to the unit is tested without touching this list.
const NOT_SANDBOX: &[(&str, &str)] = &[
    (
        "Type",
        "the run is one replay to its end, not the long-running notify service",
    ),
    ("NotifyAccess", "as Type"),
    ("WatchdogSec", "as Type: replay does not pet a watchdog"),
    ("ExecStartPre", "the test gives systemd-run its one command"),
    ("ExecStart", "as ExecStartPre"),
    ("ExecReload", "as ExecStartPre"),
    (
        "Restart",
        "a failed run must fail the test, not be restarted",
    ),
    ("RestartSec", "as Restart"),
    ("RestartPreventExitStatus", "as Restart"),
    ("TimeoutStartSec", "as Restart"),
    ("TimeoutStopSec", "as Restart"),
    (
        "User",
        "user tagsight need not exist here; the run is root with no capabilities at all \
         (CapabilityBoundingSet= is passed), so it reaches only root's own files, as the \
         service reaches only tagsight's",
    ),
    ("Group", "as User"),
    (
        "SupplementaryGroups",
        "as User (video: no camera is opened)",
    ),
    (
        "ConfigurationDirectory",
        "the installed paths; the test's files are its own",
    ),
    ("ConfigurationDirectoryMode", "as ConfigurationDirectory"),
    ("StateDirectory", "as ConfigurationDirectory"),
    ("StateDirectoryMode", "as ConfigurationDirectory"),
    (
        "WorkingDirectory",
        "as ConfigurationDirectory (/var/lib/tagsight)",
    ),
    (
        "StandardOutput",
        "systemd-run --pipe connects the run to the test",
    ),
    ("StandardError", "as StandardOutput"),
    ("SyslogIdentifier", "as StandardOutput"),
];

/// `Key=Value` for each sandbox assignment of `service` (a unit's `[Service]` section): what
/// `systemd-run -p` takes, in the unit's order.
fn sandbox_properties(service: &[Assignment]) -> Vec<String> {
    service
        .iter()
        .filter(|(k, _)| !NOT_SANDBOX.iter().any(|(n, _)| n == k))
        .map(|(k, v)| format!("{k}={v}"))
        .collect()
}

#[test]
fn unit_syntax_sections_comments_continuations_and_repeats() {
    let unit = "\
# a comment
[Unit]
Description=x = y

[Service]
; another comment
Type = notify
SystemCallFilter=@system-service
SystemCallFilter=~@privileged \\
   @resources
CapabilityBoundingSet=
[Install]
WantedBy=multi-user.target
";
    let got = section_assignments(unit, "Service").unwrap();
    let want: Vec<Assignment> = [
        ("Type", "notify"),
        ("SystemCallFilter", "@system-service"),
        ("SystemCallFilter", "~@privileged @resources"),
        ("CapabilityBoundingSet", ""),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v.to_owned()))
    .collect();
    assert_eq!(got, want);
    assert_eq!(
        section_assignments(unit, "Unit").unwrap(),
        vec![("Description".to_owned(), "x = y".to_owned())]
    );
    assert_eq!(section_assignments(unit, "Socket").unwrap(), vec![]);
}

#[test]
fn unit_syntax_errors_name_the_line() {
    let e = section_assignments("[Service]\nType=notify\nProtectProc\n", "Service").unwrap_err();
    assert!(
        e.starts_with("line 3:") && e.contains("not Key=Value"),
        "{e}"
    );
    let e = section_assignments("Type=notify\n[Service]\n", "Service").unwrap_err();
    assert!(e.starts_with("line 1:") && e.contains("outside"), "{e}");
    let e = section_assignments("[Service]\nA=b \\\n", "Service").unwrap_err();
    assert!(
        e.starts_with("line 2:") && e.contains("past the end"),
        "{e}"
    );
}

#[test]
fn the_sandbox_properties_are_the_units_hardening_lines() {
    let unit = std::fs::read_to_string(systemd_file("tagsight.service")).unwrap();
    let service = section_assignments(&unit, "Service").unwrap();
    let props = sandbox_properties(&service);
    // In the unit's order, repeats kept.
    let filters: Vec<&String> = props
        .iter()
        .filter(|p| p.starts_with("SystemCallFilter="))
        .collect();
    assert_eq!(
        filters,
        [
            "SystemCallFilter=@system-service",
            "SystemCallFilter=~@privileged @resources"
        ]
    );
    for want in [
        "NoNewPrivileges=yes",
        "CapabilityBoundingSet=",
        "ProtectSystem=strict",
        "ProtectHome=yes",
        "PrivateTmp=yes",
        "BindPaths=/tmp/iceoryx2",
        "ReadWritePaths=/dev/shm",
        "DevicePolicy=closed",
        "DeviceAllow=char-video4linux rw",
        "RestrictAddressFamilies=AF_INET AF_INET6 AF_UNIX",
        "ProtectProc=invisible",
        "MemoryDenyWriteExecute=yes",
        "SystemCallArchitectures=native",
        "UMask=0027",
    ] {
        assert!(
            props.iter().any(|p| p == want),
            "{want:?} not in {props:#?}"
        );
    }
    for p in &props {
        let key = p.split('=').next().unwrap();
        assert!(
            !key.starts_with("Exec") && key != "User" && key != "Type",
            "{p} is not a sandbox property"
        );
    }
    // Every key left out is in the unit: the list names what the unit has, nothing stale.
    for (key, why) in NOT_SANDBOX {
        assert!(
            service.iter().any(|(k, _)| k == key),
            "NOT_SANDBOX names {key} ({why}), which the unit does not set"
        );
    }
    let left_out = service
        .iter()
        .filter(|(k, _)| NOT_SANDBOX.iter().any(|(n, _)| n == k))
        .count();
    assert_eq!(props.len() + left_out, service.len());
}

/// Why the sandboxed run cannot happen here, or `None` when it can.
fn why_no_sandboxed_run(paths: &[&Path]) -> Option<String> {
    use std::os::unix::fs::MetadataExt;
    match std::fs::read_to_string("/proc/1/comm") {
        Ok(c) if c.trim() == "systemd" => {}
        Ok(c) => {
            return Some(format!(
                "PID 1 is {:?}, not systemd (a container?): no service manager to start the \
                 sandboxed unit",
                c.trim()
            ))
        }
        Err(e) => return Some(format!("/proc/1/comm: {e}")),
    }
    if std::fs::metadata("/proc/self").ok().map(|m| m.uid()) != Some(0) {
        return Some("not root: the system manager starts transient system units for root".into());
    }
    match Command::new("systemd-run").arg("--version").output() {
        Ok(o) if o.status.success() => {}
        _ => return Some("systemd-run is not installed (Debian package `systemd`)".into()),
    }
    // What the sandbox hides: ProtectHome=yes these, PrivateTmp=yes /tmp (but /tmp/iceoryx2).
    for p in paths {
        for hidden in ["/home", "/root", "/run/user", "/tmp"] {
            if p.starts_with(hidden) {
                return Some(format!(
                    "{} is under {hidden}, which the unit's sandbox hides",
                    p.display()
                ));
            }
        }
    }
    None
}

#[test]
fn the_daemon_replays_and_publishes_inside_the_units_sandbox() {
    use std::io::Read;
    use std::process::Stdio;
    use std::time::{Duration, Instant};

    use iceoryx2::prelude::{ipc, NodeBuilder, SignalHandlingMode};
    use tagsight::publish::payload::PayloadKind;
    use tagsight::publish::{AnySubscriber, PublishSettings};
    use tagsight::source::replay::Session;

    let unit = std::fs::read_to_string(systemd_file("tagsight.service")).unwrap();
    let props = sandbox_properties(&section_assignments(&unit, "Service").unwrap());
    // The session and config live beside the binary: /tmp is private in the sandbox.
    let scratch_root = Path::new(env!("CARGO_TARGET_TMPDIR"));
    if let Some(why) = why_no_sandboxed_run(&[Path::new(BIN), scratch_root]) {
        eprintln!("SKIPPED: {why}");
        return;
    }
    std::fs::create_dir_all(scratch_root).unwrap();
    let tmp = tempfile::tempdir_in(scratch_root).unwrap();
    let session_dir = tmp.path().join("session");
    let out = Command::new(BIN)
        .args(["simulate", "conveyor", "--out"])
        .arg(&session_dir)
        .args(["--duration", "2"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let prefix = format!("tagsight-sandbox-{}/", std::process::id());
    let cfg = tmp.path().join("tagsight.toml");
    std::fs::write(
        &cfg,
        format!(
            "[reader]\naddress = \"127.0.0.1\"\nantennas = [1, 2]\n\
             reader_mode = \"autoset-dense\"\nsession = 0\nexpected_region = \"china\"\n\
             [publish]\nprefix = \"{prefix}\"\n[[tasks]]\nkind = \"reads\"\n"
        ),
    )
    .unwrap();

    // The subscriber, outside the sandbox, creates the service first (and /tmp/iceoryx2,
    // which BindPaths= needs), as a subscriber that starts before the daemon does.
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("test node");
    let settings = PublishSettings {
        prefix: prefix.clone(),
        ..PublishSettings::default()
    };
    let sub = AnySubscriber::open_or_create(&node, &settings, PayloadKind::Read).expect("sub");

    let mut run = Command::new("systemd-run");
    run.args(["--wait", "--pipe", "--quiet", "--collect"])
        .arg(format!(
            "--unit=tagsight-sandbox-test-{}",
            std::process::id()
        ));
    for p in &props {
        run.arg("-p").arg(p);
    }
    let mut child = run
        .arg(BIN)
        .arg("replay")
        .arg(&session_dir)
        .arg("--config")
        .arg(&cfg)
        .args(["--speed", "2"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut got = Vec::new();
    let start = Instant::now();
    let status = loop {
        if let Some(r) = sub.receive().expect("receive") {
            got.push(r.json);
            continue;
        }
        if let Some(st) = child.try_wait().unwrap() {
            // Whatever was sent before the exit is already in the subscriber's buffer.
            while let Some(r) = sub.receive().expect("receive") {
                got.push(r.json);
            }
            break st;
        }
        if start.elapsed() > Duration::from_secs(300) {
            let _ = child.kill();
            panic!("the sandboxed replay did not end within 300 s");
        }
        std::thread::sleep(Duration::from_micros(200));
    };
    let (mut stdout, mut stderr) = (String::new(), String::new());
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert!(
        status.success(),
        "the replay failed in the sandbox ({status}); properties {props:?}\n{stderr}"
    );
    let summary: serde_json::Value = serde_json::from_str(&stdout).expect("summary JSON");
    let n = Session::open(&session_dir).unwrap().reads().len() as u64;
    assert!(n > 50, "a 2 s conveyor session has reads: {n}");
    assert_eq!(summary["reads_fed"].as_u64(), Some(n), "{summary}");
    // The video was decoded (OpenCV) inside the sandbox.
    assert!(summary["frames_fed"].as_u64() > Some(0), "{summary}");
    // And every read crossed the sandbox's wall through /tmp/iceoryx2 and /dev/shm.
    assert_eq!(got.len() as u64, n, "every read published and received");
}
