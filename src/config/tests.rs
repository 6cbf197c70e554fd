//! Tests of the configuration: each kind of error names the right key (and its line and
//! column), the defaults are the documented ones, the mapping onto the LLRP client yields a
//! ROSpec an R420 accepts, the region check agrees with a real R420's capabilities, and the
//! shipped files load, round-trip, document every key and hold the conveyor scene's calibration.

use std::path::{Path, PathBuf};
use std::time::Duration;

use super::*;

/// A directory holding the four calibration files a focus task needs.
fn calibrated_dir() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    std::fs::create_dir(d.path().join("cal")).unwrap();
    for f in [
        "camera.yaml",
        "belt.yaml",
        "antennas.toml",
        "phase.toml",
        "pair.patterns.json",
        "pair.coupling.toml",
    ] {
        std::fs::write(d.path().join("cal").join(f), "# test\n").unwrap();
    }
    d
}

const READER: &str = "[reader]\naddress = \"192.0.2.10\"\nantennas = [1, 2]\n";

const FOCUS_CAL: &str = "[tasks.calibration]\ncamera = \"cal/camera.yaml\"\nbelt_plane = \"cal/belt.yaml\"\nantennas = \"cal/antennas.toml\"\nphase_offsets = \"cal/phase.toml\"\n";

fn parse_in(dir: &Path, text: &str) -> Result<Config, ConfigError> {
    Config::from_toml_str(text, Path::new("test.toml"), dir)
}

fn parse(text: &str) -> Result<Config, ConfigError> {
    let d = calibrated_dir();
    parse_in(d.path(), text)
}

fn problems(text: &str) -> Vec<Problem> {
    match parse(text) {
        Ok(_) => panic!("expected an invalid configuration:\n{text}"),
        Err(ConfigError::Invalid { problems, .. }) => problems,
        Err(e) => panic!("expected Invalid, got {e}"),
    }
}

/// The one problem with `key`; its message contains `needle`.
#[track_caller]
fn problem_at(text: &str, key: &str, needle: &str) -> Problem {
    let ps = problems(text);
    let p = ps
        .iter()
        .find(|p| p.key == key)
        .unwrap_or_else(|| panic!("no problem with key {key}; got {ps:#?}"))
        .clone();
    assert!(
        p.message.contains(needle),
        "{key}: message {:?} lacks {needle:?}",
        p.message
    );
    p
}

fn with_reads(extra: &str) -> String {
    format!("{READER}{extra}\n[[tasks]]\nkind = \"reads\"\n")
}

fn with_focus(params: &str) -> String {
    format!(
        "{READER}[camera]\n[[tasks]]\nkind = \"reads\"\n\n[[tasks]]\nkind = \"focus\"\n{FOCUS_CAL}[tasks.params]\n{params}"
    )
}

// ---------------------------------------------------------------------------------------------
// Defaults and mapping
// ---------------------------------------------------------------------------------------------

#[test]
fn a_minimal_file_takes_the_documented_defaults() {
    let c = parse(&with_reads("")).unwrap();
    let r = &c.reader;
    assert_eq!((r.host.as_str(), r.port), ("192.0.2.10", 5084));
    assert_eq!(r.mode, ReaderMode(1000));
    assert_eq!(r.search_mode, SearchMode::DualTarget);
    assert_eq!(r.session, 2);
    assert_eq!(r.tag_population, 32);
    assert_eq!(r.report_every_n_tags, 1);
    assert_eq!(r.power_dbm, None);
    assert_eq!(r.expected_region, None);
    assert_eq!(r.connect_timeout, Duration::from_secs(5));
    assert_eq!(r.response_timeout, Duration::from_secs(5));
    assert_eq!(r.keepalive_interval, Duration::from_secs(2));
    assert_eq!(r.keepalive_misses, 3);
    assert_eq!(r.backoff_initial, Duration::from_millis(500));
    assert_eq!(r.backoff_max, Duration::from_secs(30));
    assert_eq!(c.camera, None);
    assert_eq!(c.clock.max_wait, Duration::from_millis(500));
    assert_eq!(c.clock.offset_alarm, Duration::from_millis(50));
    assert_eq!(c.publish.prefix, "tagsight/");
    assert_eq!((c.publish.history, c.publish.max_subscribers), (1, 8));
    assert_eq!(c.logging.level, "info");
    assert_eq!(c.logging.format, LogFormat::Text);
    assert_eq!(c.tasks.len(), 1);
    assert_eq!(c.tasks[0].name, "reads");
    assert_eq!(c.tasks[0].antennas, vec![1, 2]);
    assert!(c.tasks[0].epcs.is_empty());
}

#[test]
fn integers_are_taken_where_floats_are_expected() {
    let c = parse(
        &with_focus("object_height_m = 0\nreach_bound_m = 1\n")
            .replace("antennas = [1, 2]\n", "antennas = [1, 2]\npower_dbm = 30\n"),
    )
    .unwrap();
    assert_eq!(c.reader.power_dbm, Some(30.0));
    let TaskSpec::Focus { params, .. } = &c.tasks[1].spec else {
        panic!("not focus");
    };
    assert_eq!((params.object_height_m, params.reach_bound_m), (0.0, 1.0));
}

#[test]
fn an_empty_camera_section_is_the_default_camera() {
    let c = parse(&with_reads("[camera]\n")).unwrap();
    let cam = c.camera.unwrap();
    assert_eq!(cam.device, PathBuf::from("/dev/video0"));
    assert_eq!(cam.pixel_format, PixelFormat::Mjpg);
    assert_eq!((cam.width, cam.height, cam.fps), (640, 480, 30));
}

