//! The daemon configuration from text, as `tagsight check-config` reads it
//! (`config::Config::from_toml_str`: TOML syntax, the schema, then `ConfigFile::validate`),
//! on arbitrary text: never panics.
//!
//! Validation stats and opens the calibration files a config names (`tasks[].calibration.*`)
//! and stats the directory of a focus task's `params.self_calibration_file`. The fuzzer must
//! not touch files it invents, so a config naming any of them has each such path replaced by
//! one this target made (an empty file in a directory of its own under the temporary
//! directory) and is validated with `ConfigFile::validate`; only a config naming none goes
//! through `from_toml_str` itself, which must then agree with `ConfigFile::validate`.
//! `check-config`'s further step, `daemon::app::check_tasks`, reads the calibration files and
//! builds the tasks: not fuzzed.
//!
//! Property: a configuration that validates is written by `Config::to_toml` (which must not
//! fail) and parses and validates back to the same configuration.
#![no_main]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use tagsight::config::{Config, ConfigFile};

const FILE: &str = "fuzz.toml";
/// Where relative paths would start: does not exist (no relative path reaches validation).
const BASE: &str = "/nonexistent/tagsight-fuzz";

/// The target's own directory and the empty file every calibration path is replaced by.
fn own_file() -> &'static Path {
    static FILE: OnceLock<PathBuf> = OnceLock::new();
    FILE.get_or_init(|| {
        let dir = std::env::temp_dir().join("tagsight-fuzz-config");
        std::fs::create_dir_all(&dir).expect("create the target's directory");
        let f = dir.join("calibration.toml");
        std::fs::write(&f, "").expect("create the target's calibration file");
        f
    })
}

/// Replaces every path a task names by the target's own file; whether there was any.
fn replace_paths(raw: &mut ConfigFile) -> bool {
    let own = own_file();
    let mut any = false;
    for t in &mut raw.tasks {
        let c = &mut t.calibration;
        for p in [
            &mut c.camera,
            &mut c.belt_plane,
            &mut c.antennas,
            &mut c.phase_offsets,
            &mut c.orientation_model,
        ]
        .into_iter()
        .flatten()
        {
            *p = own.to_path_buf();
            any = true;
        }
        if let Some(v) = t.params.get_mut("self_calibration_file") {
            // A string is a path; anything else is a type error validation reports.
            if v.is_str() {
                *v = own.with_file_name("self.toml").display().to_string().into();
            }
            any = true;
        }
    }
    any
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let (file, base) = (Path::new(FILE), Path::new(BASE));
    let Ok(mut raw) = toml::from_str::<ConfigFile>(text) else {
        // Not even the schema: the full path fails before validation, and touches nothing.
        assert!(Config::from_toml_str(text, file, base).is_err());
        return;
    };
    let config = if replace_paths(&mut raw) {
        raw.validate(base).ok()
    } else {
        let full = Config::from_toml_str(text, file, base).ok();
        let direct = raw.validate(base).ok();
        assert_eq!(
            full, direct,
            "from_toml_str and ConfigFile::validate disagree"
        );
        full
    };
    let Some(config) = config else {
        return;
    };
    let written = config
        .to_toml()
        .expect("a valid configuration writes as TOML");
    let mut again: ConfigFile = toml::from_str(&written).expect("to_toml output parses");
    // What was written names only the target's own files (the replacement is then a no-op).
    let before = again.clone();
    replace_paths(&mut again);
    assert_eq!(
        again, before,
        "to_toml wrote a path the config did not have:\n{written}"
    );
    match Config::from_toml_str(&written, file, base) {
        Ok(c) => assert_eq!(
            c, config,
            "round trip changed the configuration:\n{written}"
        ),
        Err(e) => panic!("to_toml wrote a configuration validation refuses: {e}\n{written}"),
    }
});
