//! Randomised conveyor scenes (issue 12 item 3): one gantry per seed, drawn from a written
//! distribution, so that RF-Focus is judged on installations it was not tuned on. The shipped
//! conveyor scene (`config/scenes/conveyor.toml`) is the base: its reader (the same R420, ports
//! and cables, hence the same hardware phase τ, c per port), camera, belt geometry, desk and
//! box model stay; what an integrator's site would change is drawn. No thesis equation is
//! computed here.
//!
//! # The distribution (every range assumed unless it cites the issue or the thesis)
//! Each quantity is drawn independently from the seed's own generator (ChaCha8, [`draw`]):
//! - **Belt speed** U[0.10, 0.50] m/s (issue 12: 0.1-0.5 m/s; the thesis' train 0.18 m/s).
//! - **Antenna layout**: along the belt or across it, even odds (issue 12); the pair's centre
//!   U[−0.10, 0.10] m off the ROI centre on each axis (a gantry is not mounted to the
//!   centimetre); height above the belt U[1.2, 2.2] m, spacing U[0.20, 0.50] m (issue 12);
//!   both looking straight down, as the thesis mounts them (Sec. 3.5.4).
//! - **Lanes**: two or three, even odds, each centred U[−0.18, 0.18] m across the 0.5 m belt,
//!   redrawn until lanes are ≥ 0.12 m apart (8 cm boxes with a gap); nothing makes them
//!   mirror images about the antenna baseline (the thesis' setup could not tell such lanes
//!   apart; issue 12).
//! - **Spawns**: box gaps U[0.5, 2.5] s one after another, each box on a lane drawn at random
//!   among those whose last box is ≥ 0.30 m down the belt (20 cm boxes, 10 cm gap); the first
//!   box at U[0, 1.5] s. Boxes keep spawning until the session's end less the time the belt
//!   takes to carry one to the ROI, at most [`super::scenes::MAX_BOXES`].
//! - **ROI**: a square of side U[0.40, 0.80] m about the ROI centre (the thesis' 63 cm is
//!   inside the range; 0.80 m is about the camera view's short side at 1.8 m).
//! - **False-positive tags**: U{8..16}; each one of four kinds with even odds: static in the
//!   staging area (|y| 0.78-0.95 m, outside the camera view), in a walking person's hand
//!   (outside the view, |y| 0.85-1.0 m), on the neighbouring loop conveyor (outside the view),
//!   or carried by hand **inside the camera view but outside the ROI** (a walk along the belt
//!   at |y| between the ROI's edge + 5 cm and 0.52 m, 0.3-1.0 m/s, 0.15-0.45 m above the belt:
//!   the hardest kind, since the camera sees objects move near it).
//! - **Reflectivity**: the desk as a planar reflector of amplitude U[0, 0.5] and phase
//!   U[0, 2π) (the base scene's desk has none); zero to three point reflectors (a metal
//!   frame, a cabinet, a person standing) at U[−1.5, 1.5] × U[−1.5, 1.5] × U[0, 2.5] m,
//!   excluding 0.4 m around the antennas' axis over the ROI, amplitude U[0.05, 0.4], phase
//!   U[0, 2π) (thesis Sec. 3.2's μ_W, φ_W). The belt's own reflectivity is not modelled (the
//!   scene has no RF model of the belt; said so in docs/RESULTS.md).
//! - **Room**: the base scene's room clutter (40 diffuse scatterers in a 6 × 5 m room,
//!   `src/sim/clutter.rs`) with its ceiling raised to 10 cm above the antennas when they hang
//!   higher, a room of its own per seed, and `μ_max` U[0.45, 0.85]: rooms from quieter to
//!   richer than the reference (the reference aperture's median residual 0.16–0.39 rad
//!   across that range, real data 0.344; issue 12 item 9). Drawn last, so that every other
//!   draw of a seed is what it was before rooms were added.
//!
//! # Training and held-out seeds
//! Seeds below [`HELD_OUT_FIRST_SEED`] are training seeds: parameters and thresholds are
//! chosen on them only. Seeds from it on are held out; nothing may be tuned on them. The
//! named variants of [`NamedVariant`] are held out too: each is the shipped scene with one
//! change the issue names, and no parameter was chosen on any of them.

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::scenes::{
    box_epc, extra_false_positive, false_positive_epc, VariantError, MAX_BOXES, MAX_FALSE_POSITIVES,
};
use crate::sim::scene::{
    BeltPlacement, FalsePositiveTag, Object, Reflector, Roi, Scene, TagKind, TagPath, TagSpec,
};
use crate::sim::world::Texture;