#[test]
fn focus_params_default_to_the_thesis_values() {
    let c = parse(&with_focus("")).unwrap();
    let TaskSpec::Focus {
        params,
        calibration,
    } = &c.tasks[1].spec
    else {
        panic!("not focus");
    };
    assert_eq!(params.samples_n, 30); // Sec. 3.5.4
    assert_eq!(params.reach_bound_m, 0.08); // δ_P = λ/4, Eq. 3.39
    assert!(params.same_channel); // Eq. 3.37
    assert_eq!(params.delta_roi, 0.95);
    assert_eq!(params.top_k, 10);
    assert_eq!(params.method, crate::fusion::focus::Method::RfFocus);
    assert_eq!(params.roi_rule, None); // the method's own
    assert!(calibration.camera.ends_with("cal/camera.yaml"));
    assert!(calibration.camera.is_absolute() || calibration.camera.starts_with("/"));
}

#[test]
fn mvo_and_orien3d_params_default_to_the_thesis_values() {
    let text = format!(
        "{READER}[camera]\n[[tasks]]\nkind = \"mvo\"\n[tasks.calibration]\ncamera = \"cal/camera.yaml\"\nantennas = \"cal/antennas.toml\"\n\n[[tasks]]\nkind = \"orien3d\"\ncalibration = {{ patterns = \"cal/pair.patterns.json\" }}\nparams = {{ arrays = [[\"E2801170000000000000000C\", \"E2801170000000000000000D\"]] }}\n"
    );
    let c = parse(&text).unwrap();
    let TaskSpec::Mvo { params: m, .. } = &c.tasks[0].spec else {
        panic!("not mvo");
    };
    // Sec. 4.7.1 and Algorithm 1.
    assert_eq!(m.array_len, 60);
    assert_eq!((m.doa_step_deg, m.scale_step), (5.0, 0.1));
    assert_eq!((m.refine_step_deg, m.refine_window_deg), (1.0, 20.0));
    assert_eq!(m.max_iterations, 30);
    assert_eq!((m.stop_threshold_m, m.initial_damping), (1e-6, 0.01));
    let TaskSpec::Orien3d {
        params: o,
        calibration,
    } = &c.tasks[1].spec
    else {
        panic!("not orien3d");
    };
    // Sec. 5.7: 4 cm spacing, ε²ρ = 1.027, φ_T = π; Sec. 5.3.2: 4° grid.
    assert_eq!((o.tag_spacing_m, o.modulation_factor), (0.04, 1.027));
    assert_eq!(o.tag_phase_shift_rad, std::f64::consts::PI);
    assert_eq!(o.angle_step_deg, 4.0);
    assert_eq!(o.arrays.len(), 1);
    assert_eq!(o.arrays[0][0].to_hex(), "e2801170000000000000000c");
    assert_eq!(calibration.orientation_model, None);
    assert!(calibration
        .patterns
        .as_ref()
        .is_some_and(|p| p.ends_with("cal/pair.patterns.json")));
}

#[test]
fn reader_settings_map_onto_the_client_config() {
    let text = "[reader]\naddress = \"reader.local:5085\"\nantennas = [2, 4]\npower_dbm = 30.0\nantenna_power_dbm = { 4 = 25.0 }\nreader_mode = \"max-throughput\"\nsearch_mode = \"single-target\"\nsession = 1\ntag_population = 7\nreport_every_n_tags = 3\nhop_table_id = 1\nreset_to_factory_defaults = true\nconnect_timeout_ms = 1500\nresponse_timeout_ms = 2500\nkeepalive_interval_ms = 0\nkeepalive_misses = 5\nbackoff_initial_ms = 100\nbackoff_max_ms = 9000\n[[tasks]]\nkind = \"reads\"\n";
    let c = parse(text).unwrap().reader.client_config();
    assert_eq!(c.addr, "reader.local:5085");
    assert_eq!(c.connect_timeout, Duration::from_millis(1500));
    assert_eq!(c.response_timeout, Duration::from_millis(2500));
    assert_eq!(c.keepalive_interval, Duration::ZERO);
    assert_eq!(c.keepalive_misses, 5);
    assert!(c.reset_to_factory_defaults);
    assert_eq!(c.backoff_initial, Duration::from_millis(100));
    assert_eq!(c.backoff_max, Duration::from_millis(9000));
    let i = &c.inventory;
    assert_eq!(i.antennas, vec![2, 4]);
    assert_eq!(i.power_dbm, Some(30.0));
    assert_eq!(i.antenna_power_dbm.get(&4), Some(&25.0));
    assert_eq!(i.mode_identifier, 0);
    assert_eq!(i.search_mode, Some(1));
    assert_eq!(i.session, 1);
    assert_eq!(i.tag_population, 7);
    assert_eq!(i.report_every_n_tags, 3);
    assert_eq!(i.hop_table_id, Some(1));
    // What the config does not set keeps the client's defaults.
    let d = llrp::client::InventorySettings::default();
    assert_eq!((i.rospec_id, i.fields), (d.rospec_id, d.fields));
}

