//! The ground truth of a simulated session, written as `truth.json`: per frame, where each
//! present object is (world centre, in-ROI flag, and its image bounding box: the 8 corners of its
//! cuboid projected with [`Camera::project`], the function the renderer draws with, clipped to
//! the image); per tag, its track at the frame times (position and velocity, for Doppler) and
//! whether it was ever in the ROI; per two-tag array, its orientation (thesis Eq. 5.30); and the
//! camera path. Accuracy is measured against this by `tagsight eval`, never by the estimators.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::camera::Camera;
use super::scene::{cuboid_corners, Carrier, Scene, TagKind};
use super::world::Cuboid;

/// The largest `truth.json` read: 1 GiB, the same cap as a session's capture
/// (`llrp::capture::MAX_CAPTURE_BYTES`).
pub const MAX_TRUTH_BYTES: u64 = 1 << 30;

/// Version of the `truth.json` layout this code writes.
pub const TRUTH_FORMAT_VERSION: u32 = 1;

/// The ground truth of one session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Truth {
    /// Layout version ([`TRUTH_FORMAT_VERSION`]).
    pub version: u32,
    /// Scene name.
    pub scene: String,
    /// Scene seed.
    pub seed: u64,
    /// UTC instant of scene time 0, ns.
    pub start_utc_ns: i64,
    /// One entry per frame time.
    pub frames: Vec<FrameTruth>,
    /// One entry per tag, in scene order.
    pub tags: Vec<TagTruth>,
    /// One entry per two-tag array.
    pub arrays: Vec<ArrayTruth>,
    /// The camera's pose at every frame time.
    pub camera_path: Vec<CameraSample>,
}

/// What is where in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameTruth {
    /// Frame number, from 0.
    pub index: u64,
    /// Frame instant, UTC ns.
    pub t_utc_ns: i64,
    /// The objects present at this instant (a belt object before spawning or after leaving is
    /// not listed).
    pub objects: Vec<ObjectTruth>,
}

/// One object in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectTruth {
    /// Object id.
    pub id: u32,
    /// EPCs of its tags and array, lower-case hex.
    pub epcs: Vec<String>,
    /// `[x0, y0, x1, y1]` pixels: the bounding rectangle of the projected cuboid corners in
    /// front of the camera, clipped to the image; `None` when none of it is in the image.
    pub bbox: Option<[f64; 4]>,
    /// Box centre, world frame, metres.
    pub world_position: [f64; 3],
    /// Whether the box centre is inside the region of interest (false without a roi).
    pub in_roi: bool,
}

/// One tag over the session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagTruth {
    /// EPC, lower-case hex.
    pub epc: String,
    /// Tag type.
    pub kind: TagKind,
    /// What it is on.
    pub carrier: Carrier,
    /// Whether it was inside the region of interest at any frame time.
    pub in_roi_ever: bool,
    /// Its state at each frame time.
    pub track: Vec<TagSample>,
}

/// A tag at one frame time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagSample {
    /// Instant, UTC ns.
    pub t_utc_ns: i64,
    /// Whether the tag is in the scene (its object is on the belt).
    pub present: bool,
    /// Position, world frame, metres.
    pub position: [f64; 3],
    /// Velocity, world frame, m/s.
    pub velocity: [f64; 3],
}

/// One two-tag array over the session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArrayTruth {
    /// The object carrying it.
    pub object_id: u32,
    /// Its EPCs in array order (first at −x).
    pub epcs: [String; 2],
    /// Its orientation at each frame time.
    pub orientation: Vec<OrientationSample>,
}

/// Azimuth and elevation of the antenna seen from the array (Eq. 5.30).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrientationSample {
    /// Instant, UTC ns.
    pub t_utc_ns: i64,
    /// α, degrees, 0..=180.
    pub azimuth_deg: f64,
    /// β, degrees, 0..=90.
    pub elevation_deg: f64,
}

/// The camera's pose at one instant (camera-to-world, OpenCV camera axes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSample {
    /// Instant, UTC ns.
    pub t_utc_ns: i64,
    /// Optical centre, world frame, metres.
    pub position: [f64; 3],
    /// Rotation camera-to-world as a unit quaternion `[w, x, y, z]`.
    pub rotation_wxyz: [f64; 4],
}

/// Why a truth file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum TruthError {
    /// The file could not be written or read.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The JSON is malformed or does not fit the layout.
    #[error("{file}: {source}")]
    Json {
        /// The file.
        file: String,
        /// The JSON error (with line and column).
        #[source]
        source: serde_json::Error,
    },
}

