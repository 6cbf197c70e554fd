//! `evaluate` on hand-made truth and hand-made focus results whose right answers are worked out
//! by hand in each test.

use super::*;
use crate::model::Epc;
use crate::results::{Identity, PixelBox, Trajectory, TrajectoryPoint};
use crate::sim::scene::{Carrier, TagKind};
use crate::sim::truth::{FrameTruth, ObjectTruth, TagTruth, TRUTH_FORMAT_VERSION};

const T0: i64 = 1_700_000_000_000_000_000;
const DT: i64 = 33_333_333;
const A: &str = "e28011700000020a00000001";
const B: &str = "e28011700000020a00000002";
const C: &str = "e28011700000020b00000001";
const D: &str = "e28011700000020a00000003";
const E: &str = "e28011700000020b00000002";
/// Object 1's truth box, `[x0, y0, x1, y1]`.
const BOX_A: [f64; 4] = [100.0, 100.0, 200.0, 150.0];
const BOX_B: [f64; 4] = [300.0, 300.0, 400.0, 350.0];

fn ft(i: usize) -> i64 {
    T0 + i as i64 * DT
}

struct Obj<'a> {
    id: u32,
    epc: &'a str,
    in_roi: &'a dyn Fn(usize) -> bool,
    bbox: [f64; 4],
}

/// `frames` frames; the objects present in every frame; `fps` false-positive tags.
fn truth(frames: usize, objects: &[Obj<'_>], fps: &[&str]) -> Truth {
    let frames_v = (0..frames)
        .map(|i| FrameTruth {
            index: i as u64,
            t_utc_ns: ft(i),
            objects: objects
                .iter()
                .map(|o| ObjectTruth {
                    id: o.id,
                    epcs: vec![o.epc.to_string()],
                    bbox: Some(o.bbox),
                    world_position: [0.0; 3],
                    in_roi: (o.in_roi)(i),
                })
                .collect(),
        })
        .collect();
    let tag = |epc: &str, carrier| TagTruth {
        epc: epc.to_string(),
        kind: TagKind::H47,
        carrier,
        in_roi_ever: false,
        track: Vec::new(),
    };
    let mut tags: Vec<TagTruth> = objects
        .iter()
        .map(|o| tag(o.epc, Carrier::Object(o.id)))
        .collect();
    tags.extend(
        fps.iter()
            .enumerate()
            .map(|(i, e)| tag(e, Carrier::FalsePositive(i))),
    );
    Truth {
        version: TRUTH_FORMAT_VERSION,
        scene: "hand-made".into(),
        seed: 0,
        start_utc_ns: T0,
        frames: frames_v,
        tags,
        arrays: Vec::new(),
        camera_path: Vec::new(),
    }
}

fn xywh(b: [f64; 4]) -> PixelBox {
    PixelBox {
        x: b[0] as f32,
        y: b[1] as f32,
        w: (b[2] - b[0]) as f32,
        h: (b[3] - b[1]) as f32,
    }
}

fn shifted(b: [f64; 4], dx: f64) -> PixelBox {
    xywh([b[0] + dx, b[1], b[2] + dx, b[3]])
}

/// What the tracker publishes for one track of `epc` sampled at frames `samples`: once N
/// samples are in, for each sample k a decision at its frame with score `score(k)` and the
/// trajectory of samples k−N+2 ..= k−1, whose boxes are `bbox(frame)`. Identity first, then
/// trajectory, both at the decision's time, as the focus task (`daemon::focus`) publishes
/// them.
fn track(
    task: TaskId,
    epc: &str,
    samples: &[usize],
    n: usize,
    score: impl Fn(usize) -> f64,
    bbox: impl Fn(usize) -> PixelBox,
) -> Vec<TaskResult> {
    let e = Epc::from_hex(epc).expect("hex");
    let mut out = Vec::new();
    for k in (n - 1)..samples.len() {
        let t = ft(samples[k]);
        let points: Vec<TrajectoryPoint> = samples[k + 2 - n..k]
            .iter()
            .map(|&f| TrajectoryPoint {
                utc_ns: ft(f),
                position_m: [0.0; 3],
                bbox: bbox(f),
            })
            .collect();
        let s = score(k);
        out.push(TaskResult::Identity(Identity {
            task,
            utc_ns: t,
            epc: e,
            in_roi: s > 0.5,
            score: s,
            bbox: points.last().map(|p| p.bbox).unwrap_or_default(),
        }));
        out.push(TaskResult::Trajectory(Trajectory {
            task,
            utc_ns: t,
            epc: e,
            points,
        }));
    }
    out
}

fn settings(n: usize) -> EvalSettings {
    EvalSettings {
        task: Some(0),
        samples_n: n,
        ..EvalSettings::default()
    }
}

fn always(_: usize) -> bool {
    true
}
fn never(_: usize) -> bool {
    false
}

fn conveyor_like() -> Truth {
    truth(
        100,
        &[
            Obj {
                id: 1,
                epc: A,
                in_roi: &always,
                bbox: BOX_A,
            },
            Obj {
                id: 2,
                epc: B,
                in_roi: &never,
                bbox: BOX_B,
            },
        ],
        &[C],
    )
}

fn tag<'r>(r: &'r Report, epc: &str) -> &'r TagReport {
    r.tags.iter().find(|t| t.epc == epc).expect("tag in report")
}

