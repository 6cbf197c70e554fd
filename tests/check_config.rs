//! `tagsight check-config` through the built binary: the shipped files pass with a summary; a
//! bad file exits 78 (EX_CONFIG) with the key, line and column on stderr; other failures keep
//! exit status 1.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::BIN;

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config")
        .join(name)
}

fn check(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(BIN)
        .arg("check-config")
        .args(args)
        .output()
        .expect("run tagsight")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn the_shipped_files_pass_with_a_summary() {
    for (name, task) in [
        ("tagsight.toml", "gantry-focus (focus)"),
        ("demo.toml", "conveyor-focus (focus)"),
    ] {
        let out = check(&[shipped(name).as_os_str()]);
        let stdout = text(&out.stdout);
        assert_eq!(out.status.code(), Some(0), "{name}: {}", text(&out.stderr));
        assert!(stdout.contains(": ok\n"), "{stdout}");
        assert!(
            stdout.contains(&format!("{task}: antennas 1,2")),
            "{stdout}"
        );
        assert!(stdout.contains("mode autoset-dense (1000)"), "{stdout}");
        // The shipped calibration is an example, made from simulated sessions: said once.
        let stderr = text(&out.stderr);
        assert!(
            stderr.contains("warning: example calibration") && stderr.contains("antennas.toml"),
            "{stderr}"
        );
        assert_eq!(stderr.matches("warning").count(), 1, "{stderr}");
    }
}

/// The gantry file with one line replaced, in a directory that has its calibration files.
fn broken(from: &str, to: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let cal = dir.path().join("calibration");
    std::fs::create_dir(&cal).unwrap();
    for e in std::fs::read_dir(shipped("calibration")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), cal.join(e.file_name())).unwrap();
    }
    let good = std::fs::read_to_string(shipped("tagsight.toml")).unwrap();
    assert!(good.contains(from), "the shipped file has no {from:?}");
    let path = dir.path().join("tagsight.toml");
    std::fs::write(&path, good.replacen(from, to, 1)).unwrap();
    (dir, path)
}

fn line_of(path: &Path, needle: &str) -> usize {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .position(|l| l.starts_with(needle))
        .unwrap()
        + 1
}

