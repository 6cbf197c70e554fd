//! `tagsight calibrate all --out DIR [--seed N] [--work DIR]`: every example calibration file
//! of the demo made the way an installer would make it (issue 12): simulated calibration
//! sessions with an installer's errors ([`crate::sim::install`]), each handed to the
//! calibration subcommand a user would run on real ones:
//!
//! 1. `calibrate camera --images WORK/views`: 19 checkerboard views rendered from the conveyor
//!    scene's camera (hand-held board, lens blur, sensor noise);
//! 2. `calibrate belt --image WORK/belt.png --intrinsics DIR/camera.toml`: a photo of a board
//!    laid on the belt, its origin corner on the ROI-centre mark, a few mm and about a degree
//!    off (the board defines the belt frame);
//! 3. `calibrate antennas --measurements DIR/antenna_measurements.toml`: tape distances from four
//!    marks on the belt to each antenna, with the tape's error (thesis Sec. 3.5.3, Fig. 3.15);
//! 4. `calibrate phase-offsets WORK/known-distances --known-distances
//!    DIR/phase_calibration_placements.toml --antennas DIR/antennas.toml`: a simulated session of
//!    the conveyor's reader with the thesis' three-tag rig (`config/scenes/phase-calibration.toml`),
//!    the rig's positions as the installer measured them (about 1 cm off).
//!
//! Every file is written with `example = true` and a header saying how it was made. The
//! simulator's truth (the scene) makes the sessions, as the world makes a real installer's,
//! and is otherwise used only for the error printed (JSON on stdout, `error_vs_truth` per
//! calibration; a short table on stderr); it is never written into a file.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Rotation3, Vector3};
use opencv::core::Vector as CvVector;
use opencv::imgcodecs;
use serde_json::{json, Value};

use super::calibrate::{BeltArgs, BoardArgs, CameraArgs, EXAMPLE_NOTE};
use super::calibrate_rf::{AntennasArgs, PhaseOffsetsArgs};
use super::CliError;
use crate::fusion::focus::calibration::AntennaFile;
use crate::fusion::focus::offsets::PhaseOffsetTable;
use crate::sim::install::{self, Stream};
use crate::sim::scene::Scene;
use crate::vision::calibrate::{comment_block, BeltCalibration, CameraCalibration};
use crate::vision::plane::pixel_to_plane;

/// Arguments of `tagsight calibrate all`.
#[derive(Debug, Clone, clap::Args)]
pub struct AllArgs {
    /// The directory the calibration files are written to (e.g. config/calibration).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The seed of the installer's errors (board poses, placement, tape, rig).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,
    /// Where the simulated calibration sessions are written (views, belt photo, RF session);
    /// a fixed path by default, so that the files' headers are reproducible.
    #[arg(long, value_name = "DIR", default_value = "/tmp/tagsight-calibration")]
    pub work: PathBuf,
    /// The phase-calibration scene: the conveyor's reader with the tag rig.
    #[arg(
        long,
        value_name = "FILE",
        default_value = "config/scenes/phase-calibration.toml"
    )]
    pub phase_scene: PathBuf,
}

fn sim_err(what: &str) -> impl Fn(String) -> CliError + '_ {
    move |e| CliError::Simulate(format!("calibrate all, {what}: {e}"))
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> CliError + '_ {
    move |e| CliError::Simulate(format!("calibrate all: {}: {e}", path.display()))
}

fn write_png(path: &Path, image: &opencv::core::Mat) -> Result<(), CliError> {
    let ok = path
        .to_str()
        .is_some_and(|p| imgcodecs::imwrite(p, image, &CvVector::new()).unwrap_or(false));
    if ok {
        Ok(())
    } else {
        Err(CliError::Simulate(format!(
            "calibrate all: cannot write {}",
            path.display()
        )))
    }
}

/// A fresh, empty directory `dir` (removed first if it exists).
fn fresh_dir(dir: &Path) -> Result<(), CliError> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(io_err(dir))?;
    }
    std::fs::create_dir_all(dir).map_err(io_err(dir))
}

