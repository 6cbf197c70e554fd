//! The daemon's iceoryx2 resources belong to the user it runs as and are closed to everyone
//! else (docs/SECURITY.md, "Shared memory"): `tagsight run` against the emulator, under
//! umask 000 so that nothing here rests on the caller's umask, with a subscriber reading its
//! reads (so that connections exist too). Every file and directory of its node, its services
//! and its ports, in `/dev/shm` and `/tmp/iceoryx2`, is owned by this test's user and grants
//! nothing to others (mode & 0o007 == 0), and iceoryx2's own directories are not
//! world-writable. Of everything that appeared in those places while the daemon ran, the one
//! world-writable file allowed is iceoryx2's machine-wide node counter, as SECURITY.md says.
//!
//! The files are found by the identifiers iceoryx2 names them after (`naming_scheme.rs` of
//! iceoryx2 0.10, as `tests/publish.rs` does): the daemon's node id, its services' hashes and
//! unique ids, its ports' ids (the node directory's `iox2_<port id>.port_tag` files).

// Waits here are bounded by wall time (never asserted on).
#![allow(clippy::disallowed_methods)]

mod common;

use std::collections::{BTreeSet, HashSet};
use std::io::{BufRead, BufReader};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{send_signal, services_named, Emulator, BIN};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use tagsight::publish::payload::PayloadKind;
use tagsight::publish::AnySubscriber;

/// Where iceoryx2 0.10 keeps its resources with its default configuration (docs/IPC.md).
const ICEORYX2_PLACES: [&str; 2] = ["/dev/shm", "/tmp/iceoryx2"];
/// iceoryx2's root directory and the two it creates inside.
const ICEORYX2_DIRS: [&str; 3] = [
    "/tmp/iceoryx2",
    "/tmp/iceoryx2/nodes",
    "/tmp/iceoryx2/services",
];

/// The one world-writable file iceoryx2 0.10 creates: its node counter
/// (`/dev/shm/iox2_<hash>_node.<version>.global_mgmt`, `GlobalManagementSegment`, created
/// with global access so that the nodes of every user on the machine count with it).
fn is_iceoryx2_node_counter(path: &Path) -> bool {
    path.parent() == Some(Path::new("/dev/shm"))
        && path.file_name().is_some_and(|n| {
            let n = n.to_string_lossy();
            n.starts_with("iox2_") && n.contains("_node.") && n.ends_with(".global_mgmt")
        })
}

struct Daemon(Child);

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The effective uid of this process (the owner of `/proc/self`).
fn my_uid() -> u32 {
    std::fs::metadata("/proc/self").expect("/proc/self").uid()
}

/// Every path under `roots` (the roots themselves excluded), recursively, not following
/// symbolic links.
fn everything_under(roots: &[&str]) -> BTreeSet<PathBuf> {
    fn walk(dir: &Path, out: &mut BTreeSet<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let path = e.path();
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                walk(&path, out);
            }
            out.insert(path);
        }
    }
    let mut out = BTreeSet::new();
    for r in roots {
        walk(Path::new(r), &mut out);
    }
    out
}

/// The paths of `all` whose file name contains one of `ids`, and everything below a
/// directory whose name does.
fn naming(all: &BTreeSet<PathBuf>, ids: &HashSet<String>) -> BTreeSet<PathBuf> {
    let names_one = |p: &Path| {
        p.file_name().is_some_and(|n| {
            let n = n.to_string_lossy();
            ids.iter().any(|id| n.contains(id.as_str()))
        })
    };
    all.iter()
        .filter(|p| p.ancestors().any(names_one))
        .cloned()
        .collect()
}

/// The identifiers the daemon's iceoryx2 files are named after: its node's id (found by the
/// node's name, unique to the prefix), each service's hash and unique id, each port's id.
fn daemon_ids(prefix: &str) -> HashSet<String> {
    let node_name = format!("tagsight publisher {prefix}");
    let mut node_ids = Vec::new();
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Alive(view) = state {
            if view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == node_name)
            {
                node_ids.push(view.id().value().to_string());
            }
        }
        CallbackProgression::Continue
    })
    .expect("list nodes");
    assert_eq!(node_ids.len(), 1, "one daemon node named {node_name:?}");
    let node_id = node_ids.remove(0);

    let mut ids = HashSet::from([node_id.clone()]);
    ipc::Service::list(Config::global_config(), |s| {
        if s.static_details.name().as_str().starts_with(prefix) {
            ids.insert(s.static_details.service_hash().as_str().to_owned());
            ids.insert(s.static_details.unique_service_id().value().to_string());
        }
        CallbackProgression::Continue
    })
    .expect("list services");
    assert_eq!(ids.len(), 1 + 2 * PayloadKind::ALL.len(), "{ids:?}");

    let node_dir = Path::new("/tmp/iceoryx2/nodes").join(&node_id);
    let mut ports = 0;
    for e in std::fs::read_dir(&node_dir).expect("the daemon's node directory") {
        let name = e.expect("entry").file_name().to_string_lossy().into_owned();
        if let Some(id) = name
            .strip_prefix("iox2_")
            .and_then(|n| n.strip_suffix(".port_tag"))
        {
            ids.insert(id.to_owned());
            ports += 1;
        }
    }
    assert_eq!(ports, PayloadKind::ALL.len(), "one publisher per service");
    ids
}

