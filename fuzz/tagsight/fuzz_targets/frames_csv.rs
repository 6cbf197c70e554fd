//! `source::replay::frames_csv::parse` (what a replay reads a session's `frames.csv` with) on
//! arbitrary text: never panics; on `Ok`, one time per non-empty line after the header, and
//! the times strictly increase. (`sim::video::read_frames_csv`, the simulator's own reader,
//! takes a path and is used only by tests; it is not fuzzed.)
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use tagsight::source::replay::frames_csv;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(times) = frames_csv::parse(Path::new("frames.csv"), text) else {
        return;
    };
    let lines = text
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .count();
    assert_eq!(times.len(), lines);
    assert!(
        times.windows(2).all(|w| w[0] < w[1]),
        "times not increasing"
    );
});