/// An installer's intrinsics session for `scene`'s camera: the hand-held checkerboard views of
/// [`install::camera_views`] (seeded errors, lens blur, the scene's sensor noise) written as
/// PNGs into `views` (emptied first) and calibrated by `tagsight calibrate camera` (Zhang, k3
/// held at 0) into `out`, marked as an example, its header beginning with `made_by` and naming
/// `scene_name`. Returns the calibration's summary.
///
/// # Errors
/// Rendering, writing the views, or the calibration fails.
pub fn intrinsics_from_rendered_views(
    scene: &Scene,
    scene_name: &str,
    views: &Path,
    seed: u64,
    made_by: &str,
    out: &Path,
) -> Result<Value, CliError> {
    fresh_dir(views)?;
    let camera = scene.state_at(0.0).world_snapshot(scene).camera;
    let images = install::camera_views(&camera, scene.noise.image_sigma_dn, seed)
        .map_err(|e| sim_err("camera views")(e.to_string()))?;
    for (i, img) in images.iter().enumerate() {
        write_png(&views.join(format!("view_{i:02}.png")), img)?;
    }
    let (cols, rows, square) = install::CAMERA_BOARD;
    super::calibrate::camera(&CameraArgs {
        images: Some(views.to_path_buf()),
        session: None,
        every: 15,
        max_views: 60,
        fix_k3: true,
        board: BoardArgs {
            board: format!("{cols}x{rows}"),
            square_mm: square * 1000.0,
        },
        example: true,
        note: vec![
            made_by.to_owned(),
            format!("intrinsics session: {} views of a {cols}x{rows} (inner corners), {} mm checkerboard rendered by", images.len(), square * 1000.0),
            format!("the simulator (src/sim/install.rs camera_views) with the {scene_name} scene's camera, hand-held"),
            "0.55-1 m away, tilted up to 35 deg, towards every image corner (seeded errors), lens blur".into(),
            format!("sigma {} px, sensor noise {} DN; k3 held at 0 (a mild lens). Thesis Sec. 3.4.2.", install::BLUR_SIGMA_PX, scene.noise.image_sigma_dn),
        ],
        out: out.to_path_buf(),
    })
}

