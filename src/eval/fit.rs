//! Whether a session can be judged by (or fed to) a `focus` task at all: RF-Focus matches tags
//! to objects moving through the camera view (thesis Sec. 3.4), so a session whose ground truth
//! has no tagged object (a cart or orientation scene) gives every metric `null` and identities
//! of score 0. Such a session is refused with the reason, before anything runs: by `eval` when
//! no tagged object is ever in view ([`Need::InView`]: nothing to score), by a focus replay
//! when the scene has no tagged object at all ([`Need::Present`]: a conveyor session whose
//! boxes have not reached the camera yet is a fair replay of an idle gantry).
//! No thesis equation here.

use crate::sim::truth::Truth;

/// What a session's truth must hold for a focus task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Need {
    /// A tagged object in the image in at least one frame (to evaluate).
    InView,
    /// A tagged object in the scene at all (to replay).
    Present,
}

/// Why a session does not fit a focus task, in words for the user.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the session's scene `{scene}` has no tagged object{where_} in any of its {frames} \
     frames{filter}: a focus task matches tags to objects moving through the view (a conveyor \
     scene such as `tagsight simulate conveyor`){hint}"
)]
pub struct UnfitForFocus {
    /// The scene the truth names.
    pub scene: String,
    /// How many frames the truth has.
    pub frames: usize,
    /// `" in the camera view"` for [`Need::InView`], empty otherwise.
    where_: &'static str,
    /// `" carrying an EPC of the task's filter [...]"`, or empty without a filter.
    filter: String,
    /// What the scene is for, where known.
    hint: String,
}

/// The number of distinct objects of `truth` that are seen in the image (a bounding box) while
/// carrying at least one EPC that starts with one of `epc_prefixes` (hex, any case; empty:
/// every EPC).
pub fn tagged_objects_in_view(truth: &Truth, epc_prefixes: &[String]) -> usize {
    tagged_objects(truth, epc_prefixes, Need::InView)
}

/// The number of distinct objects of `truth` carrying an EPC of `epc_prefixes` (empty: every
/// EPC), in view or anywhere in the scene as `need` says.
pub fn tagged_objects(truth: &Truth, epc_prefixes: &[String], need: Need) -> usize {
    let wanted = |epc: &str| {
        epc_prefixes.is_empty()
            || epc_prefixes
                .iter()
                .any(|p| epc.len() >= p.len() && epc[..p.len()].eq_ignore_ascii_case(p))
    };
    let mut ids: Vec<u32> = truth
        .frames
        .iter()
        .flat_map(|f| f.objects.iter())
        .filter(|o| (need == Need::Present || o.bbox.is_some()) && o.epcs.iter().any(|e| wanted(e)))
        .map(|o| o.id)
        .collect();
    ids.sort_unstable();
    ids.dedup();
    ids.len()
}

/// `Ok` when `truth` has at least one tagged object (as `need` says) for a focus task
/// filtering on `epc_prefixes`; otherwise the reason.
///
/// # Errors
/// [`UnfitForFocus`] naming the scene and what a focus task needs.
pub fn check_fits_focus(
    truth: &Truth,
    epc_prefixes: &[String],
    need: Need,
) -> Result<(), UnfitForFocus> {
    if tagged_objects(truth, epc_prefixes, need) > 0 {
        return Ok(());
    }
    let filter = if epc_prefixes.is_empty() {
        String::new()
    } else {
        format!(" carrying an EPC of the task's filter {epc_prefixes:?}")
    };
    let hint = match truth.scene.as_str() {
        "cart" => "; `cart` sessions are for an `mvo` task (RF-MVO)".to_owned(),
        "orien3d" => "; `orien3d` sessions are for an `orien3d` task (RF-Orien3D)".to_owned(),
        _ => String::new(),
    };
    Err(UnfitForFocus {
        scene: truth.scene.clone(),
        frames: truth.frames.len(),
        where_: if need == Need::InView {
            " in the camera view"
        } else {
            ""
        },
        filter,
        hint,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::truth::{FrameTruth, ObjectTruth};

    fn truth(scene: &str, objects: Vec<ObjectTruth>) -> Truth {
        Truth {
            version: 1,
            scene: scene.into(),
            seed: 1,
            start_utc_ns: 0,
            frames: vec![FrameTruth {
                index: 0,
                t_utc_ns: 0,
                objects,
            }],
            tags: vec![],
            arrays: vec![],
            camera_path: vec![],
        }
    }

    fn object(id: u32, epc: &str, in_view: bool) -> ObjectTruth {
        ObjectTruth {
            id,
            epcs: vec![epc.into()],
            bbox: in_view.then_some([0.0, 0.0, 10.0, 10.0]),
            world_position: [0.0; 3],
            in_roi: false,
        }
    }

    #[test]
    fn a_tagged_object_in_view_fits_and_its_filter_counts() {
        let t = truth(
            "conveyor",
            vec![
                object(1, "E2801170AA", true),
                object(2, "E2801170BB", false),
            ],
        );
        assert_eq!(tagged_objects_in_view(&t, &[]), 1);
        assert_eq!(tagged_objects_in_view(&t, &["e280".into()]), 1);
        assert_eq!(tagged_objects_in_view(&t, &["3008".into()]), 0);
        assert!(check_fits_focus(&t, &[], Need::InView).is_ok());
        // Out of view only: nothing to evaluate, but a fair replay.
        let out = truth("conveyor", vec![object(2, "E2801170BB", false)]);
        assert!(check_fits_focus(&out, &[], Need::InView).is_err());
        assert!(check_fits_focus(&out, &[], Need::Present).is_ok());
    }

    #[test]
    fn a_cart_session_is_refused_saying_what_it_is_for() {
        let t = truth("cart", vec![]);
        let e = check_fits_focus(&t, &[], Need::Present)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`cart`"), "{e}");
        assert!(e.contains("mvo"), "{e}");
        let f = truth("conveyor", vec![object(1, "E280", true)]);
        let e = check_fits_focus(&f, &["3008".into()], Need::InView)
            .unwrap_err()
            .to_string();
        assert!(e.contains("filter"), "{e}");
    }
}