#[test]
fn the_mapped_settings_build_a_rospec_the_emulated_r420_accepts() {
    use llrp::emulator::{r420_capabilities, Region as EmuRegion};
    use llrp::params::rospec::SpecParameter;
    let text = "[reader]\naddress = \"192.0.2.10\"\nantennas = [1, 3]\npower_dbm = 30.0\nantenna_power_dbm = { 3 = 20.0 }\nreader_mode = \"dense-reader-m4\"\nsession = 1\n[[tasks]]\nkind = \"reads\"\n";
    let cfg = parse(text).unwrap().reader.client_config();
    let caps = r420_capabilities(EmuRegion::China, 4);
    let rospec = llrp::client::build_rospec(&cfg.inventory, &caps).unwrap();
    let SpecParameter::AiSpec(ai) = &rospec.spec[0] else {
        panic!("no AISpec");
    };
    assert_eq!(ai.antenna_ids, vec![1, 3]);
    let band = caps
        .regulatory
        .as_ref()
        .unwrap()
        .uhf_band_capabilities
        .as_ref()
        .unwrap();
    let confs = &ai.inventory_parameter_specs[0].antenna_configurations;
    for (conf, want_dbm) in confs.iter().zip([30.0, 20.0]) {
        let tx = conf.rf_transmitter.as_ref().unwrap();
        assert_eq!(band.power_dbm(tx.transmit_power), Some(want_dbm));
        let cmd = &conf.c1g2_inventory_commands[0];
        assert_eq!(cmd.rf_control.as_ref().unwrap().mode_index, 2);
        assert_eq!(cmd.singulation_control.as_ref().unwrap().session, 1);
    }
}

#[test]
fn the_expected_region_is_checked_against_a_real_r420() {
    // GET_READER_CAPABILITIES_RESPONSE of a real R420 (FCC, llrp/tests/data).
    let bytes = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/llrp/tests/data/r420-edgex/GetReaderCapabilitiesResponse-000.bytes"
    ))
    .unwrap();
    // The file is the message body: LLRPStatus, then the capabilities.
    let mut r = llrp::wire::Reader::new(&bytes, 0);
    let _status: llrp::params::status::LlrpStatus = r.param().unwrap();
    let capabilities =
        llrp::params::capabilities::ReaderCapabilities::decode_params(&mut r).unwrap();
    r.finish().unwrap();
    let cfg = |region: &str| {
        let text = format!("{READER}expected_region = \"{region}\"\n[[tasks]]\nkind = \"reads\"\n");
        parse(&text).unwrap().reader
    };
    assert_eq!(cfg("fcc").check_capabilities(&capabilities), Ok(()));
    let e = cfg("china").check_capabilities(&capabilities).unwrap_err();
    assert!(
        e.contains("reader.expected_region") && e.contains("840"),
        "{e}"
    );
    assert!(cfg("etsi").check_capabilities(&capabilities).is_err());
    // And the emulator's China R420.
    let china = llrp::emulator::r420_capabilities(llrp::emulator::Region::China, 4);
    assert_eq!(cfg("china").check_capabilities(&china), Ok(()));
    assert!(cfg("fcc").check_capabilities(&china).is_err());
}

#[test]
fn addresses_take_the_llrp_port_by_default() {
    use reader::parse_address;
    assert_eq!(parse_address("192.0.2.10"), Ok(("192.0.2.10".into(), 5084)));
    assert_eq!(
        parse_address(" reader-1.lab:15084 "),
        Ok(("reader-1.lab".into(), 15084))
    );
    assert_eq!(
        parse_address("[2001:db8::1]:99"),
        Ok(("2001:db8::1".into(), 99))
    );
    assert_eq!(
        parse_address("2001:db8::1"),
        Ok(("2001:db8::1".into(), 5084))
    );
    for bad in [
        "",
        "a b",
        "host:0",
        "host:x",
        "host:70000",
        "[::1",
        "[nope]:1",
        ":5084",
        "h:1:2:z",
    ] {
        assert!(parse_address(bad).is_err(), "{bad:?} accepted");
    }
    let c = parse(&with_reads("").replace("192.0.2.10", "[::1]:7")).unwrap();
    assert_eq!(c.reader.addr(), "[::1]:7");
}

#[test]
fn reader_modes_go_by_name_or_number() {
    let mode = |v: &str| {
        parse(&with_reads("").replace(
            "antennas = [1, 2]\n",
            &format!("antennas = [1, 2]\nreader_mode = {v}\n"),
        ))
        .map(|c| c.reader.mode)
    };
    assert_eq!(mode("\"autoset-static-fast\"").unwrap(), ReaderMode(1003));
    assert_eq!(mode("\"hybrid\"").unwrap(), ReaderMode(1));
    assert_eq!(mode("1005").unwrap(), ReaderMode(1005));
    let e = mode("\"autoset-dence\"").unwrap_err();
    let p = &e.problems()[0];
    assert_eq!(p.key, "reader.reader_mode");
    assert!(p.message.contains("autoset-dense (1000)"), "{}", p.message);
    assert_eq!(
        mode("-1").unwrap_err().problems()[0].key,
        "reader.reader_mode"
    );
    assert_eq!(ReaderMode(1000).to_string(), "autoset-dense (1000)");
}

// ---------------------------------------------------------------------------------------------
// Each kind of error names its key
// ---------------------------------------------------------------------------------------------

#[test]
fn an_unknown_key_is_named_with_line_and_column() {
    let p = problem_at(
        &with_reads("sesion = 1\n"),
        "reader.sesion",
        "unknown field `sesion`",
    );
    assert_eq!(p.line_col, Some((4, 1)));
    assert!(
        p.message.contains("session"),
        "lists the allowed keys: {}",
        p.message
    );
    problem_at(
        &with_reads("[clock]\nmax_wait = 5\n"),
        "clock.max_wait",
        "unknown field",
    );
    problem_at("[readr]\naddress = \"x\"\n", "readr", "unknown field");
}

#[test]
fn the_roi_rule_is_one_of_two_names() {
    let c = parse(&with_focus("roi_rule = \"majority\"\n")).unwrap();
    let TaskSpec::Focus { params, .. } = &c.tasks[1].spec else {
        panic!("not focus");
    };
    assert_eq!(
        params.roi_rule,
        Some(crate::fusion::focus::RoiRule::Majority)
    );
    problem_at(
        &with_focus("roi_rule = \"most\"\n"),
        "tasks[1].params.roi_rule",
        "unknown variant `most`",
    );
}