/// The first held-out seed; seeds below it are for training.
pub const HELD_OUT_FIRST_SEED: u64 = 1_000_000;

/// Which side of the split a seed is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Parameters and thresholds may be chosen on it.
    Train,
    /// Reported only.
    HeldOut,
}

/// The split of `seed`.
pub fn split_of(seed: u64) -> Split {
    if seed < HELD_OUT_FIRST_SEED {
        Split::Train
    } else {
        Split::HeldOut
    }
}

/// How the antennas are laid out relative to the belt.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AntennaLayout {
    /// Baseline along the direction of travel (the thesis' setup).
    Along,
    /// Baseline across the belt.
    Across,
}

/// The kinds of false-positive tag a draw places.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FalsePositiveKind {
    /// Static in the staging area, out of view.
    Staging,
    /// In a walking person's hand, out of view.
    Walking,
    /// On the neighbouring loop conveyor, out of view.
    Loop,
    /// Carried along the belt inside the camera view, outside the ROI.
    InViewOutsideRoi,
}

/// What one seed drew: written beside each session's results, so that a figure can be read
/// against the conditions it came from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FamilyDraw {
    /// The seed.
    pub seed: u64,
    /// Its side of the split.
    pub split: Split,
    /// Belt speed, m/s.
    pub belt_speed_mps: f64,
    /// Antenna layout.
    pub antenna_layout: AntennaLayout,
    /// Antennas' height above the belt, metres.
    pub antenna_height_m: f64,
    /// Distance between the two antennas, metres.
    pub antenna_spacing_m: f64,
    /// The pair's centre, world x and y, metres.
    pub antenna_centre_m: [f64; 2],
    /// Lane offsets, metres.
    pub lanes_m: Vec<f64>,
    /// Boxes spawned.
    pub boxes: usize,
    /// The ROI's side, metres.
    pub roi_side_m: f64,
    /// False-positive tags by kind.
    pub false_positive_kinds: Vec<FalsePositiveKind>,
    /// The desk's reflection amplitude.
    pub desk_mu: f64,
    /// Point reflectors placed.
    pub reflectors: usize,
    /// The room clutter's largest scatterer amplitude (0 when the base has no room).
    pub room_mu_max: f64,
}

/// A variant of the shipped scene named in issue 12, each with one change, held out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum NamedVariant {
    /// The antennas' baseline across the belt instead of along it.
    AntennasAcross,
    /// Boxes spawned 0.75 s apart instead of 1.5 s.
    Spawn075,
    /// An ROI as large as the camera view.
    RoiFullView,
    /// The thesis' own experiment (Sec. 3.5.4) on the shipped gantry: one tagged object on a
    /// circular track inside the ROI at 18 cm/s, the belt (the desk) still, the ten
    /// false-positive tags moved at random outside the ROI in the reading zone; a seed draws
    /// the starting point ("30 times at different starting points") and the tags' paths.
    ThesisSetup,
}

impl NamedVariant {
    /// All of them.
    pub const ALL: [NamedVariant; 4] = [
        NamedVariant::AntennasAcross,
        NamedVariant::Spawn075,
        NamedVariant::RoiFullView,
        NamedVariant::ThesisSetup,
    ];

    /// Its name in tables and directories.
    pub fn name(self) -> &'static str {
        match self {
            NamedVariant::AntennasAcross => "antennas-across",
            NamedVariant::Spawn075 => "spawn-0.75s",
            NamedVariant::RoiFullView => "roi-full-view",
            NamedVariant::ThesisSetup => "thesis-setup",
        }
    }
}

