//! `tagsight simulate`: turns a scene into a session directory, as the hardware would have
//! produced it. The RF side is genuine LLRP: the simulated field ([`super::field::SimField`])
//! feeds the real emulator, the real client connects over loopback, and the capture holds that
//! TCP conversation stamped in virtual time. The camera side renders each frame
//! ([`super::render`]) into an MJPG AVI with `frames.csv`. Then `truth.json`, for a scene with
//! a cart its known path `poses.csv` ([`super::poses`]), and `manifest.toml`.
//!
//! Everything runs on virtual time: the driver sets the reader clock to each frame instant,
//! ticks the emulator, collects every read due, and moves on, as fast as the machine allows.
//! The camera side needs nothing from the RF side (the scene's motion is a function of time),
//! so it runs beside it on its own threads: a renderer, JPEG encoders, and a writer that puts
//! the frames back in order. Same scene and seed, same bytes (keepalives are off: they would
//! run on real time; the capture's addresses are fixed, not the ephemeral port the OS chose).

use std::net::SocketAddrV4;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::Duration;

use opencv::core::Mat;
use opencv::prelude::*;

use tokio::sync::watch;

use llrp::client::{ClientConfig, InventorySettings, PcapTap, Session};
use llrp::clock::VirtualClock;
use llrp::emulator::{self, EmulatorConfig, Region, Ticks};

use super::channel;
use super::field::{SimField, SimReader};
use super::jpeg::JpegEncoder;
use super::render::Renderer;
use super::rf_world::SceneRf;
use super::scene::{self, Scene};
use super::schedule::SearchMode;
use super::truth::Truth;
use super::video::{VideoSink, MJPG_SETTINGS};
use super::world::WorldSnapshot;
use crate::source::replay::manifest::Manifest;

/// Where a simulated capture says the client and the reader were (fixed, so the bytes do not
/// depend on the ephemeral port).
pub const CLIENT_ADDR: SocketAddrV4 =
    SocketAddrV4::new(std::net::Ipv4Addr::new(10, 0, 0, 1), 49152);
/// See [`CLIENT_ADDR`]; the reader listens on LLRP's port.
pub const READER_ADDR: SocketAddrV4 = SocketAddrV4::new(std::net::Ipv4Addr::new(10, 0, 0, 2), 5084);

/// What `simulate` wrote.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SimSummary {
    /// The session directory.
    pub dir: PathBuf,
    /// Frames rendered.
    pub frames: u64,
    /// Tag reads the client received (= reads in the capture).
    pub reads: u64,
    /// Reads per EPC (hex).
    pub reads_per_epc: std::collections::BTreeMap<String, u64>,
    /// Virtual duration, seconds.
    pub duration_s: f64,
    /// Every read the client received, in order (what a replay of the capture must return).
    #[serde(skip)]
    pub tag_reads: Vec<llrp::TagRead>,
}

/// Why a simulation failed.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The output directory could not be made or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// The emulator or client failed.
    #[error("simulated LLRP session: {0}")]
    Llrp(String),
    /// Rendering or writing the video failed.
    #[error("video: {0}")]
    Video(String),
    /// The scene asks for something the simulator cannot do.
    #[error("scene: {0}")]
    Scene(String),
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> SimError + '_ {
    move |error| SimError::Io {
        path: path.to_owned(),
        error,
    }
}

fn region(scene: &Scene) -> Result<Region, SimError> {
    Ok(match scene.reader.region {
        scene::Region::China => Region::China,
        scene::Region::Fcc => Region::Fcc,
        scene::Region::Fixed => {
            let hz = scene.reader.fixed_frequency_hz.ok_or_else(|| {
                SimError::Scene("reader.fixed_frequency_hz is required for region fixed".into())
            })?;
            Region::Fixed {
                khz: (hz / 1e3).round() as u32,
            }
        }
    })
}

/// The Impinj search mode number and the scheduler's model of it.
fn search_mode(m: scene::SearchMode) -> (u16, SearchMode) {
    match m {
        // Reader-selected: the R420 chooses; modelled as dual target (its AutoSet default).
        scene::SearchMode::ReaderSelected => (0, SearchMode::DualTarget),
        scene::SearchMode::SingleTarget => (1, SearchMode::SingleTarget),
        scene::SearchMode::DualTarget => (2, SearchMode::DualTarget),
        scene::SearchMode::SingleTargetWithSuppression => {
            (3, SearchMode::SingleTargetWithSuppression)
        }
    }
}

/// Version of the simulated world: bumped whenever the simulator's code changes what a scene
/// produces (2: the room's clutter and the per-visit phase shift, issue 12 item 9). Part of
/// [`scene_fingerprint`], so that a session simulated by an older world is never reused as if
/// it were this one's.
pub const WORLD_VERSION: u32 = 2;