/// Runs `tagsight calibrate all`; returns the summary (printed by [`super::calibrate::run`]).
///
/// # Errors
/// What a simulation, a rendering or one of the calibrations reports, naming it.
pub fn run(a: &AllArgs) -> Result<Value, CliError> {
    let scene = Scene::shipped("conveyor").map_err(|e| CliError::Scene(e.to_string()))?;
    // Read first, so that a missing scene fails before anything is written.
    let phase_scene = Scene::load(&a.phase_scene).map_err(|e| CliError::Scene(e.to_string()))?;
    std::fs::create_dir_all(&a.out).map_err(io_err(&a.out))?;
    std::fs::create_dir_all(&a.work).map_err(io_err(&a.work))?;
    let seed = a.seed;
    let made_by = format!(
        "Made by `tagsight calibrate all --out {} --seed {seed}` (`make calibrate`) from a simulated",
        a.out.display()
    );
    let out = |name: &str| a.out.join(name);

    // 1. Intrinsics.
    let cam_summary = intrinsics_from_rendered_views(
        &scene,
        "conveyor",
        &a.work.join("views"),
        seed,
        &made_by,
        &out("camera.toml"),
    )?;

    // 2. The belt plane.
    let mark = scene
        .roi
        .as_ref()
        .and_then(|r| r.center_m)
        .unwrap_or([0.0, 0.0]);
    let placement = install::board_placement(mark, seed);
    let nominal = install::nominal_belt_frame(mark);
    let (photo, _) = install::belt_photo(&scene, &placement, seed)
        .map_err(|e| sim_err("belt photo")(e.to_string()))?;
    let belt_png = a.work.join("belt.png");
    write_png(&belt_png, &photo)?;
    let (bcols, brows, bsquare) = install::BELT_BOARD;
    let belt_summary = super::calibrate::belt(&BeltArgs {
        image: belt_png.clone(),
        intrinsics: out("camera.toml"),
        board: BoardArgs {
            board: format!("{bcols}x{brows}"),
            square_mm: bsquare * 1000.0,
        },
        example: true,
        note: vec![
            made_by.clone(),
            format!("photo of a {bcols}x{brows}, {} mm checkerboard lying on the belt (src/sim/install.rs", bsquare * 1000.0),
            "belt_photo), rendered with the conveyor scene's camera. The board defines the belt frame (origin at its".into(),
            "first inner corner, x along its rows = along the belt, y across, z = x cross y pointing down into the belt, as".into(),
            "OpenCV orders a board seen from its face): the installer laid that corner on".into(),
            format!("the ROI-centre mark, off by sigma {} mm per axis and {} deg of yaw, the board {} mm thick (seeded).", install::BOARD_PLACEMENT_SIGMA_M * 1e3, install::BOARD_YAW_SIGMA_DEG, install::BOARD_THICKNESS_M * 1e3),
            "Thesis Sec. 3.4.2.".into(),
        ],
        out: out("belt_plane.toml"),
    })?;

    // 3. Antenna positions from tape measurements.
    let meas_path = out("antenna_measurements.toml");
    write_antenna_measurements(&scene, &placement, seed, &made_by, &meas_path)?;
    let ant_summary = super::calibrate_rf::antennas(&AntennasArgs {
        measurements: meas_path.clone(),
        example: true,
        note: vec![
            made_by.clone(),
            "tape session: antenna_measurements.toml.".into(),
        ],
        out: out("antennas.toml"),
    })?;

    // 4. Phase offsets from a known-distance session with the rig placed by hand.
    let session = a.work.join("known-distances");
    fresh_dir(&session)?;
    let label = a.phase_scene.display().to_string();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| sim_err("tokio runtime")(e.to_string()))?;
    runtime
        .block_on(crate::sim::session::simulate(phase_scene, &label, &session))
        .map_err(|e| sim_err("phase-calibration session")(e.to_string()))?;
    let rig = rig_truth(&session)?;
    let measured = install::measured_rig_positions(
        &rig.iter().map(|(_, p)| *p).collect::<Vec<_>>(),
        &placement,
        seed,
    );
    let place_path = out("phase_calibration_placements.toml");
    let mut place = comment_block(&[
        "Where the tags of the known-distance calibration session were (`tagsight calibrate phase-offsets".into(),
        "--known-distances`): the thesis' rig (Sec. 3.5.3: three H47 16 cm apart, 43 cm below the antennas),".into(),
        "tag centres in the belt frame of belt_plane.toml, metres, as the installer measured them.".into(),
        EXAMPLE_NOTE.into(),
        made_by.clone(),
        "rig (src/sim/install.rs measured_rig_positions): each".into(),
        format!("position off by a Gaussian error of {:.0} cm RMS in 3-D (assumed), read to the millimetre. The", install::RIG_PLACEMENT_RMS_M * 100.0),
        format!("session: tagsight simulate {label} --out {}", session.display()),
    ]);
    place.push_str("format = \"tagsight-known-distances\"\nversion = 1\nexample = true\n");
    for ((epc, _), p) in rig.iter().zip(&measured) {
        place.push_str(&format!(
            "\n[[placement]]\nepc = \"{epc}\"\nposition_m = [{:.3}, {:.3}, {:.3}]\n",
            p[0], p[1], p[2]
        ));
    }
    std::fs::write(&place_path, place).map_err(io_err(&place_path))?;
    let phase_summary = super::calibrate_rf::phase_offsets(&PhaseOffsetsArgs {
        sessions: vec![session.clone()],
        known_distances: Some(place_path.clone()),
        reflector: None,
        antennas: Some(out("antennas.toml")),
        note: vec![
            made_by.clone(),
            "known-distance session of the conveyor's reader:".into(),
            format!("tagsight simulate {label} --out {}; the rig's", session.display()),
            "positions as measured (phase_calibration_placements.toml), the antennas as calibrated (antennas.toml).".into(),
        ],
        example: true,
        out: out("phase_offsets.toml"),
    })?;

    // The errors against the truth, printed only.
    let errors = json!({
        "camera": camera_error(&scene, &out("camera.toml"))?,
        "belt_plane": belt_error(
            &scene,
            &placement,
            &nominal,
            &out("camera.toml"),
            &out("belt_plane.toml"),
        )?,
        "antennas": antenna_error(&scene, &nominal, &out("antennas.toml"))?,
        "phase_offsets": offset_error(&scene, &out("phase_offsets.toml"))?,
    });
    eprintln!("calibrate all (seed {seed}): error against the simulator's truth");
    eprintln!(
        "{}",
        serde_json::to_string_pretty(&errors).unwrap_or_default()
    );
    Ok(json!({
        "calibration": "all",
        "seed": seed,
        "out": a.out,
        "work": a.work,
        "error_vs_truth": errors,
        "camera": cam_summary,
        "belt": belt_summary,
        "antennas": ant_summary,
        "phase_offsets": {
            "samples": phase_summary["samples"],
            "ports": phase_summary["ports"],
        },
    }))
}