/// Smallest distance between two lanes, metres (8 cm boxes and a 4 cm gap).
pub const MIN_LANE_GAP_M: f64 = 0.12;
/// Smallest distance between two boxes of one lane, along the belt, metres (20 cm boxes and
/// a 10 cm gap).
pub const MIN_BOX_GAP_M: f64 = 0.30;
/// Half the camera view's short side at the belt, metres (1.08 m at 1.8 m: the conveyor
/// scene's `fx` = 800 px over 480 rows), less 2 cm.
pub const VIEW_HALF_SHORT_M: f64 = 0.52;

fn uniform(r: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * r.gen::<f64>()
}

/// The generator of `seed` (its own stream: drawing more of one quantity never changes the
/// next seed's scene).
fn rng_of(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_FA11_1C0A_57E5)
}

/// Lane offsets: `n` values in ±0.18 m, at least [`MIN_LANE_GAP_M`] apart, sorted.
fn draw_lanes(r: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    for _ in 0..1000 {
        let mut lanes: Vec<f64> = (0..n).map(|_| uniform(r, -0.18, 0.18)).collect();
        lanes.sort_by(f64::total_cmp);
        if lanes.windows(2).all(|w| w[1] - w[0] >= MIN_LANE_GAP_M) {
            return lanes;
        }
    }
    // Unreachable in practice (three lanes fit with room to spare); evenly spread if it were.
    (0..n)
        .map(|i| -0.18 + 0.36 * i as f64 / (n.max(2) - 1) as f64)
        .collect()
}

/// Spawn times and lanes of the boxes: gaps U[0.5, 2.5] s, each box on a random lane that is
/// free ([`MIN_BOX_GAP_M`] behind its last box at `speed`).
fn draw_spawns(
    r: &mut ChaCha8Rng,
    lanes: &[f64],
    speed: f64,
    last_spawn_s: f64,
) -> Vec<BeltPlacement> {
    let min_lane_s = MIN_BOX_GAP_M / speed;
    let mut last_on_lane = vec![f64::NEG_INFINITY; lanes.len()];
    let mut out = Vec::new();
    let mut t = uniform(r, 0.0, 1.5);
    while t <= last_spawn_s && out.len() < MAX_BOXES {
        let free: Vec<usize> = (0..lanes.len())
            .filter(|&i| t - last_on_lane[i] >= min_lane_s)
            .collect();
        if let Some(&lane) = free.get(r.gen_range(0..free.len().max(1))) {
            last_on_lane[lane] = t;
            out.push(BeltPlacement {
                spawn_s: t,
                lane_m: lanes[lane],
            });
        }
        t += uniform(r, 0.5, 2.5);
    }
    out
}

/// A false-positive tag of `kind`, number `i` (1-based), with its EPC.
fn false_positive_of(
    r: &mut ChaCha8Rng,
    kind: FalsePositiveKind,
    i: usize,
    roi_half_m: f64,
) -> FalsePositiveTag {
    let epc = false_positive_epc(i);
    // The three out-of-view kinds are those of the shipped scene's variants, at drawn places.
    let like = |n: usize| FalsePositiveTag {
        epc: epc.clone(),
        ..extra_false_positive(n)
    };
    match kind {
        FalsePositiveKind::Staging => {
            let mut t = like(3 * r.gen_range(4..40) + 2);
            t.position_m = Some([uniform(r, -0.7, 0.7), uniform(r, 0.78, 0.95) * side(r), 0.0]);
            t
        }
        FalsePositiveKind::Walking => {
            let y = uniform(r, 0.85, 1.0) * side(r);
            let z = uniform(r, 0.25, 0.35);
            let mut t = like(3 * r.gen_range(4..40));
            if let Some(p) = &mut t.path {
                p.waypoints_m = vec![[-1.2, y, z], [1.2, y, z]];
                p.start_distance_m = uniform(r, 0.0, 2.4);
            }
            t
        }
        FalsePositiveKind::Loop => {
            let mut t = like(3 * r.gen_range(4..40) + 1);
            if let Some(p) = &mut t.path {
                p.start_distance_m = uniform(r, 0.0, 5.2);
            }
            t
        }
        FalsePositiveKind::InViewOutsideRoi => {
            let lo = (roi_half_m + 0.05).min(VIEW_HALF_SHORT_M - 0.01);
            let y = uniform(r, lo, VIEW_HALF_SHORT_M) * side(r);
            let z = uniform(r, 0.15, 0.45);
            FalsePositiveTag {
                epc,
                kind: TagKind::H47,
                position_m: None,
                path: Some(TagPath {
                    waypoints_m: vec![[-1.2, y, z], [1.2, y, z]],
                    speed_mps: uniform(r, 0.3, 1.0),
                    looping: true,
                    start_distance_m: uniform(r, 0.0, 2.4),
                }),
                dipole_axis: [1.0, 0.0, 0.0],
                normal: [0.0, 0.0, 1.0],
            }
        }
    }
}