fn config(dir: &Path, prefix: &str, addr: &str) -> PathBuf {
    let text = format!(
        r#"
[reader]
address = "{addr}"
antennas = [1, 2]
reader_mode = "autoset-dense"
session = 0
expected_region = "china"

[clock]
max_wait_ms = 100

[publish]
prefix = "{prefix}"

[logging]
level = "info"

[[tasks]]
kind = "reads"
"#
    );
    let path = dir.join("tagsight.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn the_daemons_iceoryx2_files_are_its_own_and_closed_to_others() {
    let tmp = tempfile::tempdir().unwrap();
    let prefix = format!("tagsight-perm-{}/", std::process::id());
    let emu = Emulator::start(&["--tags", "5"]);
    let cfg = config(tmp.path(), &prefix, &emu.addr.to_string());
    let before = everything_under(&ICEORYX2_PLACES);

    // umask 000: whatever modes the files get, iceoryx2 (or the daemon) chose them.
    let mut child = Command::new("sh")
        .args([
            "-c",
            "umask 000 && exec \"$0\" \"$@\"",
            BIN,
            "run",
            "--config",
        ])
        .arg(&cfg)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let log = Arc::new(Mutex::new(String::new()));
    let stderr = child.stderr.take().unwrap();
    let sink = Arc::clone(&log);
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let mut l = sink.lock().unwrap();
            l.push_str(&line);
            l.push('\n');
        }
    });
    let mut daemon = Daemon(child);

    // Its services exist (created by the daemon: nothing here opened them before).
    let start = Instant::now();
    while services_named(&prefix).len() < PayloadKind::ALL.len() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "services never appeared; log:\n{}",
            log.lock().unwrap()
        );
        assert!(
            daemon.0.try_wait().unwrap().is_none(),
            "the daemon exited; log:\n{}",
            log.lock().unwrap()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // A subscriber that has received a read: the publisher's connection to it exists too.
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("test node");
    let sub = AnySubscriber::open(&node, &prefix, PayloadKind::Read).expect("subscribe");
    let start = Instant::now();
    while sub.receive().expect("receive").is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no read reached the subscriber; log:\n{}",
            log.lock().unwrap()
        );
        std::thread::sleep(Duration::from_millis(10));
    }

    let during = everything_under(&ICEORYX2_PLACES);
    let ids = daemon_ids(&prefix);
    let mine = naming(&during, &ids);
    let uid = my_uid();
    let mut bad = Vec::new();
    for p in &mine {
        let Ok(m) = std::fs::symlink_metadata(p) else {
            continue; // gone in between (e.g. a connection being re-established)
        };
        let mode = m.mode() & 0o7777;
        if m.uid() != uid || mode & 0o007 != 0 {
            bad.push(format!("{} uid {} mode {mode:04o}", p.display(), m.uid()));
        }
    }
    assert!(
        bad.is_empty(),
        "not owned by uid {uid}, or open to others:\n{}",
        bad.join("\n")
    );
    // The daemon's files were found where docs/IPC.md says they are: every service's static
    // config, dynamic config and publisher data segment, the node's directory.
    let count = |place: &str, suffix: &str| {
        mine.iter()
            .filter(|p| p.starts_with(place) && p.to_string_lossy().ends_with(suffix))
            .count()
    };
    let n = PayloadKind::ALL.len();
    assert_eq!(count("/tmp/iceoryx2/services", ".service"), n, "{mine:#?}");
    assert_eq!(count("/dev/shm", ".dynamic"), n, "{mine:#?}");
    assert_eq!(count("/dev/shm", ".data"), n, "{mine:#?}");
    assert!(count("/dev/shm", ".connection") >= 1, "{mine:#?}");
    assert!(
        count("/tmp/iceoryx2/nodes", ".node_monitor") >= 1,
        "{mine:#?}"
    );

    for d in ICEORYX2_DIRS {
        let m = std::fs::symlink_metadata(d).unwrap_or_else(|e| panic!("{d}: {e}"));
        let mode = m.mode() & 0o7777;
        // The root may be the tmpfiles.d directory, world-writable and sticky like /tmp.
        let sticky_root = d == "/tmp/iceoryx2" && mode & 0o1000 != 0;
        assert!(
            mode & 0o002 == 0 || sticky_root,
            "{d} is world-writable: {mode:04o}"
        );
    }
    let appeared_open: Vec<String> = during
        .difference(&before)
        .filter_map(|p| {
            let m = std::fs::symlink_metadata(p).ok()?;
            (m.mode() & 0o002 != 0 && !is_iceoryx2_node_counter(p))
                .then(|| format!("{} {:04o}", p.display(), m.mode() & 0o7777))
        })
        .collect();
    assert!(
        appeared_open.is_empty(),
        "world-writable iceoryx2 files appeared while the daemon ran:\n{}",
        appeared_open.join("\n")
    );

    drop(sub);
    drop(node);
    send_signal(daemon.0.id(), "TERM");
    let start = Instant::now();
    let status = loop {
        if let Some(st) = daemon.0.try_wait().unwrap() {
            break st;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(
        status.success(),
        "exit {status:?}; log:\n{}",
        log.lock().unwrap()
    );
    // Nothing of the daemon's is left behind to be taken over.
    let left = naming(&everything_under(&ICEORYX2_PLACES), &ids);
    assert!(left.is_empty(), "left behind: {left:#?}");
}

#[test]
fn the_node_counter_exception_matches_only_iceoryx2s_counter() {
    assert!(is_iceoryx2_node_counter(Path::new(
        "/dev/shm/iox2_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt"
    )));
    for other in [
        "/tmp/iceoryx2/iox2_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt",
        "/dev/shm/iox2_0354a209029e7d094a819e2d4030ea331e6caaf0_1109194597907889370980052632220.data",
        "/dev/shm/iox2_112437a14a36c452eeea7e2aefc2af954fc5a3f2_79228485222154213292215632540.dynamic",
        "/dev/shm/other_node.0_10_0.global_mgmt",
    ] {
        assert!(!is_iceoryx2_node_counter(Path::new(other)), "{other}");
    }
}