#[test]
fn a_perfect_scorer_gives_tpr_1_fpr_0_and_no_localisation_error() {
    let truth = conveyor_like();
    let frames: Vec<usize> = (0..25).collect();
    let mut results = track(0, A, &frames, 5, |_| 0.9, |_| xywh(BOX_A));
    results.extend(track(0, B, &frames, 5, |_| 0.4, |_| xywh(BOX_B)));
    results.extend(track(0, C, &frames, 5, |_| 0.3, |_| xywh(BOX_B)));
    let r = evaluate(&truth, &results, &settings(5));
    // 25 samples, N = 5: decisions at samples 4..=24 (21), trials at 4, 9, 14, 19, 24.
    assert_eq!(tag(&r, A).decisions, 21);
    assert_eq!(tag(&r, A).segments, 5);
    assert_eq!(
        r.segments,
        SegmentCounts {
            total: 15,
            positive: 5,
            negative: 10
        }
    );
    assert_eq!(r.tpr_at_fpr_0_1, Some(1.0));
    assert_eq!(r.auc, Some(1.0));
    assert_eq!(r.localization_error, Some(0.0));
    assert_eq!(r.localization_errors, vec![0.0; 5]);
    assert_eq!(r.frames, 100);
    assert!(r.undecided.is_empty() && r.missed_roi_tags.is_empty());
    assert_eq!(tag(&r, C).truth, TagClass::FalsePositive);
    assert_eq!(tag(&r, B).truth, TagClass::OutsideObject);
    assert_eq!(tag(&r, A).truth, TagClass::RoiObject);
    // Any δ_ROI in [0.4, 0.9) separates: the sweep reports the top negative.
    assert_eq!(r.threshold_at_fpr_0_1, Some(0.4));
}

#[test]
fn only_the_non_overlapping_decisions_are_trials_in_a_half_wrong_case() {
    let truth = conveyor_like();
    let frames: Vec<usize> = (0..20).collect();
    // N = 5, 20 samples: decisions at samples 4..=19, trials at 4, 9, 14, 19. The decisions
    // between them score 0.99 (A) and 0.0 (B): if they were counted, the numbers would change.
    let a = |k: usize| match k {
        4 => 0.9,
        9 => 0.7,
        14 => 0.4,
        19 => 0.2,
        _ => 0.99,
    };
    let b = |k: usize| match k {
        4 => 0.8,
        9 => 0.6,
        14 => 0.3,
        19 => 0.1,
        _ => 0.0,
    };
    let mut results = track(0, A, &frames, 5, a, |_| xywh(BOX_A));
    results.extend(track(0, B, &frames, 5, b, |_| xywh(BOX_B)));
    let r = evaluate(&truth, &results, &settings(5));
    let times: Vec<i64> = r
        .trials
        .iter()
        .filter(|s| s.epc == A)
        .map(|s| s.t_utc_ns)
        .collect();
    assert_eq!(times, vec![ft(4), ft(9), ft(14), ft(19)]);
    // Positives 0.9 0.7 0.4 0.2 against negatives 0.8 0.6 0.3 0.1: at FPR 0 only 0.9 is
    // above every negative (TPR 0.25, δ_ROI 0.8); pairs won 4 + 3 + 2 + 1 of 16.
    assert_eq!(r.tpr_at_fpr_0_1, Some(0.25));
    assert_eq!(r.threshold_at_fpr_0_1, Some(0.8));
    assert_eq!(r.auc, Some(10.0 / 16.0));
    assert_eq!(r.roc.len(), 10);
    assert!(r.missed_roi_tags.is_empty());
}