/// +1 or −1, even odds.
fn side(r: &mut ChaCha8Rng) -> f64 {
    if r.gen::<bool>() {
        1.0
    } else {
        -1.0
    }
}

/// The antennas' positions for a layout: the pair centred at `centre` (x, y), `height` above
/// the belt, `spacing` apart along x (along the belt) or y (across it).
pub fn antenna_positions(
    layout: AntennaLayout,
    centre: [f64; 2],
    height: f64,
    spacing: f64,
) -> [[f64; 3]; 2] {
    let h = spacing / 2.0;
    let (dx, dy) = match layout {
        AntennaLayout::Along => (h, 0.0),
        AntennaLayout::Across => (0.0, h),
    };
    [
        [centre[0] - dx, centre[1] - dy, height],
        [centre[0] + dx, centre[1] + dy, height],
    ]
}

/// Box `id` made from `template` (the base scene's first box): its size and tag placement,
/// its own EPC and texture seed.
fn box_from(template: &Object, id: usize, place: BeltPlacement) -> Object {
    let mut o = template.clone();
    o.id = u32::try_from(id).unwrap_or(u32::MAX);
    o.belt = Some(place);
    if let Texture::Pattern { seed, .. } = &mut o.texture {
        *seed = 100 + id as u64;
    }
    o.tags = template
        .tags
        .first()
        .map(|t| TagSpec {
            epc: box_epc(id),
            ..t.clone()
        })
        .into_iter()
        .collect();
    o
}

