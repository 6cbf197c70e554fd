//! `tagsight simulate SCENE --out DIR`: writes a session directory from a scene
//! ([`crate::sim::session`]): `reader.pcap` (a genuine LLRP conversation between the real
//! emulator and the real client, on virtual time), `video.avi` + `frames.csv`, `truth.json`,
//! `manifest.toml`. `SCENE` is a scene file, or the name of a shipped scene (`conveyor`,
//! `cart`, `orien3d`). `--set KEY=VALUE` overrides any scene key by its dotted path;
//! `--seed` and `--duration` are shorthands for `--set seed=S` and `--set duration_s=SECS`.
//! Prints what was written as JSON on stdout.

use std::path::{Path, PathBuf};

use super::CliError;
use crate::sim::scene::Scene;

/// Arguments of `tagsight simulate`.
#[derive(Debug, Clone, clap::Args)]
pub struct SimulateArgs {
    /// A scene file, or the name of a shipped scene (conveyor, cart, orien3d).
    #[arg(value_name = "SCENE")]
    pub scene: String,
    /// The session directory to write (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The scene's random seed.
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// How long to simulate, seconds.
    #[arg(long, value_name = "SECS")]
    pub duration: Option<f64>,
    /// Override a scene key by its dotted path, e.g. world.belt.speed_mps=0.25 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Overwrite a simulated session already in DIR (a recorded one is never overwritten).
    #[arg(long)]
    pub force: bool,
    /// Instead of a session, write a camera calibration session into DIR: checkerboard views
    /// (`sim::install::CAMERA_BOARD`) held in front of the scene's camera as an installer
    /// would (poses, blur and noise drawn from the seed), PNGs for `tagsight calibrate camera`.
    #[arg(long)]
    pub camera_views: bool,
}

/// Writes the scene's camera calibration views into `args.out` (see
/// [`SimulateArgs::camera_views`]).
fn write_camera_views(
    scene: &crate::sim::scene::Scene,
    args: &SimulateArgs,
) -> Result<(), CliError> {
    use opencv::core::Vector;
    use opencv::imgcodecs;
    let err = |e: String| CliError::Simulate(e);
    std::fs::create_dir_all(&args.out).map_err(|e| err(format!("{}: {e}", args.out.display())))?;
    let camera = scene.state_at(0.0).world_snapshot(scene).camera;
    let views = crate::sim::install::camera_views(&camera, scene.noise.image_sigma_dn, scene.seed)
        .map_err(|e| err(format!("rendering the calibration views: {e}")))?;
    for (i, img) in views.iter().enumerate() {
        let path = args.out.join(format!("view_{i:02}.png"));
        let ok = imgcodecs::imwrite(&path, img, &Vector::new())
            .map_err(|e| err(format!("{}: {e}", path.display())))?;
        if !ok {
            return Err(err(format!("{}: not written", path.display())));
        }
    }
    let (cols, rows, square) = crate::sim::install::CAMERA_BOARD;
    println!(
        "{}",
        serde_json::json!({
            "dir": args.out.display().to_string(),
            "views": views.len(),
            "board": format!("{cols}x{rows}"),
            "square_mm": square * 1000.0,
        })
    );
    Ok(())
}

/// Refuses to write over a session already in `dir`: always over a recorded one (a capture
/// cannot be made again), over a simulated one unless `force`.
///
/// # Errors
/// [`CliError::Simulate`] naming the directory and what is there.
pub fn check_out_dir(dir: &Path, force: bool) -> Result<(), CliError> {
    let manifest = dir.join("manifest.toml");
    let has_session = manifest.exists()
        || crate::source::replay::PCAP_NAMES
            .iter()
            .any(|n| dir.join(n).exists());
    if !has_session {
        return Ok(());
    }
    let recorded = crate::bounded_read::read_text_capped(&manifest, 1 << 20)
        .ok()
        .and_then(|t| crate::source::replay::Manifest::parse(&manifest, &t).ok())
        .is_some_and(|m| {
            m.origin.as_deref() == Some(crate::source::replay::manifest::ORIGIN_RECORDED)
        });
    if recorded {
        return Err(CliError::Simulate(format!(
            "{}: holds a recorded session (manifest origin = \"recorded\"); it is never \
             overwritten: choose another --out, or move it away yourself",
            dir.display()
        )));
    }
    if !force {
        return Err(CliError::Simulate(format!(
            "{}: already holds a session; pass --force to overwrite it, or choose another --out",
            dir.display()
        )));
    }
    Ok(())
}

/// The `--set` assignments `args` stand for, in the order they are applied: `--seed`, then
/// `--duration`, then each `--set`.
pub fn overrides_of(args: &SimulateArgs) -> Vec<String> {
    let mut sets = Vec::new();
    if let Some(s) = args.seed {
        sets.push(format!("seed={s}"));
    }
    if let Some(d) = args.duration {
        sets.push(format!("duration_s={d}"));
    }
    sets.extend(args.set.iter().cloned());
    sets
}

/// Loads the scene named by `args` with every override applied, and returns the overrides.
///
/// # Errors
/// [`CliError::Scene`] naming the file, key and what was expected.
pub fn load_scene_and_overrides(
    args: &SimulateArgs,
) -> Result<(Scene, String, Vec<String>), CliError> {
    let sets = overrides_of(args);
    let path = Path::new(&args.scene);
    // A file wins over a shipped name only when it is a file (a session directory called
    // "conveyor" must not shadow the shipped scene).
    let scene = if path.is_file() {
        Scene::load_with_overrides(path, &sets)
    } else {
        Scene::shipped_with_overrides(&args.scene, &sets)
    };
    Ok((
        scene.map_err(|e| CliError::Scene(e.to_string()))?,
        args.scene.clone(),
        sets,
    ))
}

/// Runs `tagsight simulate`.
///
/// # Errors
/// A scene error, or what the simulation reports.
pub async fn run(args: SimulateArgs) -> Result<(), CliError> {
    let (scene, label, overrides) = load_scene_and_overrides(&args)?;
    check_out_dir(&args.out, args.force)?;
    if args.camera_views {
        return write_camera_views(&scene, &args);
    }
    let frames = (scene.duration_s * scene.camera.fps).ceil();
    eprintln!(
        "tagsight: simulating {label}: {:.1} s{}, {frames} frames of {}x{} at {} fps, into {}",
        scene.duration_s,
        if args.duration.is_none() {
            " (the scene's duration_s; --duration sets it)"
        } else {
            ""
        },
        scene.camera.width,
        scene.camera.height,
        scene.camera.fps,
        args.out.display()
    );
    let summary =
        crate::sim::session::simulate_with_overrides(scene, &label, &overrides, &args.out)
            .await
            .map_err(|e| CliError::Simulate(e.to_string()))?;
    let line = serde_json::to_string(&summary).map_err(|e| CliError::Simulate(e.to_string()))?;
    println!("{line}");
    Ok(())
}