/// A fingerprint of what a session of `scene` is: the world version, the crate version and
/// the whole scene (as JSON), hashed with 64-bit FNV-1a (a cache key, not a security
/// measure). Runners that reuse finished sessions write it into their `.done` marker and
/// reuse a session only when it matches ([`finished_as`]).
pub fn scene_fingerprint(scene: &Scene) -> String {
    let text = serde_json::to_string(scene).unwrap_or_default();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!(
        "tagsight {} world {WORLD_VERSION} scene {h:016x}",
        env!("CARGO_PKG_VERSION")
    )
}

/// Whether the `.done` marker `done` says its session was simulated from `scene` by this
/// world ([`scene_fingerprint`]); a missing, unreadable or different marker is `false`.
pub fn finished_as(done: &Path, scene: &Scene) -> bool {
    // A marker is one short line; anything larger (or a FIFO) is not one of ours.
    crate::bounded_read::read_text_capped(done, 4096)
        .is_ok_and(|t| t.trim() == scene_fingerprint(scene))
}

/// Simulates `scene` into `out` (created if missing). `label` is what the manifest calls the
/// scene (its name or file).
///
/// # Errors
/// [`SimError`] naming what failed.
pub async fn simulate(scene: Scene, label: &str, out: &Path) -> Result<SimSummary, SimError> {
    simulate_with_overrides(scene, label, &[], out).await
}

/// As [`simulate`], with the `--set KEY=VALUE` overrides `scene` was made with, which the
/// manifest records (format 4) beside the effective scene written as `scene.toml`.
///
/// # Errors
/// [`SimError`] naming what failed.
pub async fn simulate_with_overrides(
    scene: Scene,
    label: &str,
    overrides: &[String],
    out: &Path,
) -> Result<SimSummary, SimError> {
    std::fs::create_dir_all(out).map_err(io(out))?;
    let start_us = u64::try_from(scene.start_utc_ns / 1000)
        .map_err(|_| SimError::Scene("start_utc_ns must be after 1970".into()))?;
    let frame_times = scene.frame_times_utc_ns();
    // The camera side needs nothing from the RF side: it starts first (its first frame builds
    // the textures and the lens map) and runs beside the RF conversation.
    let cam = &scene.camera;
    let video = VideoSink::create(
        out.join("video.avi"),
        out.join("frames.csv"),
        cam.fps,
        cam.width,
        cam.height,
    )
    .map_err(|e| SimError::Video(e.to_string()))?;
    let pipeline = spawn_video_pipeline(scene.clone(), frame_times.clone(), video);
    let clock = Arc::new(VirtualClock::new(start_us));
    let (advance_tx, advance_rx) = watch::channel(start_us);
    let (done_tx, mut done_rx) = watch::channel(start_us);
    let (mode_code, sched_mode) = search_mode(scene.reader.search_mode);
    let reader = SimReader {
        tx_power_dbm: scene.reader.tx_power_dbm,
        hop_offset_us: (scene.reader.hop_offset_s.max(0.0) * 1e6) as u64,
        search_mode: sched_mode,
        report_model: channel::ReportModel::r420_notes().with_noise_scales(
            scene.noise.rf_phase_noise_scale,
            scene.noise.rf_rssi_noise_scale,
            scene.noise.rf_doppler_noise_scale,
            scene.noise.rf_pi_jump_scale,
        ),
        ..SimReader::default()
    };
    let rf = SceneRf::new(scene.clone(), &crate::antenna::run::Nec2c::default())
        .map_err(|e| SimError::Scene(e.to_string()))?;
    let field = SimField::new(rf, reader, start_us, scene.seed);
    let cfg = EmulatorConfig {
        region: region(&scene)?,
        antennas: scene
            .reader
            .antennas
            .iter()
            .map(|a| a.port)
            .max()
            .unwrap_or(1)
            .max(1),
        ticks: Ticks::Manual {
            advance: advance_rx,
            done: Arc::new(done_tx),
        },
        clock: clock.clone(),
        ..EmulatorConfig::default()
    };
    let emu = emulator::spawn("127.0.0.1:0", cfg, Box::new(field))
        .await
        .map_err(|e| SimError::Llrp(format!("emulator: {e}")))?;

    let pcap_path = out.join("reader.pcap");
    let tap = PcapTap::create(&pcap_path)
        .map_err(|e| SimError::Llrp(format!("{}: {e}", pcap_path.display())))?
        .with_clock(clock.clone())
        .with_addresses(CLIENT_ADDR, READER_ADDR);
    let mut client = ClientConfig::new(emu.addr.to_string());
    client.keepalive_interval = Duration::ZERO;
    client.inventory = InventorySettings {
        antennas: scene.reader.antennas.iter().map(|a| a.port).collect(),
        power_dbm: Some(scene.reader.tx_power_dbm),
        mode_identifier: scene.reader.mode_id,
        session: scene.reader.session,
        search_mode: Some(mode_code),
        ..InventorySettings::default()
    };
    let mut session = Session::start(&client, Some(Box::new(tap.clone())))
        .await
        .map_err(|e| SimError::Llrp(e.to_string()))?;

    let mut reads = Vec::new();
    let mut per_epc = std::collections::BTreeMap::new();
    let end_ns = scene.utc_ns_at(scene.duration_s);
    let ticks = frame_times.iter().copied().chain(std::iter::once(end_ns));
    for t_ns in ticks {
        let t_us = u64::try_from(t_ns / 1000).unwrap_or(start_us);
        clock.set(t_us);
        advance_tx.send_replace(t_us);
        while *done_rx.borrow_and_update() < t_us {
            done_rx
                .changed()
                .await
                .map_err(|_| SimError::Llrp("emulator stopped".into()))?;
        }
        let sent = emu.stats.reads_sent.load(Ordering::SeqCst) as usize;
        while reads.len() < sent {
            session
                .next_reads(&mut reads)
                .await
                .map_err(|e| SimError::Llrp(e.to_string()))?;
        }
    }
    for r in &reads {
        *per_epc.entry(r.epc.to_hex()).or_insert(0u64) += 1;
    }
    let n_reads = reads.len() as u64;
    session
        .stop()
        .await
        .map_err(|e| SimError::Llrp(e.to_string()))?;
    emu.shutdown().await;
    tap.finish()
        .map_err(|e| SimError::Llrp(format!("{}: {e}", pcap_path.display())))?;
    let frames = pipeline.finish()?;

    let truth = Truth::build(&scene, &frame_times);
    truth
        .write(out.join("truth.json"))
        .map_err(|e| SimError::Video(e.to_string()))?;
    if let Some(csv) = super::poses::cart_poses_csv(&scene) {
        let ppath = out.join(crate::source::replay::poses::POSES_CSV);
        std::fs::write(&ppath, csv).map_err(io(&ppath))?;
    }
    // Created at the scene's own start instant: same scene and seed, same bytes.
    let scene_path = out.join("scene.toml");
    let scene_text = scene.to_toml_text().map_err(SimError::Scene)?;
    std::fs::write(&scene_path, scene_text).map_err(io(&scene_path))?;
    let mut manifest = Manifest::new(Some(label.to_owned()), Some(scene.seed), scene.start_utc_ns);
    manifest.overrides = overrides.to_vec();
    manifest.bind_capture(&pcap_path).map_err(io(&pcap_path))?;
    let mpath = out.join("manifest.toml");
    std::fs::write(&mpath, manifest.to_toml()).map_err(io(&mpath))?;
    Ok(SimSummary {
        dir: out.to_owned(),
        frames,
        reads: n_reads,
        reads_per_epc: per_epc,
        duration_s: scene.duration_s,
        tag_reads: reads,
    })
}