/// The scene of `seed` drawn from the family about `base` (the conveyor scene), `duration_s`
/// long, and what was drawn. The module docs give the distribution.
///
/// # Errors
/// [`VariantError::Base`] for a base without a belt, two antennas or a tagged belt box;
/// [`VariantError::Invalid`] if the drawn scene does not validate.
pub fn draw(base: &Scene, seed: u64, duration_s: f64) -> Result<(Scene, FamilyDraw), VariantError> {
    let base_err = |why: &str| VariantError::Base {
        scene: base.name.clone(),
        why: why.to_owned(),
    };
    let belt = base
        .world
        .belt
        .as_ref()
        .ok_or_else(|| base_err("no belt"))?;
    let template = base
        .objects
        .iter()
        .find(|o| o.belt.is_some() && !o.tags.is_empty())
        .cloned()
        .ok_or_else(|| base_err("no belt object with a tag to copy"))?;
    if base.reader.antennas.len() != 2 {
        return Err(base_err("the family needs exactly two antennas"));
    }
    let belt_z = belt.origin_m[2];
    // Distance from the belt's start to the ROI centre (the world origin).
    let to_roi_m = (belt.origin_m[0].powi(2) + belt.origin_m[1].powi(2)).sqrt();
    let mut r = rng_of(seed);

    let speed = uniform(&mut r, 0.10, 0.50);
    let layout = if r.gen::<bool>() {
        AntennaLayout::Along
    } else {
        AntennaLayout::Across
    };
    let centre = [uniform(&mut r, -0.10, 0.10), uniform(&mut r, -0.10, 0.10)];
    let height = uniform(&mut r, 1.2, 2.2);
    let spacing = uniform(&mut r, 0.20, 0.50);
    let n_lanes = if r.gen::<bool>() { 2 } else { 3 };
    let lanes = draw_lanes(&mut r, n_lanes);
    let spawns = draw_spawns(&mut r, &lanes, speed, duration_s - to_roi_m / speed);
    let roi_side = uniform(&mut r, 0.40, 0.80);
    let n_fp = r.gen_range(8..=16usize).min(MAX_FALSE_POSITIVES);
    let kinds: Vec<FalsePositiveKind> = (0..n_fp)
        .map(|_| match r.gen_range(0..4) {
            0 => FalsePositiveKind::Staging,
            1 => FalsePositiveKind::Walking,
            2 => FalsePositiveKind::Loop,
            _ => FalsePositiveKind::InViewOutsideRoi,
        })
        .collect();
    let desk_mu = uniform(&mut r, 0.0, 0.5);
    let desk_phi = uniform(&mut r, 0.0, std::f64::consts::TAU);
    let n_reflectors = r.gen_range(0..=3usize);

    let mut s = base.clone();
    s.name = format!("{}-family", base.name);
    s.seed = seed;
    s.duration_s = duration_s;
    if let Some(b) = &mut s.world.belt {
        b.speed_mps = speed;
    }
    for (a, p) in s.reader.antennas.iter_mut().zip(antenna_positions(
        layout,
        centre,
        belt_z + height,
        spacing,
    )) {
        a.position_m = p;
        a.boresight = [0.0, 0.0, -1.0];
    }
    s.objects = spawns
        .iter()
        .enumerate()
        .map(|(i, p)| box_from(&template, i + 1, p.clone()))
        .collect();
    s.false_positive_tags = kinds
        .iter()
        .enumerate()
        .map(|(i, k)| false_positive_of(&mut r, *k, i + 1, roi_side / 2.0))
        .collect();
    if let Some(desk) = s.world.walls.first_mut() {
        desk.mu = Some(desk_mu);
        desk.phi_rad = Some(desk_phi);
    }
    let mut reflectors = Vec::new();
    while reflectors.len() < n_reflectors {
        let p = [
            uniform(&mut r, -1.5, 1.5),
            uniform(&mut r, -1.5, 1.5),
            uniform(&mut r, 0.0, 2.5),
        ];
        // Not in the beam column over the ROI (nothing stands between the antennas and it).
        if p[0].hypot(p[1]) < 0.4 {
            continue;
        }
        reflectors.push(Reflector {
            position_m: p,
            mu: uniform(&mut r, 0.05, 0.4),
            phi_rad: uniform(&mut r, 0.0, std::f64::consts::TAU),
        });
    }
    s.reflectors.extend(reflectors);
    let room_mu_max = uniform(&mut r, 0.45, 0.85);
    let antenna_top = s
        .reader
        .antennas
        .iter()
        .map(|a| a.position_m[2])
        .fold(f64::NEG_INFINITY, f64::max);
    let room_mu_max = match &mut s.clutter {
        Some(c) => {
            c.mu_max = room_mu_max;
            c.seed = None; // a room of its own per seed
            c.room_max_m[2] = c.room_max_m[2].max(antenna_top + 0.1);
            room_mu_max
        }
        None => 0.0,
    };
    s.roi = Some(Roi {
        center_m: Some([0.0, 0.0]),
        size_m: Some([roi_side, roi_side]),
        polygon_m: None,
    });
    let drawn = FamilyDraw {
        seed,
        split: split_of(seed),
        belt_speed_mps: speed,
        antenna_layout: layout,
        antenna_height_m: height,
        antenna_spacing_m: spacing,
        antenna_centre_m: centre,
        lanes_m: lanes,
        boxes: s.objects.len(),
        roi_side_m: roi_side,
        false_positive_kinds: kinds,
        desk_mu,
        reflectors: n_reflectors,
        room_mu_max,
    };
    let problems = s.validate();
    if problems.is_empty() {
        Ok((s, drawn))
    } else {
        Err(VariantError::Invalid {
            variant: format!("family seed {seed}"),
            problems,
        })
    }
}