#[test]
fn an_unknown_params_key_names_the_task() {
    let text = with_focus("delta_roi = 0.5\ndelta_roii = 0.5\n");
    let p = problem_at(
        &text,
        "tasks[1].params.delta_roii",
        "unknown field `delta_roii`",
    );
    let line = text
        .lines()
        .position(|l| l.starts_with("delta_roii"))
        .unwrap()
        + 1;
    assert_eq!(p.line_col, Some((line, 14)));
    assert!(
        p.message.contains("samples_n"),
        "lists the allowed keys: {}",
        p.message
    );
    // reads takes none.
    let text = format!("{READER}[[tasks]]\nkind = \"reads\"\nparams = {{ x = 1 }}\n");
    problem_at(&text, "tasks[0].params.x", "unknown field `x`");
}

#[test]
fn a_value_of_the_wrong_type_is_named() {
    let p = problem_at(
        &with_reads("session = \"two\"\n"),
        "reader.session",
        "invalid type",
    );
    assert!(p.message.contains("0..=3"), "{}", p.message);
    problem_at(
        &with_focus("samples_n = 2.5\n"),
        "tasks[1].params.samples_n",
        "invalid type",
    );
    problem_at(
        &with_reads("antennas = [1, \"2\"]\n").replace("antennas = [1, 2]\n", ""),
        "reader.antennas[1]",
        "invalid type",
    );
    problem_at(
        &with_reads("[camera]\npixel_format = \"h264\"\n"),
        "camera.pixel_format",
        "mjpg",
    );
    problem_at(
        &format!("{READER}[[tasks]]\nkind = \"fcus\"\n"),
        "tasks[0].kind",
        "unknown variant `fcus`",
    );
}

#[test]
fn a_missing_key_is_named() {
    let p = problem_at(
        "[reader]\nantennas = [1]\n[[tasks]]\nkind = \"reads\"\n",
        "reader.address",
        "missing",
    );
    assert_eq!(p.line_col, Some((1, 1)));
    problem_at("[[tasks]]\nkind = \"reads\"\n", "reader", "missing");
    problem_at(
        &format!("{READER}[[tasks]]\nname = \"x\"\n"),
        "tasks[0].kind",
        "missing",
    );
}

#[test]
fn out_of_range_values_are_named_with_what_is_allowed() {
    let text = with_focus("delta_roi = 1.5\n");
    let p = problem_at(&text, "tasks[1].params.delta_roi", "0..=1");
    assert!(p.message.contains("1.5"));
    let line = text
        .lines()
        .position(|l| l.starts_with("delta_roi"))
        .unwrap()
        + 1;
    assert_eq!(p.line_col, Some((line, 13)));
    problem_at(&with_reads("session = 4\n"), "reader.session", "0..=3");
    problem_at(
        &with_reads("power_dbm = 40.0\n"),
        "reader.power_dbm",
        "10..=32.5 dBm",
    );
    problem_at(
        &with_reads("antennas = [1, 5]\n").replace("antennas = [1, 2]\n", ""),
        "reader.antennas[1]",
        "1..=4",
    );
    problem_at(
        &with_reads("antennas = [2, 2]\n").replace("antennas = [1, 2]\n", ""),
        "reader.antennas[1]",
        "twice",
    );
    problem_at(&with_reads("[camera]\nfps = 0\n"), "camera.fps", "1..=240");
    problem_at(
        &with_reads("[camera]\npixel_format = \"yuyv\"\nwidth = 641\n"),
        "camera.width",
        "even",
    );
    problem_at(
        &with_reads("[camera]\ndevice = \"video0\"\n"),
        "camera.device",
        "absolute",
    );
    problem_at(
        &with_reads("[clock]\nmax_wait_ms = 0\n"),
        "clock.max_wait_ms",
        "1..=10000",
    );
    problem_at(
        &with_reads("backoff_initial_ms = 1000\nbackoff_max_ms = 10\n"),
        "reader.backoff_max_ms",
        "1000..=3600000",
    );
    problem_at(
        &with_reads("keepalive_interval_ms = 50\n"),
        "reader.keepalive_interval_ms",
        "100..=600000",
    );
    problem_at(
        &with_focus("samples_n = 2\n"),
        "tasks[1].params.samples_n",
        "3..=10000",
    );
    problem_at(
        &with_focus("reach_bound_m = -0.1\n"),
        "tasks[1].params.reach_bound_m",
        "> 0",
    );
    problem_at(
        &with_focus("delta_roi = nan\n"),
        "tasks[1].params.delta_roi",
        "0..=1",
    );
}

#[test]
fn per_antenna_power_names_the_port() {
    problem_at(
        &with_reads("antenna_power_dbm = { 3 = 30.0 }\n"),
        "reader.antenna_power_dbm.3",
        "not one of reader.antennas",
    );
    problem_at(
        &with_reads("antenna_power_dbm = { 2 = 3.0 }\n"),
        "reader.antenna_power_dbm.2",
        "10..=32.5",
    );
    let c = parse(&with_reads("antenna_power_dbm = { 2 = 25.5 }\n")).unwrap();
    assert_eq!(c.reader.antenna_power_dbm.get(&2), Some(&25.5));
}

#[test]
fn duplicate_task_names_are_named() {
    let text = format!(
        "{READER}[[tasks]]\nkind = \"reads\"\nname = \"a\"\n[[tasks]]\nkind = \"reads\"\nname = \"a\"\n"
    );
    let p = problem_at(&text, "tasks[1].name", "duplicate task name \"a\"");
    assert!(p.message.contains("tasks[0]"));
    assert_eq!(p.line_col, Some((9, 8)));
    // Two unnamed tasks of one kind share the default name.
    let text = format!("{READER}[[tasks]]\nkind = \"reads\"\n[[tasks]]\nkind = \"reads\"\n");
    problem_at(&text, "tasks[1].name", "the kind's name");
    let text = format!("{READER}[[tasks]]\nkind = \"reads\"\nname = \"a b\"\n");
    problem_at(&text, "tasks[0].name", "letters, digits");
}

