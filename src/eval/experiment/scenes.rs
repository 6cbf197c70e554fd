//! The scene variants of the RF-Focus experiments (thesis Sec. 3.5.4, Fig. 3.20 and 3.22),
//! built from the conveyor scene (`config/scenes/conveyor.toml`, the default setup: K = 5
//! boxes, ten false-positive tags) by cloning its [`Scene`] and adding boxes or tags of the
//! kinds the scene file already has. No thesis equation is computed here.
//!
//! Every constant below is either taken from the conveyor scene (and says so) or marked
//! "assumed", the way the scene file marks its own.
//!
//! - **More ROI boxes** (Fig. 3.20: 5, 10, 20). The thesis simulated K tags by cutting one
//!   train's data into K segments; here K boxes really ride the belt. Same boxes as the
//!   scene's (20 × 8 × 10 cm cars, an H47 on the top, 5 cm above the centre), spawned more
//!   often and on more lanes ([`box_placements`]): 10 boxes every 0.75 s on the scene's two
//!   lanes (±0.12 m), 20 every 0.5 s on three (−0.16, 0, +0.16 m: assumed, 8 cm gaps on the
//!   0.5 m belt); a lane's boxes stay at least 1.5 s (27 cm) apart.
//! - **More false-positive tags** (Fig. 3.22: 10, 20, 30). The thesis: "we randomly move part
//!   of these tags". The scene's ten are four in a staging area, three in a walking person's
//!   hand and three on a neighbouring loop conveyor; the extra tags cycle through those three
//!   kinds (staging, person, loop), at positions and path offsets spread as below (assumed),
//!   all outside the camera view (|y| > 0.54 m) like the scene's.
//! - **Starting points** (Sec. 3.5.4: "We repeat the experiment 30 times at different starting
//!   points of the toy train"). A seed sets the scene's `seed` (every RF and image noise draw,
//!   the Gen2 slot draws) and delays every box's spawn by `frac((seed − 1) φ) × 1.5 s` (φ the
//!   golden ratio; assumed: spreads the boxes' positions at the frame instants over one
//!   spawn interval). Seed 1 is the shipped scene unchanged.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use crate::sim::scene::{
    BeltPlacement, FalsePositiveTag, Object, Problem, Scene, TagKind, TagPath, TagSpec,
};
use crate::sim::world::Texture;

/// The conveyor scene's spawn interval, seconds (boxes 1.5 s apart on alternating lanes):
/// the closest two boxes of one lane ever come in a variant (27 cm at 0.18 m/s, 20 cm cars).
pub const MIN_LANE_SPACING_S: f64 = 1.5;
/// Largest delay of the spawns a seed applies, seconds: the scene's spawn interval.
pub const MAX_START_OFFSET_S: f64 = 1.5;
/// EPC prefix of the ROI boxes' tags (the scene's `E28011700000020A...`).
pub const BOX_EPC_PREFIX: &str = "E28011700000020A";
/// EPC prefix of the false-positive tags (the scene's `E28011700000020B...`).
pub const FALSE_POSITIVE_EPC_PREFIX: &str = "E28011700000020B";
/// Most boxes a variant may ask for (three lanes, one every 0.5 s: 30 s of spawns).
pub const MAX_BOXES: usize = 60;
/// Most false-positive tags a variant may ask for.
pub const MAX_FALSE_POSITIVES: usize = 100;

/// How a variant differs from the conveyor scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SceneVariant {
    /// Tagged boxes riding the belt through the ROI (the thesis' "ROI RFID tags").
    pub roi_objects: usize,
    /// Tags read outside the ROI.
    pub false_positive_tags: usize,
}

impl SceneVariant {
    /// The default setup (Sec. 3.5.4): K = 5, ten false-positive tags.
    pub const DEFAULT: SceneVariant = SceneVariant {
        roi_objects: 5,
        false_positive_tags: 10,
    };

    /// A short name for directories and tables: `roi5-fp10`.
    pub fn name(&self) -> String {
        format!("roi{}-fp{}", self.roi_objects, self.false_positive_tags)
    }
}