#[test]
fn boxes_off_by_a_known_shift_give_the_hand_computed_error() {
    let truth = conveyor_like();
    let frames: Vec<usize> = (0..10).collect();
    // Odd frames 25 px off (IoU 0.6: correct), even frames 50 px off (IoU 1/3: wrong).
    let bbox = |f: usize| shifted(BOX_A, if f % 2 == 1 { 25.0 } else { 50.0 });
    let mut results = track(0, A, &frames, 5, |_| 0.9, bbox);
    results.extend(track(0, C, &frames, 5, |_| 0.1, |_| xywh(BOX_B)));
    let r = evaluate(&truth, &results, &settings(5));
    // Trials at samples 4 (points 1, 2, 3: two correct) and 9 (points 6, 7, 8: one correct).
    let errors: Vec<f64> = r.localization_errors.clone();
    assert_eq!(errors.len(), 2);
    assert!((errors[0] - 1.0 / 3.0).abs() < 1e-12, "{errors:?}");
    assert!((errors[1] - 2.0 / 3.0).abs() < 1e-12, "{errors:?}");
    assert!((r.localization_error.unwrap() - 0.5).abs() < 1e-12);
    let first = r.trials.iter().find(|s| s.epc == A).unwrap();
    assert_eq!(first.correct_points, Some(2));
}

#[test]
fn a_new_track_restarts_the_segment_count() {
    let truth = conveyor_like();
    // Two tracks of 10 samples each (frames 0..10 and 50..60): 6 decisions each, trials at
    // the 1st and 6th of each run. Counting every 5th over all 12 would give 3 trials.
    let mut results = track(
        0,
        A,
        &(0..10).collect::<Vec<_>>(),
        5,
        |_| 0.9,
        |_| xywh(BOX_A),
    );
    results.extend(track(
        0,
        A,
        &(50..60).collect::<Vec<_>>(),
        5,
        |_| 0.9,
        |_| xywh(BOX_A),
    ));
    results.extend(track(
        0,
        C,
        &(0..10).collect::<Vec<_>>(),
        5,
        |_| 0.1,
        |_| xywh(BOX_B),
    ));
    let r = evaluate(&truth, &results, &settings(5));
    let times: Vec<i64> = r
        .trials
        .iter()
        .filter(|s| s.epc == A)
        .map(|s| s.t_utc_ns)
        .collect();
    assert_eq!(times, vec![ft(4), ft(9), ft(54), ft(59)]);
    assert_eq!(tag(&r, A).decisions, 12);
}

#[test]
fn a_segment_is_positive_when_most_of_its_frames_are_in_the_roi() {
    let frames: Vec<usize> = (0..20).collect();
    let results = |r: &mut Vec<TaskResult>| {
        r.extend(track(0, A, &frames, 5, |_| 0.9, |_| xywh(BOX_A)));
        r.extend(track(0, C, &frames, 5, |_| 0.1, |_| xywh(BOX_B)));
    };
    // The trial at sample 14 covers frames 11, 12, 13 (points) and 14 (the decision).
    let labels = |roi_until: usize| {
        let in_roi = move |i: usize| i < roi_until;
        let t = truth(
            40,
            &[Obj {
                id: 1,
                epc: A,
                in_roi: &in_roi,
                bbox: BOX_A,
            }],
            &[C],
        );
        let mut res = Vec::new();
        results(&mut res);
        let r = evaluate(&t, &res, &settings(5));
        r.trials
            .iter()
            .filter(|s| s.epc == A)
            .map(|s| (s.frames_in_roi, s.positive))
            .collect::<Vec<_>>()
    };
    // In the ROI before frame 14: 3 of 4 frames -> positive; before 13: 2 of 4 -> a tie,
    // negative; the trial at 19 (frames 16..=19) is outside either way.
    assert_eq!(
        labels(14),
        vec![(4, true), (4, true), (3, true), (0, false)]
    );
    assert_eq!(
        labels(13),
        vec![(4, true), (4, true), (2, false), (0, false)]
    );
}