#[test]
fn a_task_antenna_must_be_a_reader_antenna() {
    let text = format!("{READER}[[tasks]]\nkind = \"reads\"\nantennas = [1, 3]\n");
    let p = problem_at(
        &text,
        "tasks[0].antennas[1]",
        "not in reader.antennas [1, 2]",
    );
    assert_eq!(p.line_col, Some((6, 16)));
    let text = with_focus("").replace("kind = \"focus\"\n", "kind = \"focus\"\nantennas = [1]\n");
    problem_at(&text, "tasks[1].antennas", "exactly two antennas");
    let text = with_focus("").replace("antennas = [1, 2]\n", "antennas = [1, 2, 3]\n");
    problem_at(&text, "tasks[1].antennas", "reader.antennas has 3 port(s)");
}

#[test]
fn calibration_files_are_required_checked_and_not_surplus() {
    // A missing file, named with its resolved path.
    let text = with_focus("").replace("cal/camera.yaml", "cal/nope.yaml");
    let p = problem_at(&text, "tasks[1].calibration.camera", "nope.yaml");
    assert!(p.message.contains("No such file"), "{}", p.message);
    assert!(
        p.message.contains("relative paths start at"),
        "{}",
        p.message
    );
    // A directory is not a file.
    let text = with_focus("").replace("cal/camera.yaml", "cal");
    problem_at(&text, "tasks[1].calibration.camera", "not a regular file");
    // A required one absent.
    let text = with_focus("").replace("belt_plane = \"cal/belt.yaml\"\n", "");
    problem_at(
        &text,
        "tasks[1].calibration.belt_plane",
        "missing: a focus task needs",
    );
    // One the kind does not use.
    let text = format!(
        "{READER}[[tasks]]\nkind = \"reads\"\ncalibration = {{ camera = \"cal/camera.yaml\" }}\n"
    );
    problem_at(&text, "tasks[0].calibration.camera", "does not use");
    // Absolute paths are taken as they are.
    let d = calibrated_dir();
    let abs = d.path().join("cal/camera.yaml");
    let text = with_focus("").replace("cal/camera.yaml", abs.to_str().unwrap());
    let c = parse_in(d.path(), &text).unwrap();
    let TaskSpec::Focus { calibration, .. } = &c.tasks[1].spec else {
        panic!()
    };
    assert_eq!(calibration.camera, abs);
}

#[test]
fn a_task_needing_the_camera_without_one_is_named() {
    let text = with_focus("").replace("[camera]\n", "");
    problem_at(&text, "tasks[1].kind", "needs the camera");
}

#[test]
fn at_least_one_task_is_required() {
    problem_at(READER, "tasks", "at least one");
}

#[test]
fn epc_prefixes_are_hex() {
    let text =
        format!("{READER}[[tasks]]\nkind = \"reads\"\nepcs = [\"E280\", \"XYZ\", \"e280\"]\n");
    let ps = problems(&text);
    assert!(ps
        .iter()
        .any(|p| p.key == "tasks[0].epcs[1]" && p.message.contains("not hex")));
    assert!(ps
        .iter()
        .any(|p| p.key == "tasks[0].epcs[2]" && p.message.contains("twice")));
    let text = format!("{READER}[[tasks]]\nkind = \"reads\"\nepcs = [\"E2801170\"]\n");
    let t = &parse(&text).unwrap().tasks[0];
    assert!(t.selects(&Epc::from_hex("e28011700000020a00000001").unwrap()));
    assert!(!t.selects(&Epc::from_hex("300833b2ddd9014000000001").unwrap()));
}

use crate::model::Epc;

#[test]
fn orien3d_arrays_are_checked() {
    let base = |arrays: &str, extra: &str| {
        format!(
            "{READER}[[tasks]]\nkind = \"orien3d\"\nepcs = [\"E280\"]\n[tasks.params]\narrays = {arrays}\n{extra}"
        )
    };
    problem_at(&base("[]", ""), "tasks[0].params.arrays", "missing");
    problem_at(
        &base("[[\"E280AA\", \"E28\"]]", ""),
        "tasks[0].params.arrays[0][1]",
        "not an EPC",
    );
    problem_at(
        &base("[[\"E280AA\", \"3008BB\"]]", ""),
        "tasks[0].params.arrays[0][1]",
        "not selected",
    );
    problem_at(
        &base("[[\"E280AA\", \"E280BB\"], [\"E280BB\", \"E280CC\"]]", ""),
        "tasks[0].params.arrays[1][0]",
        "already in an array (tasks[0].params.arrays[0][1])",
    );
    problem_at(
        &base("[[\"E280AA\", \"E280BB\", \"E280CC\"]]", ""),
        "tasks[0].params.arrays[0]",
        "length",
    );
    problem_at(
        &base("[[\"E280AA\", \"E280BB\"]]", "angle_step_deg = 50.0\n"),
        "tasks[0].params.angle_step_deg",
        "<= 45 deg",
    );
    problem_at(
        &base("[[\"E280AA\", \"E280BB\"]]", "tag_spacing_m = 1.0\n"),
        "tasks[0].params.tag_spacing_m",
        "0.01..=0.2",
    );
}