/// Why a variant could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VariantError {
    /// A count is zero or over its limit.
    #[error("{what}: {got} is outside 1..={max}")]
    Count {
        /// Which count.
        what: &'static str,
        /// Asked for.
        got: usize,
        /// Allowed at most.
        max: usize,
    },
    /// The base scene lacks what the variants copy (a belt object with a tag, a belt).
    #[error("base scene {scene:?}: {why}")]
    Base {
        /// The scene's name.
        scene: String,
        /// What is missing.
        why: String,
    },
    /// The built scene does not validate (every problem, by key).
    #[error("variant {variant}: {}", problems.iter().map(|p| p.to_string()).collect::<Vec<_>>().join("; "))]
    Invalid {
        /// The variant's name.
        variant: String,
        /// What [`Scene::validate`] said.
        problems: Vec<Problem>,
    },
}

/// The delay every box's spawn gets for `seed`, seconds, in `[0, MAX_START_OFFSET_S)`:
/// `frac((seed − 1) φ) × 1.5 s` (seed 1: none).
pub fn start_offset_s(seed: u64) -> f64 {
    let golden = 0.618_033_988_749_894_9_f64;
    let k = seed.saturating_sub(1) % 1_000_000;
    (k as f64 * golden).fract() * MAX_START_OFFSET_S
}

/// Spawn time (before the seed's delay) and lane of box `i` of `n`, boxes taking the lanes
/// in turn:
/// - up to 5: the scene's schedule, every 1.5 s on lanes −0.12, +0.12 m;
/// - 6 to 10: every 0.75 s on the same two lanes (assumed: twice the rate, so about twice
///   the boxes are in the ROI at a time);
/// - more: every 0.5 s on three lanes −0.16, 0, +0.16 m (assumed: three times the rate).
///
/// A lane's boxes are never closer than [`MIN_LANE_SPACING_S`] (27 cm).
pub fn box_placements(n: usize) -> Vec<BeltPlacement> {
    let (lanes, interval): (&[f64], f64) = if n <= 5 {
        (&[-0.12, 0.12], MIN_LANE_SPACING_S)
    } else if n <= 10 {
        (&[-0.12, 0.12], MIN_LANE_SPACING_S / 2.0)
    } else {
        (&[-0.16, 0.0, 0.16], MIN_LANE_SPACING_S / 3.0)
    };
    (0..n)
        .map(|i| BeltPlacement {
            spawn_s: i as f64 * interval,
            lane_m: lanes.get(i % lanes.len()).copied().unwrap_or(0.0),
        })
        .collect()
}

/// Base colours of generated boxes (the scene's five first, then assumed ones).
const BOX_COLOURS: [[u8; 3]; 10] = [
    [200, 40, 40],
    [40, 90, 200],
    [230, 200, 40],
    [40, 170, 70],
    [230, 230, 230],
    [150, 60, 180],
    [240, 130, 30],
    [30, 190, 190],
    [120, 80, 40],
    [235, 120, 170],
];

/// The EPC of box `id` (1-based): `E28011700000020A` + 8 hex digits, the scene's pattern.
pub fn box_epc(id: usize) -> String {
    format!("{BOX_EPC_PREFIX}{id:08X}")
}

/// The EPC of false-positive tag `i` (1-based): `E28011700000020B` + 8 hex digits.
pub fn false_positive_epc(i: usize) -> String {
    format!("{FALSE_POSITIVE_EPC_PREFIX}{i:08X}")
}