fn arr3(v: &nalgebra::Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The image bounding box `[x0, y0, x1, y1]` of a cuboid: its corners in front of the camera
/// projected with [`Camera::project`], their bounding rectangle clipped to the image; `None`
/// when no corner is in front of the camera or the rectangle misses the image.
pub fn cuboid_bbox(camera: &Camera, cuboid: &Cuboid) -> Option<[f64; 4]> {
    let pts: Vec<_> = cuboid_corners(cuboid)
        .iter()
        .filter_map(|p| camera.project(p))
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .collect();
    if pts.is_empty() {
        return None;
    }
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let x0 = pts
        .iter()
        .map(|p| p.x)
        .fold(f64::INFINITY, f64::min)
        .max(0.0);
    let y0 = pts
        .iter()
        .map(|p| p.y)
        .fold(f64::INFINITY, f64::min)
        .max(0.0);
    let x1 = pts
        .iter()
        .map(|p| p.x)
        .fold(f64::NEG_INFINITY, f64::max)
        .min(w);
    let y1 = pts
        .iter()
        .map(|p| p.y)
        .fold(f64::NEG_INFINITY, f64::max)
        .min(h);
    (x0 < x1 && y0 < y1).then_some([x0, y0, x1, y1])
}

impl Truth {
    /// The ground truth of `scene` at the given frame instants (UTC ns; see
    /// [`Scene::frame_times_utc_ns`] for the nominal ones). Frame `i` of the result is
    /// `frame_times_utc_ns[i]`.
    pub fn build(scene: &Scene, frame_times_utc_ns: &[i64]) -> Truth {
        let mut frames = Vec::with_capacity(frame_times_utc_ns.len());
        let mut tags: Vec<TagTruth> = Vec::new();
        let mut arrays: Vec<ArrayTruth> = Vec::new();
        let mut camera_path = Vec::with_capacity(frame_times_utc_ns.len());
        // EPCs per object, from the scene (lower-case, as the state reports them).
        let object_epcs: Vec<Vec<String>> = scene
            .objects
            .iter()
            .map(|o| {
                o.tags
                    .iter()
                    .map(|t| t.epc.as_str())
                    .chain(
                        o.array
                            .iter()
                            .flat_map(|a| a.epcs.iter().map(String::as_str)),
                    )
                    .map(str::to_ascii_lowercase)
                    .collect()
            })
            .collect();
        for (index, &t_utc_ns) in frame_times_utc_ns.iter().enumerate() {
            let state = scene.state_at(scene.t_s_at(t_utc_ns));
            let snap = state.world_snapshot(scene);
            let objects = state
                .objects
                .iter()
                .zip(&object_epcs)
                .filter(|(o, _)| o.present)
                .map(|(o, epcs)| ObjectTruth {
                    id: o.id,
                    epcs: epcs.clone(),
                    bbox: snap
                        .cuboids
                        .iter()
                        .find(|c| c.id == o.id)
                        .and_then(|c| cuboid_bbox(&snap.camera, c)),
                    world_position: arr3(&o.pose.translation.vector),
                    in_roi: o.in_roi,
                })
                .collect();
            frames.push(FrameTruth {
                index: index as u64,
                t_utc_ns,
                objects,
            });
            if tags.is_empty() {
                tags = state
                    .tags
                    .iter()
                    .map(|t| TagTruth {
                        epc: t.epc.clone(),
                        kind: t.kind,
                        carrier: t.carrier,
                        in_roi_ever: false,
                        track: Vec::with_capacity(frame_times_utc_ns.len()),
                    })
                    .collect();
                arrays = state
                    .arrays
                    .iter()
                    .map(|a| ArrayTruth {
                        object_id: a.object_id,
                        epcs: a.epcs.clone(),
                        orientation: Vec::with_capacity(frame_times_utc_ns.len()),
                    })
                    .collect();
            }
            for (truth, t) in tags.iter_mut().zip(&state.tags) {
                truth.in_roi_ever |= t.in_roi;
                truth.track.push(TagSample {
                    t_utc_ns,
                    present: t.present,
                    position: arr3(&t.position_m.coords),
                    velocity: arr3(&t.velocity_mps),
                });
            }
            for (truth, a) in arrays.iter_mut().zip(&state.arrays) {
                truth.orientation.push(OrientationSample {
                    t_utc_ns,
                    azimuth_deg: a.azimuth_deg,
                    elevation_deg: a.elevation_deg,
                });
            }
            let q = state.camera_to_world.rotation;
            camera_path.push(CameraSample {
                t_utc_ns,
                position: arr3(&state.camera_to_world.translation.vector),
                rotation_wxyz: [q.w, q.i, q.j, q.k],
            });
        }
        Truth {
            version: TRUTH_FORMAT_VERSION,
            scene: scene.name.clone(),
            seed: scene.seed,
            start_utc_ns: scene.start_utc_ns,
            frames,
            tags,
            arrays,
            camera_path,
        }
    }

    /// The truth as pretty JSON.
    ///
    /// # Errors
    /// When a number is not finite (JSON has no NaN); a validated scene never produces one.
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string_pretty(self)
    }

    /// Parses `truth.json` text.
    ///
    /// # Errors
    /// Malformed JSON or a layout mismatch (unknown or missing field), with line and column.
    pub fn from_json(text: &str) -> Result<Truth, serde_json::Error> {
        serde_json::from_str(text)
    }

    /// Writes `truth.json` to `path`.
    ///
    /// # Errors
    /// [`TruthError::Json`] when it cannot be serialised, [`TruthError::Io`] when it cannot be
    /// written.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<(), TruthError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = self.to_json().map_err(|source| TruthError::Json {
            file: file.clone(),
            source,
        })?;
        std::fs::write(path, text).map_err(|source| TruthError::Io { file, source })
    }

    /// Reads `truth.json` from `path`.
    ///
    /// # Errors
    /// [`TruthError::Io`] when it cannot be read, [`TruthError::Json`] when it does not parse.
    pub fn read(path: impl AsRef<Path>) -> Result<Truth, TruthError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text =
            crate::bounded_read::read_text_capped(path, MAX_TRUTH_BYTES).map_err(|source| {
                TruthError::Io {
                    file: file.clone(),
                    source,
                }
            })?;
        Truth::from_json(&text).map_err(|source| TruthError::Json { file, source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::scene::Scene;

    fn conveyor_truth() -> (Scene, Truth) {
        let s = Scene::shipped("conveyor").expect("conveyor");
        let t = Truth::build(&s, &s.frame_times_utc_ns());
        (s, t)
    }

    #[test]
    fn a_tags_projection_lies_inside_its_objects_bbox() {
        let (s, truth) = conveyor_truth();
        let mut checked = 0;
        for frame in &truth.frames {
            let state = s.state_at(s.t_s_at(frame.t_utc_ns));
            for o in &frame.objects {
                let Some([x0, y0, x1, y1]) = o.bbox else {
                    continue;
                };
                for tag in state
                    .tags
                    .iter()
                    .filter(|t| t.carrier == Carrier::Object(o.id))
                {
                    let p = state.camera.project(&tag.position_m).expect("in front");
                    if !state.camera.in_image(&p) {
                        continue; // clipped away with the part of the box outside the image
                    }
                    assert!(
                        p.x >= x0 && p.x <= x1 && p.y >= y0 && p.y <= y1,
                        "frame {}: tag {} at {p} outside {:?}",
                        frame.index,
                        tag.epc,
                        o.bbox
                    );
                    assert!(o.epcs.contains(&tag.epc));
                    checked += 1;
                }
            }
        }
        assert!(checked > 500, "only {checked} checks");
    }

    #[test]
    fn the_bbox_is_the_projected_corners_clipped_to_the_image() {
        let (s, truth) = conveyor_truth();
        // Object 1 at 8 s is at x = -0.06, under the camera: a box of ~20 x 8 cm seen from
        // 1.7 m at f = 800 px is ~95 x 38 px around the image centre.
        let f = &truth.frames[240];
        let o = f.objects.iter().find(|o| o.id == 1).expect("object 1");
        let [x0, y0, x1, y1] = o.bbox.expect("visible");
        assert!((80.0..110.0).contains(&(x1 - x0)) && (30.0..50.0).contains(&(y1 - y0)));
        assert!(o.in_roi);
        // Entering the view from the left: clipped at x = 0.
        let clipped = truth
            .frames
            .iter()
            .flat_map(|f| &f.objects)
            .filter_map(|o| o.bbox)
            .filter(|b| b[0] == 0.0)
            .count();
        assert!(clipped > 0);
        // Present but far outside the view: no bbox.
        let f0 = &truth.frames[0];
        assert_eq!(f0.objects.len(), 1);
        assert_eq!(f0.objects[0].bbox, None);
        assert!(!f0.objects[0].in_roi);
        assert_eq!(s.objects.len(), 5);
    }

    #[test]
    fn in_roi_ever_separates_roi_tags_from_false_positives() {
        let (_, truth) = conveyor_truth();
        assert_eq!(truth.tags.len(), 15);
        for t in &truth.tags {
            let fp = matches!(t.carrier, Carrier::FalsePositive(_));
            assert_eq!(t.in_roi_ever, !fp, "{}", t.epc);
            assert_eq!(t.track.len(), truth.frames.len());
        }
    }

    /// Equal up to the last digit of a float: serde_json's default parser may miss the
    /// correctly rounded value by one ulp.
    fn same_json(a: &serde_json::Value, b: &serde_json::Value, at: &str) -> Result<(), String> {
        use serde_json::Value as V;
        match (a, b) {
            (V::Number(x), V::Number(y)) => match (x.as_f64(), y.as_f64()) {
                (Some(x), Some(y)) if (x - y).abs() <= 1e-12 * x.abs().max(1.0) => Ok(()),
                _ if x == y => Ok(()),
                _ => Err(format!("{at}: {x} != {y}")),
            },
            (V::Array(x), V::Array(y)) if x.len() == y.len() => x
                .iter()
                .zip(y)
                .enumerate()
                .try_for_each(|(i, (x, y))| same_json(x, y, &format!("{at}[{i}]"))),
            (V::Object(x), V::Object(y)) if x.len() == y.len() => {
                x.iter().try_for_each(|(k, v)| {
                    y.get(k)
                        .ok_or_else(|| format!("{at}.{k} missing"))
                        .and_then(|w| same_json(v, w, &format!("{at}.{k}")))
                })
            }
            _ if a == b => Ok(()),
            _ => Err(format!("{at}: {a} != {b}")),
        }
    }

    fn assert_same(a: &Truth, b: &Truth) {
        let (a, b) = (
            serde_json::to_value(a).expect("value"),
            serde_json::to_value(b).expect("value"),
        );
        if let Err(e) = same_json(&a, &b, "truth") {
            panic!("{e}");
        }
    }

    #[test]
    fn truth_serialises_to_json_and_back() {
        for name in ["conveyor", "cart", "orien3d"] {
            let s = Scene::shipped(name).expect("loads");
            let times: Vec<i64> = s.frame_times_utc_ns().into_iter().step_by(7).collect();
            let truth = Truth::build(&s, &times);
            let back = Truth::from_json(&truth.to_json().expect("json")).expect("parses");
            assert_same(&truth, &back);
            assert_eq!(truth.frames.len(), back.frames.len(), "{name}");
        }
        let (_, truth) = conveyor_truth();
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("truth.json");
        truth.write(&path).expect("writes");
        assert_same(&Truth::read(&path).expect("reads"), &truth);
        let text = std::fs::read_to_string(&path).expect("text");
        assert!(
            text.contains("\"bbox\": null"),
            "invisible objects have a null bbox"
        );
        let bad = text.replacen("\"version\"", "\"verison\"", 1);
        assert!(Truth::from_json(&bad).is_err());
    }

    #[test]
    fn the_camera_path_and_arrays_follow_the_scene() {
        let s = Scene::shipped("cart").expect("cart");
        let times = s.frame_times_utc_ns();
        let truth = Truth::build(&s, &times);
        assert_eq!(truth.camera_path.len(), times.len());
        for c in &truth.camera_path {
            let st = s.state_at(s.t_s_at(c.t_utc_ns));
            let [w, x, y, z] = c.rotation_wxyz;
            assert!(((w * w + x * x + y * y + z * z) - 1.0).abs() < 1e-9);
            let q = st.camera_to_world.rotation;
            assert!((q.w - w).abs() + (q.i - x).abs() + (q.j - y).abs() + (q.k - z).abs() < 1e-12);
        }
        let first = truth.camera_path.first().expect("first").position;
        let last = truth.camera_path.last().expect("last").position;
        assert!(last[0] - first[0] > 2.0, "the camera rides the cart ~2.3 m");
        // Board tags are static.
        assert!(truth
            .tags
            .iter()
            .all(|t| t.track.iter().all(|p| p.velocity == [0.0; 3])));

        let o = Scene::shipped("orien3d").expect("orien3d");
        let truth = Truth::build(&o, &o.frame_times_utc_ns());
        assert_eq!(truth.arrays.len(), 1);
        let a = &truth.arrays[0];
        let max_az = a
            .orientation
            .iter()
            .map(|s| s.azimuth_deg)
            .fold(0.0, f64::max);
        let max_el = a
            .orientation
            .iter()
            .map(|s| s.elevation_deg)
            .fold(0.0, f64::max);
        assert!(
            max_az > 179.0 && (max_el - 90.0).abs() < 1e-6,
            "{max_az} {max_el}"
        );
        assert_eq!(truth.frames[0].objects[0].epcs, a.epcs.to_vec());
    }
}