#[test]
fn undecided_tags_are_listed_and_an_roi_tag_without_a_decision_is_a_miss() {
    let t = truth(
        100,
        &[
            Obj {
                id: 1,
                epc: A,
                in_roi: &always,
                bbox: BOX_A,
            },
            Obj {
                id: 3,
                epc: D,
                in_roi: &always,
                bbox: BOX_B,
            },
        ],
        &[C, E],
    );
    let frames: Vec<usize> = (0..25).collect();
    let mut results = track(0, A, &frames, 5, |_| 0.9, |_| xywh(BOX_A));
    results.extend(track(0, C, &frames, 5, |_| 0.1, |_| xywh(BOX_B)));
    let r = evaluate(&t, &results, &settings(5));
    assert_eq!(
        r.undecided,
        vec![
            UndecidedTag {
                epc: D.into(),
                truth: TagClass::RoiObject
            },
            UndecidedTag {
                epc: E.into(),
                truth: TagClass::FalsePositive
            },
        ]
    );
    assert_eq!(r.missed_roi_tags, vec![D.to_string()]);
    // 5 positive trials all found; the missed tag adds a sixth, never found.
    assert_eq!(r.tpr_at_fpr_0_1, Some(1.0));
    assert_eq!(r.tpr_at_fpr_0_1_with_misses, Some(5.0 / 6.0));
    assert_eq!(tag(&r, D).decisions, 0);
}

#[test]
fn an_roi_tag_decided_only_outside_the_roi_is_a_miss_too() {
    let late = |i: usize| i < 10;
    let t = truth(
        100,
        &[Obj {
            id: 1,
            epc: A,
            in_roi: &late,
            bbox: BOX_A,
        }],
        &[C],
    );
    let frames: Vec<usize> = (40..70).collect();
    let mut results = track(0, A, &frames, 5, |_| 0.9, |_| xywh(BOX_A));
    results.extend(track(0, C, &frames, 5, |_| 0.1, |_| xywh(BOX_B)));
    let r = evaluate(&t, &results, &settings(5));
    assert_eq!(r.segments.positive, 0);
    assert_eq!(r.missed_roi_tags, vec![A.to_string()]);
    assert_eq!(r.tpr_at_fpr_0_1, None, "no positive trial: no ROC");
    assert_eq!(r.localization_error, None);
}

#[test]
fn identities_without_trajectories_are_counted_and_localise_nothing() {
    let truth = conveyor_like();
    let frames: Vec<usize> = (0..10).collect();
    let mut results: Vec<TaskResult> = track(0, A, &frames, 5, |_| 0.9, |_| xywh(BOX_A))
        .into_iter()
        .filter(|r| matches!(r, TaskResult::Identity(_)))
        .collect();
    results.extend(track(0, C, &frames, 5, |_| 0.1, |_| xywh(BOX_B)));
    let r = evaluate(&truth, &results, &settings(5));
    assert_eq!(r.results.identities_without_trajectory, 6);
    assert_eq!(r.localization_errors, vec![1.0, 1.0]);
    // Without points every decision continues the run: trials at decisions 0 and 5.
    assert_eq!(tag(&r, A).segments, 2);
}

#[test]
fn other_tasks_and_kinds_are_counted_not_evaluated() {
    let truth = conveyor_like();
    let frames: Vec<usize> = (0..10).collect();
    let mut results = track(0, A, &frames, 5, |_| 0.9, |_| xywh(BOX_A));
    results.extend(track(0, C, &frames, 5, |_| 0.1, |_| xywh(BOX_B)));
    // The same tag from another task, scoring it the other way round.
    let other = track(1, A, &frames, 5, |_| 0.0, |_| xywh(BOX_B));
    let n_other = other.len();
    results.extend(other);
    results.push(TaskResult::Position(crate::results::Position {
        task: 0,
        utc_ns: T0,
        epc: Epc::from_hex(A).unwrap(),
        position_m: [0.0; 3],
        hdop: 1.0,
        scale: 1.0,
        array_index: 0,
        arrays: 1,
        family: crate::results::PositionFamily::Determined,
    }));
    let r = evaluate(&truth, &results, &settings(5));
    assert_eq!(r.results.other_tasks, n_other);
    assert_eq!(r.results.other_kinds, 1);
    assert_eq!(tag(&r, A).decisions, 6);
    assert_eq!(r.auc, Some(1.0));
}