/// The scene `base` (the conveyor scene) turned into `variant` for one run: `seed`,
/// `duration_s`, the boxes and false-positive tags asked for, spawns delayed by
/// [`start_offset_s`]. Boxes beyond the base's copy its first box's size, tag kind and tag
/// offset; false-positive tags beyond the base's are generated ([`extra_false_positive`]).
/// With fewer than the base has, the first ones are kept.
///
/// # Errors
/// [`VariantError`]: a count out of range, a base without a tagged belt box, or a result that
/// does not validate.
pub fn variant_scene(
    base: &Scene,
    variant: SceneVariant,
    seed: u64,
    duration_s: f64,
) -> Result<Scene, VariantError> {
    check_count("roi_objects", variant.roi_objects, MAX_BOXES)?;
    check_count(
        "false_positive_tags",
        variant.false_positive_tags,
        MAX_FALSE_POSITIVES,
    )?;
    let template = base
        .objects
        .iter()
        .find(|o| o.belt.is_some() && !o.tags.is_empty())
        .cloned()
        .ok_or_else(|| VariantError::Base {
            scene: base.name.clone(),
            why: "no belt object with a tag to copy".into(),
        })?;
    let mut s = base.clone();
    s.name = format!("{}-{}", base.name, variant.name());
    s.seed = seed;
    s.duration_s = duration_s;
    let offset = start_offset_s(seed);
    s.objects = box_placements(variant.roi_objects)
        .into_iter()
        .enumerate()
        .map(|(i, place)| {
            let id = i + 1;
            let mut o = base
                .objects
                .get(i)
                .filter(|o| o.belt.is_some())
                .cloned()
                .unwrap_or_else(|| generated_box(&template, id));
            o.id = u32::try_from(id).unwrap_or(u32::MAX);
            o.belt = Some(BeltPlacement {
                spawn_s: place.spawn_s + offset,
                lane_m: place.lane_m,
            });
            o
        })
        .collect();
    let keep = variant
        .false_positive_tags
        .min(base.false_positive_tags.len());
    s.false_positive_tags.truncate(keep);
    for i in keep..variant.false_positive_tags {
        s.false_positive_tags.push(extra_false_positive(i + 1));
    }
    let problems = s.validate();
    if problems.is_empty() {
        Ok(s)
    } else {
        Err(VariantError::Invalid {
            variant: variant.name(),
            problems,
        })
    }
}

fn check_count(what: &'static str, got: usize, max: usize) -> Result<(), VariantError> {
    if (1..=max).contains(&got) {
        Ok(())
    } else {
        Err(VariantError::Count { what, got, max })
    }
}