/// Each tag's (static) position in a session's truth.json, world frame.
fn rig_truth(session: &Path) -> Result<Vec<(String, [f64; 3])>, CliError> {
    let path = session.join("truth.json");
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    let truth: Value =
        serde_json::from_str(&text).map_err(|e| sim_err("truth.json")(e.to_string()))?;
    let bad = || sim_err("truth.json")("tags[].epc / track[0].position missing".into());
    let mut out = Vec::new();
    for t in truth["tags"].as_array().ok_or_else(bad)? {
        let epc = t["epc"].as_str().ok_or_else(bad)?;
        let p = t["track"][0]["position"].as_array().ok_or_else(bad)?;
        let v: Vec<f64> = p.iter().filter_map(Value::as_f64).collect();
        let [x, y, z] = v[..] else { return Err(bad()) };
        out.push((epc.to_owned(), [x, y, z]));
    }
    Ok(out)
}

fn load_err(e: impl std::fmt::Display) -> CliError {
    CliError::Simulate(format!("calibrate all, reading back: {e}"))
}

/// The camera file against the scene's camera: K's errors and the distortion's largest pixel
/// difference over the image.
fn camera_error(scene: &Scene, path: &Path) -> Result<Value, CliError> {
    let c = CameraCalibration::load(path).map_err(load_err)?;
    let (k, t) = (c.intrinsics, scene.camera.intrinsics);
    Ok(json!({
        "fx_px": k.fx - t.fx,
        "fy_px": k.fy - t.fy,
        "cx_px": k.cx - t.cx,
        "cy_px": k.cy - t.cy,
        "distortion_worst_px": install::distortion_difference_px(
            k.distortion, &t, scene.camera.width, scene.camera.height),
        "rms_reprojection_px": c.rms_reprojection_px,
    }))
}

/// The belt file against the truth, in the belt frame the installer meant
/// ([`install::nominal_belt_frame`]; so the board's misplacement counts as error): the camera's
/// position and orientation, and where pixels of box tops (10 cm up) over the ROI land on the
/// belt against where they are (the camera file's intrinsics, as the focus task uses them).
fn belt_error(
    scene: &Scene,
    placement: &Isometry3<f64>,
    nominal: &Isometry3<f64>,
    camera_file: &Path,
    path: &Path,
) -> Result<Value, CliError> {
    let b = BeltCalibration::load(path).map_err(load_err)?;
    let c = CameraCalibration::load(camera_file).map_err(load_err)?;
    let camera = scene.state_at(0.0).world_snapshot(scene).camera;
    let (r, _) = b.plane.rt().map_err(load_err)?;
    let to_belt = nominal.inverse();
    let eye = to_belt * (camera.world_to_camera.inverse() * Point3::origin());
    let position = (Vector3::from(b.camera_in_plane_m) - eye.coords).norm();
    let true_r: Rotation3<f64> = (camera.world_to_camera * nominal)
        .rotation
        .to_rotation_matrix();
    let angle = (true_r.inverse() * r).angle().to_degrees();
    let mut worst: f64 = 0.0;
    let mut sum = 0.0;
    let mut n = 0.0;
    let h = 0.10;
    for x in [-0.3, -0.15, 0.0, 0.15, 0.3] {
        for y in [-0.3, -0.15, 0.0, 0.15, 0.3] {
            let world = Point3::new(x, y, h);
            let Some(px) = camera.project(&world) else {
                continue;
            };
            let got = pixel_to_plane(&c.intrinsics, &b.plane, [px.x, px.y], h).map_err(load_err)?;
            let want = to_belt * world;
            let e = ((got.plane_m[0] - want.x).powi(2) + (got.plane_m[1] - want.y).powi(2)).sqrt();
            worst = worst.max(e);
            sum += e;
            n += 1.0;
        }
    }
    let off = placement * nominal.inverse();
    Ok(json!({
        "camera_position_m": position,
        "camera_rotation_deg": angle,
        "box_top_on_belt_mean_m": sum / f64::max(n, 1.0),
        "box_top_on_belt_worst_m": worst,
        "board_placement_m": off.translation.vector.xy().norm(),
        "board_yaw_deg": off.rotation.angle().to_degrees(),
        "reprojection_rms_px": b.reprojection_rms_px,
    }))
}