/// The shipped scene `base` with the one change of `variant`, `duration_s` long, seed `seed`.
///
/// # Errors
/// As [`draw`].
pub fn named_variant(
    base: &Scene,
    variant: NamedVariant,
    seed: u64,
    duration_s: f64,
) -> Result<Scene, VariantError> {
    let mut s = base.clone();
    s.name = format!("{}-{}", base.name, variant.name());
    s.seed = seed;
    s.duration_s = duration_s;
    match variant {
        NamedVariant::AntennasAcross => {
            let belt_z = base.world.belt.as_ref().map_or(0.0, |b| b.origin_m[2]);
            let [a, b] = match base.reader.antennas.as_slice() {
                [a, b] => [a.position_m, b.position_m],
                _ => {
                    return Err(VariantError::Base {
                        scene: base.name.clone(),
                        why: "the variant needs exactly two antennas".into(),
                    })
                }
            };
            let spacing = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            let centre = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
            let height = (a[2] + b[2]) / 2.0 - belt_z;
            for (ant, p) in s.reader.antennas.iter_mut().zip(antenna_positions(
                AntennaLayout::Across,
                centre,
                belt_z + height,
                spacing,
            )) {
                ant.position_m = p;
            }
        }
        NamedVariant::Spawn075 => {
            for (i, o) in s.objects.iter_mut().enumerate() {
                if let Some(b) = &mut o.belt {
                    b.spawn_s = 0.75 * i as f64;
                }
            }
        }
        NamedVariant::RoiFullView => {
            s.roi = Some(Roi {
                center_m: Some([0.0, 0.0]),
                size_m: Some([2.0 * VIEW_HALF_SHORT_M * 4.0 / 3.0, 2.0 * VIEW_HALF_SHORT_M]),
                polygon_m: None,
            });
        }
        NamedVariant::ThesisSetup => thesis_setup(&mut s, seed)?,
    }
    let problems = s.validate();
    if problems.is_empty() {
        Ok(s)
    } else {
        Err(VariantError::Invalid {
            variant: variant.name().to_owned(),
            problems,
        })
    }
}

/// The track's radius in [`NamedVariant::ThesisSetup`], m. Assumed from Sec. 3.5.4: "3 laps"
/// in "about 30 seconds" at "about 18cm/s" is a circumference of about 1.8 m (radius 0.29 m),
/// and the track lies inside the 63 × 63 cm ROI; 0.25 m keeps the object's centre 6.5 cm
/// inside the ROI's edges (3.4 laps in 30 s).
pub const THESIS_TRACK_RADIUS_M: f64 = 0.25;

/// The object's speed along the track, m/s (Sec. 3.5.4: "about 18cm/s").
pub const THESIS_TRACK_SPEED_MPS: f64 = 0.18;

/// How far from the ROI's centre the false-positive tags of [`NamedVariant::ThesisSetup`]
/// move, m: from outside the ROI's corners (0.45 m for the 63 cm ROI) with a chord of 60° or
/// less staying 0.52 m away, to 1.0 m, inside the reading zone of antennas 1.8 m up (assumed:
/// the thesis says only "outside the ROI but in the RFID reading zone").
pub const THESIS_FALSE_POSITIVE_RADIUS_M: [f64; 2] = [0.6, 1.0];

