//! `source::replay::Manifest::parse` (a session's `manifest.toml`) on arbitrary text: never
//! panics; a manifest it accepts, written back with `Manifest::to_toml`, parses to the same
//! manifest.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use tagsight::source::replay::Manifest;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("manifest.toml");
    let Ok(m) = Manifest::parse(path, text) else {
        return;
    };
    let written = m.to_toml();
    match Manifest::parse(path, &written) {
        Ok(again) => assert_eq!(again, m, "round trip changed the manifest:\n{written}"),
        Err(e) => panic!("to_toml wrote a manifest parse refuses: {e}\n{written}"),
    }
});