#[test]
fn mvo_search_steps_must_nest() {
    let text = |params: &str| {
        format!(
            "{READER}[camera]\n[[tasks]]\nkind = \"mvo\"\n[tasks.calibration]\ncamera = \"cal/camera.yaml\"\nantennas = \"cal/antennas.toml\"\n[tasks.params]\n{params}"
        )
    };
    problem_at(
        &text("refine_step_deg = 6.0\n"),
        "tasks[0].params.refine_step_deg",
        "at most doa_step_deg",
    );
    problem_at(
        &text("scale_min = 2.0\nscale_max = 1.0\n"),
        "tasks[0].params.scale_max",
        "greater than scale_min",
    );
    problem_at(
        &text("array_len = 1\n"),
        "tasks[0].params.array_len",
        "2..=10000",
    );
    // The calibration files are optional for mvo (a known path needs none).
    parse(&text("").replace("antennas = \"cal/antennas.toml\"\n", "")).unwrap();
    problem_at(
        &text("boresight = [0.0, 0.0, 0.0]\n"),
        "tasks[0].params.boresight",
        "non-zero",
    );
    problem_at(
        &text("boresight = [0.0, 1.0, 0.0]\nup = [0.0, -2.0, 0.0]\n"),
        "tasks[0].params.up",
        "parallel",
    );
    problem_at(
        &text("selection = \"best\"\n"),
        "tasks[0].params.selection",
        "",
    );
    assert!(parse(&text("phase_offsets = 1\n")).is_err());
    let ok = text("").replace("[tasks.params]\n", "phase_offsets = \"cal/phase.toml\"\n");
    parse(&ok).unwrap();
}

#[test]
fn log_levels_and_filters_are_checked() {
    for ok in ["debug", "WARN", "info,llrp=debug", "tagsight::sync=trace"] {
        parse(&with_reads(&format!("[logging]\nlevel = \"{ok}\"\n"))).unwrap();
    }
    for bad in ["inof", "", "info,=debug", "llrp=loud"] {
        problem_at(
            &with_reads(&format!("[logging]\nlevel = \"{bad}\"\n")),
            "logging.level",
            "",
        );
    }
    problem_at(
        &with_reads("[logging]\nformat = \"xml\"\n"),
        "logging.format",
        "text",
    );
}

#[test]
fn publish_prefixes_are_checked() {
    problem_at(
        &with_reads("[publish]\nprefix = \"tag sight/\"\n"),
        "publish.prefix",
        "without spaces",
    );
    problem_at(
        &with_reads("[publish]\nprefix = \"\"\n"),
        "publish.prefix",
        "1..=200",
    );
    problem_at(
        &with_reads("[publish]\nprefix = \"iox2://x/\"\n"),
        "publish.prefix",
        "iox2://",
    );
    problem_at(
        &with_reads("[publish]\nmax_subscribers = 0\n"),
        "publish.max_subscribers",
        "1..=1024",
    );
}

#[test]
fn every_problem_is_reported_at_once_in_file_order() {
    let text = format!(
        "{READER}session = 9\n[clock]\nmax_wait_ms = 0\n[[tasks]]\nkind = \"reads\"\nantennas = [4]\n"
    );
    let ps = problems(&text);
    let keys: Vec<&str> = ps.iter().map(|p| p.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            "reader.session",
            "clock.max_wait_ms",
            "tasks[0].antennas[0]"
        ]
    );
    let e = parse(&text).unwrap_err().to_string();
    assert!(
        e.starts_with("test.toml: invalid configuration (3 problems):"),
        "{e}"
    );
    assert!(
        e.contains("\n  test.toml:4:11: reader.session: must be in 0..=3, got 9"),
        "{e}"
    );
}

#[test]
fn text_that_is_not_toml_is_a_syntax_error_with_a_place() {
    match parse("[reader]\naddress = = 1\n") {
        Err(ConfigError::Syntax { line_col, .. }) => assert_eq!(line_col, Some((2, 11))),
        other => panic!("expected a syntax error, got {other:?}"),
    }
}

#[test]
fn a_file_too_large_or_missing_is_an_io_error() {
    let d = tempfile::tempdir().unwrap();
    let big = d.path().join("big.toml");
    std::fs::write(&big, "#".repeat(MAX_FILE_BYTES as usize + 1)).unwrap();
    let e = Config::load(&big).unwrap_err();
    assert!(
        matches!(e, ConfigError::Io { .. }) && e.to_string().contains("limit"),
        "{e}"
    );
    let e = Config::load(d.path().join("none.toml")).unwrap_err();
    assert!(matches!(e, ConfigError::Io { .. }), "{e}");
    std::fs::write(&big, [0xff, 0xfe, b'\n']).unwrap();
    assert!(matches!(Config::load(&big), Err(ConfigError::Io { .. })));
}

#[test]
fn the_exit_status_for_a_bad_config_is_ex_config() {
    assert_eq!(EX_CONFIG, 78);
}

// ---------------------------------------------------------------------------------------------
// The shipped files
// ---------------------------------------------------------------------------------------------

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config")
        .join(name)
}

/// `config/demo.toml` with its commented-out RF-Focus task block uncommented.
fn demo_with_focus() -> Config {
    Config::load(shipped("demo.toml")).unwrap()
}