/// The antenna file against the scene's antenna positions taken into the belt frame the
/// installer meant, per port.
fn antenna_error(scene: &Scene, nominal: &Isometry3<f64>, path: &Path) -> Result<Value, CliError> {
    let f = AntennaFile::load(path).map_err(load_err)?;
    let mut ports = serde_json::Map::new();
    for a in &scene.reader.antennas {
        let Some(e) = f.get(a.port) else { continue };
        let truth = nominal.inverse() * Point3::from(a.position_m);
        let d = Vector3::from(e.position_m) - truth.coords;
        ports.insert(
            a.port.to_string(),
            json!({ "error_m": d.norm(), "dx_dy_dz_m": [d.x, d.y, d.z] }),
        );
    }
    Ok(Value::Object(ports))
}

/// The offset table against the offsets the simulator applies, mod π, per port: median and
/// worst over the channels.
fn offset_error(scene: &Scene, path: &Path) -> Result<Value, CliError> {
    let t = PhaseOffsetTable::load(path).map_err(load_err)?;
    let mut ports = serde_json::Map::new();
    for a in &scene.reader.antennas {
        let mut errs: Vec<f64> = t
            .entries()
            .filter(|e| e.antenna == a.port)
            .map(|e| {
                install::mod_pi_distance(
                    e.offset_rad,
                    install::true_phase_offset_rad(a.tau_ns, a.c_rad, e.frequency_hz),
                )
            })
            .collect();
        errs.sort_by(f64::total_cmp);
        let median = errs.get(errs.len() / 2).copied().unwrap_or(f64::NAN);
        ports.insert(
            a.port.to_string(),
            json!({
                "channels": errs.len(),
                "median_rad": median,
                "worst_rad": errs.last().copied().unwrap_or(f64::NAN),
            }),
        );
    }
    Ok(Value::Object(ports))
}

/// Writes `path`: the tape distances from the four belt marks to each antenna of `scene`, as
/// an installer with the tape of [`install::tape_distances`] (seeded by `seed`) would measure
/// them in the belt frame of the board laid at `placement`, in the input format of
/// `tagsight calibrate antennas`. `made_by` opens the header's provenance line.
///
/// # Errors
/// [`CliError`] when the file cannot be written.
pub fn write_antenna_measurements(
    scene: &Scene,
    placement: &Isometry3<f64>,
    seed: u64,
    made_by: &str,
    meas_path: &Path,
) -> Result<(), CliError> {
    let mut tape = install::rng(seed, Stream::Tape);
    let mut meas = comment_block(&[
        "Tape-measured distances from four marks on the belt (belt frame, z = 0) to each antenna's casing centre".into(),
        "(thesis Sec. 3.4.3, Eq. 3.36), the input of `tagsight calibrate antennas`.".into(),
        EXAMPLE_NOTE.into(),
        made_by.to_owned(),
        "tape session (src/sim/install.rs tape_distances): each".into(),
        format!("distance is the true one plus a Gaussian error of mean |e| = {:.2} cm (the thesis' manual-measurement", install::TAPE_MEAN_ABS_ERROR_M * 100.0),
        "error, Sec. 3.5.3 Fig. 3.15: 0.764 cm x 2.54), read to the millimetre; the marks lie in the frame of".into(),
        "belt_plane.toml (the board as laid: z points down into the belt). near_m is the installer's rough guess".into(),
        "(about 1.5 m above the belt, z < 0 in this frame) that picks the side of the belt the antenna is on.".into(),
    ]);
    meas.push_str("format = \"tagsight-antenna-measurements\"\nversion = 1\nexample = true\nframe = \"belt\"\n");
    for ant in &scene.reader.antennas {
        let d = install::tape_distances(
            &Point3::from(ant.position_m),
            &install::TAPE_MARKS_M,
            placement,
            &mut tape,
        );
        meas.push_str(&format!(
            "\n[[antenna]]\nport = {}\nnear_m = [0.0, 0.0, -1.5]\nmeasurements = [\n",
            ant.port
        ));
        for (m, d) in install::TAPE_MARKS_M.iter().zip(&d) {
            meas.push_str(&format!(
                "  {{ corner = [{:.2}, {:.2}, {:.2}], distance_m = {d:.3} }},\n",
                m[0], m[1], m[2]
            ));
        }
        meas.push_str("]\n");
    }
    std::fs::write(meas_path, meas).map_err(io_err(meas_path))?;
    Ok(())
}