#[test]
fn tags_outside_the_task_s_epc_prefixes_are_not_expected() {
    let truth = conveyor_like();
    let frames: Vec<usize> = (0..10).collect();
    let results = track(0, A, &frames, 5, |_| 0.9, |_| xywh(BOX_A));
    let s = EvalSettings {
        epc_prefixes: vec!["e28011700000020a".into()],
        ..settings(5)
    };
    let r = evaluate(&truth, &results, &s);
    // B (same prefix) is expected and undecided; C (…20B…) is not the task's.
    assert_eq!(
        r.undecided,
        vec![UndecidedTag {
            epc: B.into(),
            truth: TagClass::OutsideObject
        }]
    );
    assert!(r.tags.iter().all(|t| t.epc != C));
}

#[test]
fn a_decided_epc_the_truth_does_not_know_is_a_negative() {
    let truth = conveyor_like();
    let frames: Vec<usize> = (0..10).collect();
    let stranger = "300800000000000000000001";
    let mut results = track(0, A, &frames, 5, |_| 0.9, |_| xywh(BOX_A));
    results.extend(track(0, stranger, &frames, 5, |_| 0.95, |_| xywh(BOX_A)));
    let r = evaluate(&truth, &results, &settings(5));
    assert_eq!(
        tag(&r, &stranger.to_ascii_lowercase()).truth,
        TagClass::NotInTruth
    );
    assert_eq!(r.segments.negative, 2);
    // It outscores the real ROI tag: TPR 0 at FPR 0.
    assert_eq!(r.tpr_at_fpr_0_1, Some(0.0));
    assert_eq!(r.auc, Some(0.0));
}

#[test]
fn result_times_far_from_every_truth_frame_count_as_outside() {
    let truth = conveyor_like();
    // Frames 200.. are after the truth's last frame (99): no truth frame within 20 ms.
    let frames: Vec<usize> = (200..210).collect();
    let mut results = track(0, A, &frames, 5, |_| 0.9, |_| xywh(BOX_A));
    results.extend(track(
        0,
        C,
        &(0..10).collect::<Vec<_>>(),
        5,
        |_| 0.1,
        |_| xywh(BOX_B),
    ));
    let r = evaluate(&truth, &results, &settings(5));
    let a: Vec<&Segment> = r.trials.iter().filter(|s| s.epc == A).collect();
    assert!(a
        .iter()
        .all(|s| s.frames_unmatched == s.frames && !s.positive));
    assert_eq!(r.missed_roi_tags, vec![A.to_string()]);
}

#[test]
fn the_report_has_the_issue_s_keys() {
    let truth = conveyor_like();
    let frames: Vec<usize> = (0..25).collect();
    let mut results = track(0, A, &frames, 5, |_| 0.9, |_| xywh(BOX_A));
    results.extend(track(0, C, &frames, 5, |_| 0.3, |_| xywh(BOX_B)));
    let r = evaluate(&truth, &results, &settings(5));
    let v = serde_json::to_value(&r).unwrap();
    for key in [
        "method",
        "tpr_at_fpr_0_1",
        "localization_error",
        "operating_point",
        "events",
        "roc",
        "frames",
        "tags",
    ] {
        assert!(v.get(key).is_some(), "{key} missing");
    }
    let first = &v["roc"][0];
    assert!(first["threshold"].is_number() && first["tpr"].is_number() && first["fpr"].is_number());
    let back: Report = serde_json::from_value(v).unwrap();
    assert_eq!(back, r);
}

#[test]
fn an_empty_run_reports_nothing_and_says_so() {
    let truth = conveyor_like();
    let r = evaluate(&truth, &[], &settings(30));
    assert_eq!(r.segments.total, 0);
    assert_eq!(r.tpr_at_fpr_0_1, None);
    assert_eq!(r.localization_error, None);
    assert_eq!(r.undecided.len(), 3);
    assert_eq!(r.missed_roi_tags, vec![A.to_string()]);
}