#[test]
fn the_shipped_files_load() {
    let gantry = Config::load(shipped("tagsight.toml")).unwrap();
    let kinds: Vec<TaskKind> = gantry.tasks.iter().map(Task::kind).collect();
    assert_eq!(kinds, [TaskKind::Reads, TaskKind::Focus]);
    let demo = demo_with_focus();
    let kinds: Vec<TaskKind> = demo.tasks.iter().map(Task::kind).collect();
    assert_eq!(kinds, [TaskKind::Reads, TaskKind::Focus]);
    // The demo describes the conveyor scene's hardware.
    let scene = crate::sim::scene::Scene::shipped("conveyor").unwrap();
    let cam = demo.camera.as_ref().unwrap();
    assert_eq!(
        (cam.width, cam.height),
        (scene.camera.width, scene.camera.height)
    );
    assert_eq!(f64::from(cam.fps), scene.camera.fps);
    assert_eq!(demo.reader.mode.0, scene.reader.mode_id);
    assert_eq!(demo.reader.session, scene.reader.session);
    let ports: Vec<u16> = scene.reader.antennas.iter().map(|a| a.port).collect();
    assert_eq!(demo.reader.antennas, ports);
    // Its region of interest is the scene's.
    let TaskSpec::Focus { params, .. } = &demo.tasks[1].spec else {
        panic!("not focus")
    };
    let roi = scene.roi.as_ref().unwrap();
    let (c, s) = (roi.center_m.unwrap(), roi.size_m.unwrap());
    let h = [s[0] / 2.0, s[1] / 2.0];
    assert_eq!(
        params.roi_m,
        Some([c[0] - h[0], c[1] - h[1], c[0] + h[0], c[1] + h[1]])
    );
    // Every EPC of the scene is one the focus task looks at (it must see the false positives to
    // reject them).
    let focus = &demo.tasks[1];
    for o in &scene.objects {
        for t in &o.tags {
            assert!(focus.selects(&Epc::from_hex(&t.epc).unwrap()), "{}", t.epc);
        }
    }
    for t in &scene.false_positive_tags {
        assert!(focus.selects(&Epc::from_hex(&t.epc).unwrap()), "{}", t.epc);
    }
}

#[test]
fn the_shipped_files_round_trip() {
    for name in ["tagsight.toml", "demo.toml"] {
        let c = Config::load(shipped(name)).unwrap();
        let text = c.to_toml().unwrap();
        let again = Config::from_toml_str(
            &text,
            Path::new("effective.toml"),
            Path::new("/nonexistent"),
        )
        .unwrap_or_else(|e| panic!("{name}: {e}\n{text}"));
        assert_eq!(again, c, "{name}");
    }
}

#[test]
fn a_config_with_every_key_round_trips() {
    let d = calibrated_dir();
    std::fs::write(d.path().join("cal/cnn.onnx"), "x").unwrap();
    let text = format!(
        "[reader]\naddress = \"[2001:db8::2]:6000\"\nantennas = [1, 2, 3]\npower_dbm = 31.0\nantenna_power_dbm = {{ 3 = 20.25 }}\nreader_mode = 1005\nexpected_region = \"etsi\"\nhop_table_id = 2\n\
         [camera]\npixel_format = \"yuyv\"\n[logging]\nformat = \"json\"\n\
         [[tasks]]\nkind = \"reads\"\nepcs = [\"ab\"]\n\
         [[tasks]]\nkind = \"mvo\"\nantennas = [3]\ncalibration = {{ camera = \"cal/camera.yaml\", antennas = \"cal/antennas.toml\", phase_offsets = \"cal/phase.toml\" }}\nparams = {{ scale_min = 0.2, scale_max = 1.5 }}\n\
         [[tasks]]\nkind = \"orien3d\"\ncalibration = {{ orientation_model = \"cal/cnn.onnx\", patterns = \"cal/pair.patterns.json\" }}\nparams = {{ arrays = [[\"0a0b\", \"0a0c\"]] }}\n\
         [[tasks]]\nkind = \"focus\"\nname = \"f\"\nantennas = [1, 3]\n{FOCUS_CAL}"
    );
    let c = parse_in(d.path(), &text).unwrap();
    let again = parse_in(Path::new("/nonexistent"), &c.to_toml().unwrap()).unwrap();
    assert_eq!(again, c);
}

/// Every key the schema has, as dotted paths with array indices dropped.
fn schema_keys(v: &toml::Value, prefix: &str, out: &mut std::collections::BTreeSet<String>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                out.insert(p.clone());
                // The per-antenna power table's keys are ports, not schema keys.
                if k != "antenna_power_dbm" {
                    schema_keys(v, &p, out);
                }
            }
        }
        toml::Value::Array(a) => {
            for v in a {
                if v.is_table() {
                    schema_keys(v, prefix, out);
                }
            }
        }
        _ => {}
    }
}

#[test]
fn the_shipped_gantry_file_documents_every_key() {
    let d = calibrated_dir();
    std::fs::write(d.path().join("cal/cnn.onnx"), "x").unwrap();
    super::tests_tls::write_reader_and_client_certificates(&d.path().join("cal"));
    // A configuration using every key, every kind and every calibration file.
    let text = format!(
        "[reader]\naddress = \"x\"\nantennas = [1, 2]\npower_dbm = 31.0\nantenna_power_dbm = {{ 2 = 20.0 }}\nexpected_region = \"etsi\"\nhop_table_id = 2\n{}[camera]\n\
         [[tasks]]\nkind = \"reads\"\nepcs = [\"ab\"]\n\
         [[tasks]]\nkind = \"mvo\"\ncalibration = {{ camera = \"cal/camera.yaml\", antennas = \"cal/antennas.toml\", phase_offsets = \"cal/phase.toml\" }}\nparams = {{ scale_min = 0.2, scale_max = 1.5 }}\n\
         [[tasks]]\nkind = \"orien3d\"\ncalibration = {{ orientation_model = \"cal/cnn.onnx\", patterns = \"cal/pair.patterns.json\", coupling = \"cal/pair.coupling.toml\", camera = \"cal/camera.yaml\" }}\nparams = {{ arrays = [[\"0a0b\", \"0a0c\"]], label = {{ antenna_in_camera_m = [0.0, 0.18, 0.04] }} }}\n\
         [[tasks]]\nkind = \"focus\"\n{FOCUS_CAL}",
        super::tests_tls::TLS_SECTION

    );
    let c = parse_in(d.path(), &text).unwrap();
    let v: toml::Value = toml::from_str(&c.to_toml().unwrap()).unwrap();
    let mut keys = std::collections::BTreeSet::new();
    schema_keys(&v, "", &mut keys);
    let doc = std::fs::read_to_string(shipped("tagsight.toml")).unwrap();
    let missing: Vec<&String> = keys
        .iter()
        .filter(|k| {
            let last = k.rsplit('.').next().unwrap_or(k);
            // As a key (`key =`, maybe commented out) or, for a table, as its header.
            !(doc.contains(&format!("{last} ="))
                || doc.contains(&format!("[{k}]"))
                || doc.contains(&format!("[tasks.{last}]")))
        })
        .collect();
    assert!(
        missing.is_empty(),
        "config/tagsight.toml does not document {missing:?}"
    );
    assert!(keys.len() > 60, "the walk found only {} keys", keys.len());
}