/// Box `id` made from the scene's first box: same size and tag placement, its own texture
/// seed (`100 + id`, the scene's pattern) and colour, its own EPC.
fn generated_box(template: &Object, id: usize) -> Object {
    let mut o = template.clone();
    let rgb = BOX_COLOURS
        .get((id - 1) % BOX_COLOURS.len())
        .copied()
        .unwrap_or([128, 128, 128]);
    o.texture = Texture::Pattern {
        seed: 100 + id as u64,
        rgb,
        contrast: 0.5,
    };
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

/// The neighbouring loop conveyor of the scene's tags 8-10 (waypoints, 0.18 m/s).
const LOOP: [[f64; 3]; 4] = [
    [-1.2, 1.15, 0.0],
    [1.2, 1.15, 0.0],
    [1.2, 1.35, 0.0],
    [-1.2, 1.35, 0.0],
];
/// Its length, metres (2.4 + 0.2 + 2.4 + 0.2).
const LOOP_LENGTH_M: f64 = 5.2;

/// False-positive tag number `i` (1-based, > 10) of a variant, one of the scene's three kinds
/// in turn (assumed: positions and offsets spread so that no two coincide):
/// - staging area (i ≡ 2 mod 3): static on the desk, x from −0.65 m in 0.23 m steps
///   (wrapping within ±0.7 m), y 0.78-0.95 m (the scene's 0.80-0.90 band), every other one
///   turned 90° as the scene's third is;
/// - walking person (i ≡ 0 mod 3): the scene's 0.5 m/s walk along y ≈ −0.9 m, 25-35 cm above
///   the desk, starting 0.3 m + 0.1 m per tag along the path;
/// - loop conveyor (i ≡ 1 mod 3): the scene's loop at 0.18 m/s, starting `frac(j φ)` of the
///   way round (j the tag's number among the loop tags).
pub fn extra_false_positive(i: usize) -> FalsePositiveTag {
    let j = i / 3;
    let epc = false_positive_epc(i);
    let golden = 0.618_033_988_749_894_9_f64;
    match i % 3 {
        2 => {
            let x = -0.7 + ((0.05 + 0.23 * j as f64) % 1.4);
            let y = 0.78 + 0.17 * ((j as f64 * golden).fract());
            let dipole = if j.is_multiple_of(2) {
                [1.0, 0.0, 0.0]
            } else {
                [0.0, 1.0, 0.0]
            };
            FalsePositiveTag {
                epc,
                kind: TagKind::H47,
                position_m: Some([x, y, 0.0]),
                path: None,
                dipole_axis: dipole,
                normal: [0.0, 0.0, 1.0],
            }
        }
        0 => {
            let y = -0.85 - 0.1 * ((j as f64 * golden).fract());
            let z = 0.25 + 0.1 * (((j + 1) as f64 * golden).fract());
            FalsePositiveTag {
                epc,
                kind: TagKind::H47,
                position_m: None,
                path: Some(TagPath {
                    waypoints_m: vec![[-1.2, y, z], [1.2, y, z]],
                    speed_mps: 0.5,
                    looping: true,
                    start_distance_m: 0.3 + 0.1 * j as f64,
                }),
                dipole_axis: [1.0, 0.0, 0.0],
                normal: [0.0, -1.0, 0.0],
            }
        }
        _ => FalsePositiveTag {
            epc,
            kind: TagKind::H47,
            position_m: None,
            path: Some(TagPath {
                waypoints_m: LOOP.to_vec(),
                speed_mps: 0.18,
                looping: true,
                start_distance_m: LOOP_LENGTH_M * ((j as f64 * golden).fract()),
            }),
            dipole_axis: [1.0, 0.0, 0.0],
            normal: [0.0, 0.0, 1.0],
        },
    }
}

/// Every EPC of a scene (boxes' tags, arrays, false-positive tags), with repeats: a helper for
/// checks that they are unique.
pub fn scene_epcs(s: &Scene) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for o in &s.objects {
        v.extend(o.tags.iter().map(|t| t.epc.to_ascii_lowercase()));
        if let Some(a) = &o.array {
            v.extend(a.epcs.iter().map(|e| e.to_ascii_lowercase()));
        }
    }
    v.extend(
        s.false_positive_tags
            .iter()
            .map(|t| t.epc.to_ascii_lowercase()),
    );
    v
}