#[test]
fn trajectories_are_paired_by_time_when_some_are_not_published() {
    let truth = conveyor_like();
    let frames: Vec<usize> = (0..10).collect();
    // The task publishes no trajectory for a decision without any proposal: drop the first
    // decision's (at sample 4). The trial at sample 9 must still get its own points.
    let mut results: Vec<TaskResult> = track(0, A, &frames, 5, |_| 0.9, |_| xywh(BOX_A))
        .into_iter()
        .filter(|r| !matches!(r, TaskResult::Trajectory(t) if t.utc_ns == ft(4)))
        .collect();
    results.extend(track(0, C, &frames, 5, |_| 0.1, |_| xywh(BOX_B)));
    let r = evaluate(&truth, &results, &settings(5));
    assert_eq!(r.results.identities_without_trajectory, 1);
    assert_eq!(r.results.trajectories_without_identity, 0);
    // Trial at 4: no points, every output wrong; trial at 9: its three points, all right.
    assert_eq!(r.localization_errors, vec![1.0, 0.0]);
    let second = r.trials.iter().filter(|s| s.epc == A).nth(1).unwrap();
    assert_eq!((second.t_utc_ns, second.points), (ft(9), 3));
}

#[test]
fn centre_choices_without_a_proposal_count_as_wrong_outputs() {
    let truth = conveyor_like();
    let frames: Vec<usize> = (0..10).collect();
    // The task leaves out the points whose centre had no proposal: drop frame 2's point from
    // every trajectory. The trial at 4 (points 1, 2, 3) keeps two: error 1 − 2/3.
    let mut results: Vec<TaskResult> = track(0, A, &frames, 5, |_| 0.9, |_| xywh(BOX_A))
        .into_iter()
        .map(|r| match r {
            TaskResult::Trajectory(mut t) => {
                t.points.retain(|p| p.utc_ns != ft(2));
                TaskResult::Trajectory(t)
            }
            other => other,
        })
        .collect();
    results.extend(track(0, C, &frames, 5, |_| 0.1, |_| xywh(BOX_B)));
    let r = evaluate(&truth, &results, &settings(5));
    assert_eq!(r.localization_errors.len(), 2);
    assert!((r.localization_errors[0] - 1.0 / 3.0).abs() < 1e-12);
    assert_eq!(r.localization_errors[1], 0.0);
    // Still one run: trials at 4 and 9.
    assert_eq!(tag(&r, A).segments, 2);
}

#[test]
fn the_operating_point_is_the_published_flags_against_the_truth_hand_counted() {
    let truth = conveyor_like();
    let frames: Vec<usize> = (0..25).collect();
    // A (inside the ROI throughout): decisions at k = 4..=24, flagged in (Γ̄ 0.9 > 0.5) for
    // k < 14: 10 of 21. B (outside): flagged for k < 10: 6 of 21. C (no box): never.
    let mut results = track(
        0,
        A,
        &frames,
        5,
        |k| if k < 14 { 0.9 } else { 0.4 },
        |_| xywh(BOX_A),
    );
    results.extend(track(
        0,
        B,
        &frames,
        5,
        |k| if k < 10 { 0.6 } else { 0.4 },
        |_| xywh(BOX_B),
    ));
    results.extend(track(0, C, &frames, 5, |_| 0.3, |_| xywh(BOX_B)));
    let s = EvalSettings {
        delta_roi: Some(0.5),
        ..settings(5)
    };
    let p = evaluate(&truth, &results, &s).operating_point;
    assert_eq!(p.delta_roi, Some(0.5));
    assert_eq!((p.identities, p.positives), (63, 21));
    assert_eq!(p.tpr, Some(10.0 / 21.0));
    assert_eq!(p.fpr, Some(6.0 / 42.0));
    assert_eq!(p.precision, Some(10.0 / 16.0));
    // Nothing published: nothing scored, no rate.
    let none = evaluate(&truth, &[], &s).operating_point;
    assert_eq!((none.identities, none.tpr, none.precision), (0, None, None));
}