/// [`NamedVariant::ThesisSetup`] applied to `s` (the shipped conveyor scene).
fn thesis_setup(s: &mut Scene, seed: u64) -> Result<(), VariantError> {
    let base_err = |why: &str| VariantError::Base {
        scene: s.name.clone(),
        why: why.to_owned(),
    };
    let Some(template) = s
        .objects
        .iter()
        .find(|o| o.belt.is_some() && !o.tags.is_empty())
        .cloned()
    else {
        return Err(base_err("the thesis setup needs a tagged belt box"));
    };
    let Some(belt) = s.world.belt.as_mut() else {
        return Err(base_err("the thesis setup needs a belt (the desk)"));
    };
    belt.speed_mps = 0.0;
    let desk_z = belt.origin_m[2];
    let centre = s.roi.as_ref().map_or([0.0, 0.0], |r| r.centroid());
    // Streams of their own, so that the start and each tag's path are independent draws.
    let mut r = rng_of(seed.wrapping_add(0x7E5E_5E70));
    let mut train = template;
    train.id = 0;
    train.belt = None;
    train.track = Some(crate::sim::scene::TrackPlacement {
        centre_m: [centre[0], centre[1], desk_z],
        radius_m: THESIS_TRACK_RADIUS_M,
        speed_mps: THESIS_TRACK_SPEED_MPS,
        start_deg: uniform(&mut r, 0.0, 360.0),
    });
    s.objects.retain(|o| o.belt.is_none());
    s.objects.insert(0, train);
    let [r_lo, r_hi] = THESIS_FALSE_POSITIVE_RADIUS_M;
    for t in &mut s.false_positive_tags {
        // Four waypoints 20-60° apart about the ROI's centre, walked to and fro.
        let mut angle = uniform(&mut r, 0.0, std::f64::consts::TAU);
        let mut pts = Vec::with_capacity(6);
        for _ in 0..4 {
            let rad = uniform(&mut r, r_lo, r_hi);
            let z = desk_z + uniform(&mut r, 0.0, 0.4);
            pts.push([
                centre[0] + rad * angle.cos(),
                centre[1] + rad * angle.sin(),
                z,
            ]);
            angle += uniform(&mut r, 20f64.to_radians(), 60f64.to_radians());
        }
        let back: Vec<[f64; 3]> = pts[1..3].iter().rev().copied().collect();
        pts.extend(back);
        t.position_m = None;
        t.path = Some(TagPath {
            waypoints_m: pts,
            speed_mps: uniform(&mut r, 0.1, 0.5),
            looping: true,
            start_distance_m: uniform(&mut r, 0.0, 1.0),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::scenes::epcs_unique;
    use super::*;

    fn conveyor() -> Scene {
        Scene::shipped("conveyor").unwrap()
    }

    #[test]
    fn draws_validate_and_stay_inside_the_written_ranges() {
        let base = conveyor();
        let mut layouts = [0usize; 2];
        let mut in_view_fp = 0;
        for seed in (1..=60).chain(HELD_OUT_FIRST_SEED..HELD_OUT_FIRST_SEED + 20) {
            let (s, d) = draw(&base, seed, 30.0).unwrap_or_else(|e| panic!("{seed}: {e}"));
            assert!(s.validate().is_empty());
            assert!(epcs_unique(&s), "seed {seed}");
            assert!((0.10..=0.50).contains(&d.belt_speed_mps));
            assert!((1.2..=2.2).contains(&d.antenna_height_m));
            assert!((0.20..=0.50).contains(&d.antenna_spacing_m));
            assert!((0.40..=0.80).contains(&d.roi_side_m));
            assert!((8..=16).contains(&s.false_positive_tags.len()));
            assert!(d.reflectors <= 3);
            let [a, b] = [
                s.reader.antennas[0].position_m,
                s.reader.antennas[1].position_m,
            ];
            let sep = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            assert!((sep - d.antenna_spacing_m).abs() < 1e-12);
            layouts[usize::from(d.antenna_layout == AntennaLayout::Across)] += 1;
            // Lanes apart, boxes of one lane never closer than the gap.
            assert!(d.lanes_m.windows(2).all(|w| w[1] - w[0] >= MIN_LANE_GAP_M));
            for lane in &d.lanes_m {
                let mut t: Vec<f64> = s
                    .objects
                    .iter()
                    .filter_map(|o| {
                        o.belt
                            .as_ref()
                            .filter(|b| b.lane_m == *lane)
                            .map(|b| b.spawn_s)
                    })
                    .collect();
                t.sort_by(f64::total_cmp);
                assert!(t
                    .windows(2)
                    .all(|w| (w[1] - w[0]) * d.belt_speed_mps >= MIN_BOX_GAP_M - 1e-9));
            }
            assert!(!s.objects.is_empty(), "seed {seed}: no box");
            in_view_fp += d
                .false_positive_kinds
                .iter()
                .filter(|k| **k == FalsePositiveKind::InViewOutsideRoi)
                .count();
            assert_eq!(
                split_of(seed) == Split::HeldOut,
                seed >= HELD_OUT_FIRST_SEED
            );
        }
        // Both layouts and the hard false-positive kind occur.
        assert!(layouts[0] > 10 && layouts[1] > 10, "{layouts:?}");
        assert!(in_view_fp > 20, "{in_view_fp}");
    }

    #[test]
    fn a_seed_always_draws_the_same_scene_and_another_seed_another() {
        let base = conveyor();
        let (a, _) = draw(&base, 5, 20.0).unwrap();
        let (b, _) = draw(&base, 5, 20.0).unwrap();
        let (c, _) = draw(&base, 6, 20.0).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn in_view_false_positives_are_outside_the_roi_and_inside_the_view() {
        let base = conveyor();
        for seed in 1..=40 {
            let (s, d) = draw(&base, seed, 20.0).unwrap();
            for (t, k) in s.false_positive_tags.iter().zip(&d.false_positive_kinds) {
                if *k == FalsePositiveKind::InViewOutsideRoi {
                    let y = t.path.as_ref().unwrap().waypoints_m[0][1].abs();
                    assert!(y > d.roi_side_m / 2.0 && y <= VIEW_HALF_SHORT_M, "{y}");
                }
            }
        }
    }

    #[test]
    fn named_variants_change_only_what_they_name() {
        let base = conveyor();
        let across = named_variant(&base, NamedVariant::AntennasAcross, 1, 30.0).unwrap();
        let [a, b] = [
            across.reader.antennas[0].position_m,
            across.reader.antennas[1].position_m,
        ];
        // The shipped pair is 35 cm apart along x at 1.8 m: now 35 cm apart along y.
        assert!((a[0] - b[0]).abs() < 1e-12 && ((b[1] - a[1]) - 0.35).abs() < 1e-12);
        assert!((a[2] - 1.8).abs() < 1e-12);
        assert_eq!(across.objects, base.objects);
        let spawn = named_variant(&base, NamedVariant::Spawn075, 1, 30.0).unwrap();
        let t: Vec<f64> = spawn
            .objects
            .iter()
            .map(|o| o.belt.as_ref().unwrap().spawn_s)
            .collect();
        assert_eq!(t, vec![0.0, 0.75, 1.5, 2.25, 3.0]);
        assert_eq!(spawn.reader, base.reader);
        let roi = named_variant(&base, NamedVariant::RoiFullView, 1, 30.0).unwrap();
        assert!(roi.roi.unwrap().size_m.unwrap()[1] > 1.0);
    }

    #[test]
    fn the_thesis_setup_circles_one_object_inside_the_roi_with_tags_moving_outside_it() {
        let base = conveyor();
        let a = named_variant(&base, NamedVariant::ThesisSetup, 1, 30.0).unwrap();
        let b = named_variant(&base, NamedVariant::ThesisSetup, 2, 30.0).unwrap();
        assert_eq!(a.objects.iter().filter(|o| o.track.is_some()).count(), 1);
        assert!(a.objects.iter().all(|o| o.belt.is_none()));
        assert_eq!(a.world.belt.as_ref().unwrap().speed_mps, 0.0);
        assert_eq!(a.reader, base.reader);
        let start = |s: &Scene| s.objects[0].track.as_ref().unwrap().start_deg;
        assert_ne!(start(&a), start(&b));
        // Inside the ROI the whole time, about 3.4 laps in 30 s.
        let mut travelled = 0.0;
        let mut last: Option<nalgebra::Vector3<f64>> = None;
        for k in 0..=300 {
            let st = a.state_at(f64::from(k) * 0.1);
            let o = &st.objects[0];
            assert!(o.present && o.in_roi, "t = {}", st.t_s);
            let p = o.pose.translation.vector;
            if let Some(q) = last {
                travelled += (p - q).norm();
            }
            last = Some(p);
        }
        let laps = travelled / (std::f64::consts::TAU * THESIS_TRACK_RADIUS_M);
        assert!((laps - 3.44).abs() < 0.05, "{laps}");
        // Ten false-positive tags, each moving, never nearer the ROI's centre than 0.6 m at a
        // waypoint (the validator checks that no path touches the ROI).
        assert_eq!(a.false_positive_tags.len(), base.false_positive_tags.len());
        for t in &a.false_positive_tags {
            let path = t.path.as_ref().unwrap();
            assert!(t.position_m.is_none() && path.looping);
            for w in &path.waypoints_m {
                assert!(w[0].hypot(w[1]) >= 0.6 - 1e-12, "{w:?}");
            }
        }
    }
}