/// Whether every EPC of `s` is distinct.
pub fn epcs_unique(s: &Scene) -> bool {
    let all = scene_epcs(s);
    let set: BTreeSet<&String> = all.iter().collect();
    set.len() == all.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn conveyor() -> Scene {
        Scene::shipped("conveyor").unwrap()
    }

    #[test]
    fn the_default_variant_of_seed_1_is_the_shipped_scene_but_for_name_and_length() {
        let base = conveyor();
        let v = variant_scene(&base, SceneVariant::DEFAULT, base.seed, base.duration_s).unwrap();
        assert_eq!(v.objects, base.objects);
        assert_eq!(v.false_positive_tags, base.false_positive_tags);
        assert_eq!(v.reader, base.reader);
    }

    #[test]
    fn variants_validate_and_have_the_counts_asked_for_with_unique_epcs() {
        let base = conveyor();
        for (k, f) in [
            (5, 10),
            (10, 10),
            (20, 10),
            (5, 20),
            (5, 30),
            (1, 1),
            (3, 4),
        ] {
            for seed in [1, 2, 7] {
                let variant = SceneVariant {
                    roi_objects: k,
                    false_positive_tags: f,
                };
                let s = variant_scene(&base, variant, seed, 20.0).unwrap();
                assert!(s.validate().is_empty(), "{}", variant.name());
                assert_eq!(s.objects.len(), k);
                assert_eq!(s.false_positive_tags.len(), f);
                assert!(epcs_unique(&s), "{}: {:?}", variant.name(), scene_epcs(&s));
                assert_eq!(scene_epcs(&s).len(), k + f);
                assert_eq!(s.seed, seed);
                assert_eq!(s.duration_s, 20.0);
                let ids: BTreeSet<u32> = s.objects.iter().map(|o| o.id).collect();
                assert_eq!(ids.len(), k, "object ids unique");
            }
        }
    }

    #[test]
    fn every_box_rides_the_belt_through_the_roi_and_outside_tags_stay_out_of_view() {
        let base = conveyor();
        let variant = SceneVariant {
            roi_objects: 20,
            false_positive_tags: 30,
        };
        let s = variant_scene(&base, variant, 3, 30.0).unwrap();
        let belt = s.world.belt.as_ref().unwrap();
        // The ROI centre (x = 0) is 1.5 m from the belt start: every box must reach it
        // within the session, at the belt's speed.
        for o in &s.objects {
            let b = o.belt.as_ref().unwrap();
            let t_centre = b.spawn_s + 1.5 / belt.speed_mps;
            assert!(t_centre < s.duration_s, "box {} at {t_centre} s", o.id);
            // Inside the belt's width with its 8 cm.
            assert!(b.lane_m.abs() + 0.04 <= belt.width_m / 2.0);
        }
        // Boxes on one lane never overlap (20 cm long at 0.18 m/s: 1.11 s apart at least).
        let mut lanes: std::collections::BTreeMap<i64, Vec<f64>> = Default::default();
        for o in &s.objects {
            let b = o.belt.as_ref().unwrap();
            lanes
                .entry((b.lane_m * 1000.0).round() as i64)
                .or_default()
                .push(b.spawn_s);
        }
        for spawns in lanes.values() {
            for w in spawns.windows(2) {
                assert!((w[1] - w[0]) * belt.speed_mps > 0.20 + 1e-9, "{spawns:?}");
            }
        }
        // False-positive tags: outside the camera's view (the scene's |y| > 0.54 m) at t = 0
        // and wherever their paths go, and no two static ones at one place.
        for t in &s.false_positive_tags {
            let pts: Vec<[f64; 3]> = match (&t.position_m, &t.path) {
                (Some(p), None) => vec![*p],
                (None, Some(p)) => p.waypoints_m.clone(),
                _ => panic!("{}: exactly one of position and path", t.epc),
            };
            for p in pts {
                assert!(p[1].abs() > 0.54, "{} at {p:?}", t.epc);
            }
        }
        let statics: Vec<[f64; 3]> = s
            .false_positive_tags
            .iter()
            .filter_map(|t| t.position_m)
            .collect();
        for (i, a) in statics.iter().enumerate() {
            for b in statics.iter().skip(i + 1) {
                let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
                assert!(d > 0.05, "{a:?} and {b:?}");
            }
        }
    }

    #[test]
    fn seeds_shift_the_starting_points_within_one_spawn_interval() {
        assert_eq!(start_offset_s(1), 0.0);
        let offs: Vec<f64> = (1..=30).map(start_offset_s).collect();
        assert!(offs.iter().all(|o| (0.0..MAX_START_OFFSET_S).contains(o)));
        let distinct: BTreeSet<i64> = offs.iter().map(|o| (o * 1e6) as i64).collect();
        assert_eq!(distinct.len(), 30);
        let base = conveyor();
        let a = variant_scene(&base, SceneVariant::DEFAULT, 2, 30.0).unwrap();
        let d = a.objects[0].belt.as_ref().unwrap().spawn_s
            - base.objects[0].belt.as_ref().unwrap().spawn_s;
        assert!((d - start_offset_s(2)).abs() < 1e-12);
    }

    #[test]
    fn counts_out_of_range_are_refused() {
        let base = conveyor();
        let zero = SceneVariant {
            roi_objects: 0,
            false_positive_tags: 10,
        };
        assert!(matches!(
            variant_scene(&base, zero, 1, 30.0),
            Err(VariantError::Count {
                what: "roi_objects",
                ..
            })
        ));
        let many = SceneVariant {
            roi_objects: 5,
            false_positive_tags: MAX_FALSE_POSITIVES + 1,
        };
        assert!(variant_scene(&base, many, 1, 30.0).is_err());
    }
}