#[test]
fn the_shipped_calibration_is_within_an_installers_error_of_the_conveyor_scene() {
    // The files are tool-made from simulated sessions with an installer's errors (`tagsight
    // calibrate all`, src/sim/install.rs), so they hold the scene's values only up to those
    // errors: the bounds below are what the installer's errors allow (seeds 1-8 of `calibrate
    // all` measured when written: fx within 1.5 px, principal point within 2.1 px, distortion
    // within 0.45 px, camera within 6.3 mm and 1.8 deg of where the belt frame meant it,
    // antennas within 11.3 cm), and each file says it is an example.
    use crate::fusion::focus::calibration::AntennaFile;
    use crate::fusion::focus::offsets::PhaseOffsetTable;
    use crate::sim::install::{distortion_difference_px, nominal_belt_frame};
    use crate::vision::calibrate::{BeltCalibration, CameraCalibration};
    use nalgebra::{Point3, Rotation3, Vector3};
    let scene = crate::sim::scene::Scene::shipped("conveyor").unwrap();
    let cal = shipped("calibration");
    let camera = CameraCalibration::load(&cal.join("camera.toml")).unwrap();
    assert!(camera.example());
    let i = scene.camera.intrinsics;
    let k = camera.intrinsics;
    assert_eq!(
        (k.width, k.height),
        (scene.camera.width, scene.camera.height)
    );
    assert!(
        (k.fx - i.fx).abs() < 4.0 && (k.fy - i.fy).abs() < 4.0,
        "{k:?}"
    );
    assert!(
        (k.cx - i.cx).abs() < 4.0 && (k.cy - i.cy).abs() < 4.0,
        "{k:?}"
    );
    let d = distortion_difference_px(k.distortion, &i, k.width, k.height);
    assert!(d < 1.0, "distortion {d} px off");
    assert!(!camera.views.is_empty() && camera.rms_reprojection_px < 0.3);
    // The belt frame is the board's (z down into the belt, src/sim/install.rs
    // nominal_belt_frame): the camera 1.8 m above it, looking along its +z.
    let belt = BeltCalibration::load(&cal.join("belt_plane.toml")).unwrap();
    assert!(belt.example());
    assert_eq!(
        (belt.intrinsics.width, belt.intrinsics.height),
        (k.width, k.height)
    );
    let (rot, _): (Rotation3<f64>, Vector3<f64>) = belt.plane.rt().unwrap();
    let from_rvec = Rotation3::from_scaled_axis(Vector3::from(belt.rvec));
    assert!((from_rvec.matrix() - rot.matrix()).norm() < 1e-9);
    let nominal = nominal_belt_frame([0.0, 0.0]);
    let eye = nominal.inverse() * Point3::from(scene.camera.pose.position_m);
    let got = Vector3::from(belt.camera_in_plane_m);
    assert!(
        (got - eye.coords).norm() < 0.02,
        "camera at {got:?}, meant {eye:?}"
    );
    let view = rot * Vector3::z();
    assert!(view.z > 0.999, "belt +z is not along the view: {view:?}");
    // Antenna positions, port by port, against the scene's in the belt frame meant.
    let ants = AntennaFile::load(&cal.join("antennas.toml")).unwrap();
    assert!(ants.example());
    assert_eq!(ants.antennas.len(), scene.reader.antennas.len());
    for a in &scene.reader.antennas {
        let want = nominal.inverse() * Point3::from(a.position_m);
        let got = Point3::from(ants.get(a.port).unwrap().position_m);
        assert!(
            (got - want).norm() < 0.15,
            "port {}: {got} vs {want}",
            a.port
        );
    }
    let table = PhaseOffsetTable::load(&cal.join("phase_offsets.toml")).unwrap();
    assert!(table.example());
    assert_eq!(table.len(), 32);
}

#[test]
fn self_calibration_keys_are_checked() {
    problem_at(
        &with_focus("self_calibration = true\nself_calibration_min_score = 1.5\n"),
        "tasks[1].params.self_calibration_min_score",
        "0..=1",
    );
    problem_at(
        &with_focus("self_calibration = true\nself_calibration_interval_s = 0.1\n"),
        "tasks[1].params.self_calibration_interval_s",
        "1..=3600 s",
    );
    problem_at(
        &with_focus("self_calibration_file = \"self.toml\"\n"),
        "tasks[1].params.self_calibration_file",
        "self_calibration = false",
    );
    problem_at(
        &with_focus(
            "self_calibration = true\nself_calibration_file = \"/nonexistent-dir-xyz/self.toml\"\n",
        ),
        "tasks[1].params.self_calibration_file",
        "does not exist",
    );
}