/// The camera side of a simulation, off the async threads (STYLE.md: OpenCV on dedicated
/// threads): one thread renders every frame instant of the scene, `n` threads encode the
/// frames to JPEG (frame i on encoder i mod n), and a writer takes them back in frame order
/// into the AVI and `frames.csv`, so the video is the same bytes whatever the timing and the
/// number of encoders. Frame buffers circulate between the renderer and the encoders (a pool
/// of 2n + 2), so memory stays flat and nothing is allocated per frame.
struct VideoPipeline {
    cancel: Arc<AtomicBool>,
    renderer: Option<JoinHandle<Result<(), SimError>>>,
    encoders: Vec<JoinHandle<Result<(), SimError>>>,
    writer: Option<JoinHandle<Result<u64, SimError>>>,
}

/// Encoding threads: one per core, at most [`MAX_ENCODERS`] (on this project's 2-core machines
/// the two encoders share the cores with the renderer and the RF side).
fn encoder_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get().clamp(1, MAX_ENCODERS))
}

/// Most JPEG encoding threads a simulation starts.
const MAX_ENCODERS: usize = 4;

fn video_err(e: impl std::fmt::Display) -> SimError {
    SimError::Video(e.to_string())
}

fn spawn_video_pipeline(
    scene: Scene,
    frame_times: Vec<i64>,
    mut video: VideoSink,
) -> VideoPipeline {
    let n = encoder_threads();
    let pool = 2 * n + 2;
    let (width, height) = (scene.camera.width, scene.camera.height);
    let cancel = Arc::new(AtomicBool::new(false));
    let (free_tx, free_rx) = mpsc::channel::<Mat>();
    let mut to_encoders = Vec::with_capacity(n);
    let mut from_encoders = Vec::with_capacity(n);
    let mut encoders = Vec::with_capacity(n);
    for _ in 0..n {
        let (tx, rx) = mpsc::sync_channel::<(i64, Mat)>(1);
        let (done_tx, done_rx) = mpsc::sync_channel::<(i64, Vec<u8>)>(2);
        let free_tx = free_tx.clone();
        to_encoders.push(tx);
        from_encoders.push(done_rx);
        encoders.push(std::thread::spawn(move || {
            let mut encoder = JpegEncoder::new(width, height, MJPG_SETTINGS).map_err(video_err)?;
            for (t_ns, frame) in rx {
                let jpeg = encoder
                    .encode(frame.data_bytes().map_err(video_err)?)
                    .map_err(video_err)?
                    .to_vec();
                // The renderer may have stopped; then the buffer is simply dropped.
                let _ = free_tx.send(frame);
                if done_tx.send((t_ns, jpeg)).is_err() {
                    break; // the writer failed; it reports why
                }
            }
            Ok(())
        }));
    }
    // Only the encoders return buffers: when they are gone, the renderer is not left waiting.
    drop(free_tx);
    let stop = cancel.clone();
    let renderer = std::thread::spawn(move || {
        let mut renderer = Renderer::new();
        let mut allocated = 0;
        for (i, &t_ns) in frame_times.iter().enumerate() {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            let mut frame = match free_rx.try_recv() {
                Ok(frame) => frame,
                Err(_) if allocated < pool => {
                    allocated += 1;
                    Mat::default()
                }
                Err(_) => match free_rx.recv() {
                    Ok(frame) => frame,
                    Err(_) => break, // every encoder stopped; they report why
                },
            };
            let snapshot: WorldSnapshot = scene.state_at(scene.t_s_at(t_ns)).world_snapshot(&scene);
            renderer
                .render_into(&snapshot, &mut frame)
                .map_err(video_err)?;
            let Some(encoder) = to_encoders.get(i % n) else {
                break;
            };
            if encoder.send((t_ns, frame)).is_err() {
                break; // that encoder failed; it reports why
            }
        }
        Ok(())
    });
    let writer = std::thread::spawn(move || {
        // Frame i comes from encoder i mod n, each encoder's frames in order: reading the
        // encoders in turn gives the frames in order. The first closed channel is the end.
        'frames: for i in 0.. {
            let Some(rx) = from_encoders.get(i % n) else {
                break;
            };
            match rx.recv() {
                Ok((t_ns, jpeg)) => video.write_jpeg(&jpeg, t_ns).map_err(video_err)?,
                Err(_) => break 'frames,
            }
        }
        video.finish().map_err(video_err)
    });
    VideoPipeline {
        cancel,
        renderer: Some(renderer),
        encoders,
        writer: Some(writer),
    }
}

