//! The cart's example calibration for RF-MVO with visual odometry, made the way an installer
//! would make it (as `tagsight calibrate all` does for the conveyor):
//!
//! ```text
//! cargo run --example cart_calibration -- --out config/cart-calibration [--seed 1] \
//!     [--work /tmp/tagsight-cart-calibration]
//! ```
//!
//! 1. `camera.toml`: 19 checkerboard views rendered with the cart scene's camera
//!    (`sim::install::camera_views`: hand-held board, lens blur, sensor noise), calibrated by
//!    `tagsight calibrate camera` (Zhang; k3 held at 0).
//! 2. `antennas.toml` (frame `"camera"`): each antenna's offset from the camera along the
//!    camera's axes, tape-measured (`sim::install::tape_cart_offsets`: the tape's error on each
//!    component, read to the millimetre).
//!
//! Both files carry `example = true` and a header saying how they were made. The scene is
//! used to make the sessions only; its true values are printed beside the files' (stdout,
//! JSON), never written into them.

use std::path::PathBuf;

use tagsight::cli::calibrate_all::intrinsics_from_rendered_views;
use tagsight::fusion::focus::calibration::antenna_file::ANTENNA_FILE_CAMERA_FRAME;
use tagsight::fusion::focus::calibration::AntennaFile;
use tagsight::sim::install::{self, tape_cart_offsets};
use tagsight::sim::scene::Scene;

type Error = Box<dyn std::error::Error>;

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .cloned()
}

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().collect();
    let out = PathBuf::from(arg(&args, "--out").ok_or("--out DIR is required")?);
    let seed: u64 = arg(&args, "--seed").map_or(Ok(1), |s| s.parse())?;
    let work = PathBuf::from(
        arg(&args, "--work").unwrap_or_else(|| "/tmp/tagsight-cart-calibration".into()),
    );
    let scene = Scene::shipped("cart")?;
    std::fs::create_dir_all(&out)?;
    let made_by = format!(
        "Made by `cargo run --example cart_calibration -- --out {} --seed {seed}` from a simulated",
        out.display()
    );

    // 1. Intrinsics through `tagsight calibrate camera`, as `calibrate all` makes them.
    let summary = intrinsics_from_rendered_views(
        &scene,
        "cart",
        &work.join("views"),
        seed,
        &made_by,
        &out.join("camera.toml"),
    )
    .map_err(|e| e.to_string())?;

    // 2. The antennas' offsets from the camera, by tape.
    let offsets = tape_cart_offsets(&scene, seed).ok_or("the cart scene has no cart")?;
    let mut file = AntennaFile::from_positions(offsets.iter().copied());
    file.frame = ANTENNA_FILE_CAMERA_FRAME.into();
    file.example = true;
    let header = format!(
        "# Reader antenna offsets from the camera (RF-MVO's Delta X_{{A,C}}, thesis Sec. 4.3.1), metres,\n\
         # in the camera frame (x right, y down, z forward, origin at the optical centre).\n\
         # Example calibration made from a simulated session; replace it with your own.\n\
         # {made_by}\n\
         # tape session: each component measured along the camera's axes with a tape (Gaussian\n\
         # error sigma {:.4} m per component: the thesis' 1.94 cm mean tape error, Sec. 3.5.3 /\n\
         # Fig. 3.15), read to the millimetre (src/sim/install.rs tape_cart_offsets).\n",
        install::tape_sigma_m()
    );
    file.save_with_header(&out.join("antennas.toml"), &header)?;
    // The truth, for the record (never written into a file).
    let state = scene.state_at(0.0);
    let w2c = state.camera_to_world.inverse();
    let truth: Vec<_> = state
        .antennas
        .iter()
        .map(|a| {
            let o = w2c * a.position_m;
            serde_json::json!({"port": a.port, "true_offset_m": [o.x, o.y, o.z]})
        })
        .collect();
    println!(
        "{}",
        serde_json::json!({"camera": summary, "offsets_m": offsets, "truth": truth})
    );
    Ok(())
}