#[test]
fn a_value_out_of_range_exits_78_naming_the_key() {
    let (_dir, path) = broken("delta_roi = 0.95", "delta_roi = 1.5");
    let out = check(&[path.as_os_str()]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{stderr}");
    let line = line_of(&path, "delta_roi");
    let want = format!(
        "{}:{line}:13: tasks[1].params.delta_roi: must be in 0..=1, got 1.5",
        path.display()
    );
    assert!(stderr.contains(&want), "stderr lacks {want:?}:\n{stderr}");
    assert!(
        out.stdout.is_empty(),
        "nothing on stdout: {}",
        text(&out.stdout)
    );
}

#[test]
fn an_unknown_key_exits_78_naming_it() {
    let (_dir, path) = broken("fps = 30", "frames_per_second = 30");
    let out = check(&[path.as_os_str()]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{stderr}");
    let line = line_of(&path, "frames_per_second");
    assert!(
        stderr.contains(&format!(
            ":{line}:1: camera.frames_per_second: unknown field"
        )),
        "{stderr}"
    );
}

#[test]
fn a_missing_calibration_file_exits_78_naming_the_key() {
    let (dir, path) = broken("x", "x");
    std::fs::remove_file(dir.path().join("calibration/belt_plane.toml")).unwrap();
    let out = check(&[path.as_os_str()]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{stderr}");
    assert!(
        stderr.contains("tasks[1].calibration.belt_plane: "),
        "{stderr}"
    );
    assert!(stderr.contains("belt_plane.toml"), "{stderr}");
}

#[test]
fn an_unreadable_or_malformed_file_exits_78() {
    let dir = tempfile::tempdir().unwrap();
    let out = check(&[dir.path().join("none.toml").as_os_str()]);
    assert_eq!(out.status.code(), Some(78), "{}", text(&out.stderr));
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[reader\n").unwrap();
    let out = check(&[bad.as_os_str()]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{stderr}");
    assert!(stderr.contains("bad.toml:1:"), "{stderr}");
}

#[test]
fn the_effective_configuration_checks_again() {
    let out = check(&["--effective".as_ref(), shipped("tagsight.toml").as_os_str()]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let effective = text(&out.stdout);
    // Defaults the shipped file leaves out are written.
    assert!(
        effective.contains("keepalive_interval_ms = 2000"),
        "{effective}"
    );
    assert!(effective.contains("samples_n = 30"), "{effective}");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("effective.toml");
    std::fs::write(&path, &effective).unwrap();
    let again = check(&[path.as_os_str()]);
    assert_eq!(again.status.code(), Some(0), "{}", text(&again.stderr));
}

#[test]
fn other_failures_keep_exit_status_1() {
    let out = Command::new(BIN)
        .args(["decode", "/nonexistent/session.pcap"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
}

/// The gantry file with a task appended, in a directory that has its calibration files.
fn with_task(task: &str) -> (tempfile::TempDir, PathBuf) {
    let (dir, path) = broken("x", "x");
    let mut text = std::fs::read_to_string(&path).unwrap();
    text.push_str(task);
    std::fs::write(&path, text).unwrap();
    (dir, path)
}

/// A task `run` would refuse: `check-config` refuses it as `run` does, both exit 78 (a unit's
/// `ExecStartPre` must not pass what `Restart=on-failure` would then loop on). An `mvo` task
/// live runs visual odometry, which needs the antennas' offsets from the camera: given the
/// conveyor's antenna file (belt frame), it is refused; an `orien3d` task without its pattern
/// file is too.
#[test]
fn a_task_kind_run_refuses_fails_check_config_and_run_with_78() {
    for kind in ["mvo", "orien3d"] {
        let task = match kind {
            "mvo" => "\n[[tasks]]\nkind = \"mvo\"\n[tasks.calibration]\ncamera = \"calibration/camera.toml\"\nantennas = \"calibration/antennas.toml\"\n",
            _ => "\n[[tasks]]\nkind = \"orien3d\"\nparams = { arrays = [[\"E2801170000000000000000C\", \"E2801170000000000000000D\"]] }\n",
        };
        let expected = match kind {
            "mvo" => "visual odometry needs the antennas' offsets from the camera".to_owned(),
            _ => "calibration.patterns".to_owned(),
        };
        let (_dir, path) = with_task(task);
        let out = check(&[path.as_os_str()]);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(78), "{kind}: {stderr}");
        assert!(stderr.contains(&expected), "{stderr}");
        assert!(stderr.contains("tagsight.toml"), "{stderr}");
        let run = Command::new(BIN)
            .args(["run", "--config"])
            .arg(&path)
            .output()
            .unwrap();
        let stderr = text(&run.stderr);
        assert_eq!(run.status.code(), Some(78), "{kind}: {stderr}");
        assert!(stderr.contains(&expected), "{stderr}");
    }
}

/// A calibration file that exists but holds garbage, or a file of another kind: `check-config`
/// names it and exits 78, as `run` would.
#[test]
fn a_garbage_or_wrong_kind_calibration_file_exits_78_naming_it() {
    for (file, content) in [
        ("camera.toml", "garbage ]]] not toml".to_owned()),
        (
            "belt_plane.toml",
            std::fs::read_to_string(shipped("calibration/antennas.toml")).unwrap(),
        ),
    ] {
        let (dir, path) = broken("x", "x");
        std::fs::write(dir.path().join("calibration").join(file), content).unwrap();
        let out = check(&[path.as_os_str()]);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(78), "{file}: {stderr}");
        assert!(stderr.contains(file), "{file}: {stderr}");
    }
}

/// An integer too large for TOML names its key as well as its line (exit 78).
#[test]
fn an_integer_too_large_names_its_key() {
    let (_dir, path) = broken("session = ", "session = 99999999999999999999999 #");
    let out = check(&[path.as_os_str()]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{stderr}");
    assert!(stderr.contains("reader.session: "), "{stderr}");
}
