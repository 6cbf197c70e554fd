//! Link order of the `tagsight` binary, for its start-up time only (no effect on behaviour).
//!
//! OpenCV's imgcodecs and videoio pull in about 240 shared libraries (GDAL, FFmpeg, GStreamer,
//! ...). Before `main`, the dynamic loader resolves some 80,000 symbol references among them,
//! each by walking the libraries in breadth-first load order until one defines the symbol; a
//! library deep in that order that refers to its own symbols tens of thousands of times (GDAL,
//! Xerces, GEOS) pays a walk past a hundred libraries for each. Naming those few as direct
//! dependencies of the binary moves them to the front of the order: on the Debian 12 machines
//! of this project the binary starts in ~115 ms of CPU instead of ~165 ms (`perf stat -r 20
//! tagsight --help`, docs/BENCHMARKS.md).
//!
//! Only libraries that OpenCV's own dependency closure already loads are named (checked with
//! `ldd`), so nothing extra is ever loaded; if `pkg-config` or `ldd` is missing, or none of the
//! names is found, the link is left as it is.

use std::collections::HashSet;
use std::process::Command;

/// Libraries with the most symbol relocations in Debian 12's OpenCV 4.6 closure (readelf -r,
/// non-relative), heaviest first.
const HEAVY: &[&str] = &[
    "libgdal.so",
    "libxerces-c-3.2.so",
    "libgeos.so",
    "libcrypto.so",
    "libproj.so",
    "libpoppler.so",
    "libkmldom.so",
    "libhdf5_serial.so",
    "libgdcmMSFF.so",
];

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    let Some(libdir) = Command::new("pkg-config")
        .args(["--variable=libdir", "opencv4"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_owned())
    else {
        return;
    };
    // Every library the OpenCV modules we link load, as `ldd` resolves them.
    let mut loaded = HashSet::new();
    for module in ["imgcodecs", "videoio"] {
        let Some(out) = Command::new("ldd")
            .arg(format!("{libdir}/libopencv_{module}.so"))
            .output()
            .ok()
            .filter(|o| o.status.success())
        else {
            return;
        };
        for line in String::from_utf8_lossy(&out.stdout).lines() {
            // "\tlibgdal.so.32 => /lib/x86_64-linux-gnu/libgdal.so.32 (0x...)"
            if let Some((name, _)) = line.trim().split_once(" => ") {
                loaded.insert(name.to_owned());
            }
        }
    }
    let early: Vec<&String> = HEAVY
        .iter()
        .filter_map(|stem| {
            loaded
                .iter()
                .find(|n| *n == stem || n.starts_with(&format!("{stem}.")))
        })
        .collect();
    if early.is_empty() {
        return;
    }
    println!("cargo:rustc-link-arg-bins=-Wl,--push-state,--no-as-needed");
    for name in early {
        println!("cargo:rustc-link-arg-bins=-l:{name}");
    }
    println!("cargo:rustc-link-arg-bins=-Wl,--pop-state");
}