impl VideoPipeline {
    /// Waits for every thread; returns the frames written, or the first error (the renderer's,
    /// then the encoders', then the writer's).
    fn finish(mut self) -> Result<u64, SimError> {
        let panicked = |what: &str| SimError::Video(format!("the {what} thread panicked"));
        let rendered = self
            .renderer
            .take()
            .map_or(Ok(Ok(())), JoinHandle::join)
            .map_err(|_| panicked("renderer"))?;
        let mut encoded = Ok(());
        for e in self.encoders.drain(..) {
            let r = e.join().map_err(|_| panicked("encoder"))?;
            if encoded.is_ok() {
                encoded = r;
            }
        }
        let written = self
            .writer
            .take()
            .map_or(Ok(Ok(0)), JoinHandle::join)
            .map_err(|_| panicked("writer"))?;
        rendered?;
        encoded?;
        written
    }
}

impl Drop for VideoPipeline {
    /// A simulation that fails on the RF side stops the renderer; its threads then wind down
    /// on their own.
    fn drop(&mut self) {
        self.cancel.store(true, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_session_is_reused_only_for_the_scene_and_world_it_was_made_from() {
        let scene = Scene::shipped("conveyor").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let done = dir.path().join("s.done");
        assert!(!finished_as(&done, &scene), "no marker");
        std::fs::write(&done, b"").unwrap();
        assert!(!finished_as(&done, &scene), "an old empty marker");
        std::fs::write(&done, scene_fingerprint(&scene)).unwrap();
        assert!(finished_as(&done, &scene));
        let mut other = scene.clone();
        if let Some(c) = &mut other.clutter {
            c.mu_max = 0.5;
        }
        assert_ne!(scene_fingerprint(&scene), scene_fingerprint(&other));
        assert!(!finished_as(&done, &other), "another room");
        assert!(scene_fingerprint(&scene).contains(&format!("world {WORLD_VERSION}")));
    }
}
