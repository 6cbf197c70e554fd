//! Tests of the tracker (see the parent module): a synthetic conveyor generated here with the
//! thesis' working phase model, the edge cases of the issue, the incremental window against a
//! batch recomputation by brute force, and "never NaN" as a property.

use super::*;
use crate::fusion::focus::observation::{Antenna, AntennaPhase};
use crate::fusion::focus::offsets::OffsetEntry;
use crate::fusion::focus::search::best_centre_proposal;
use crate::fusion::focus::search::tests::brute_force;
use crate::fusion::focus::RoiRule;
use crate::results::PixelBox;
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::f64::consts::{PI, TAU};

const C: f64 = 299_792_458.0;
const FRAME_NS: i64 = 33_333_333;

fn pair() -> AntennaPair {
    // Thesis Sec. 3.5.4: antennas 35 cm apart, 1.8 m above the belt; baseline along the belt.
    AntennaPair {
        first: Antenna {
            port: 1,
            position: Point3::new(-0.175, 0.0, 1.8),
        },
        second: Antenna {
            port: 2,
            position: Point3::new(0.175, 0.0, 1.8),
        },
    }
}

fn china(ch: u16) -> f64 {
    920.625e6 + 250e3 * f64::from(ch - 1)
}

/// Per-port hardware phase, linear in f (R420 notes), and the table a calibration would give.
fn hardware(port: u16, f: f64) -> f64 {
    let (tau, c0) = if port == 1 {
        (40.1e-9, 0.4)
    } else {
        (41.7e-9, 2.0)
    };
    TAU * f * tau + c0
}

fn table() -> PhaseOffsetTable {
    let mut t = PhaseOffsetTable::new();
    for port in [1, 2] {
        for ch in 1..=16 {
            let f = china(ch);
            t.insert(OffsetEntry {
                antenna: port,
                channel: ch,
                frequency_hz: f,
                offset_rad: hardware(port, f),
            })
            .unwrap();
        }
    }
    t
}

fn epc(n: u8) -> Epc {
    Epc::from_slice(&[0xE2, 0, n]).unwrap()
}

/// The reader's report of a tag at `x` on `port` (Eq. 3.7 forwards, then the R420's sign
/// reversal and random π, Eq. 3.5–3.6 forwards), with phase noise and a shared multipath phase.
fn read(
    x: &Point3<f64>,
    port: u16,
    ch: u16,
    phi_m: f64,
    rng: &mut ChaCha8Rng,
    noise: &Normal<f64>,
) -> AntennaPhase {
    let a = if port == 1 {
        pair().first
    } else {
        pair().second
    };
    let f = china(ch);
    let d = (x - a.position).norm();
    let rssi = -40.0 - 40.0 * d.log10();
    let truth = 4.0 * PI * f * d / C + hardware(port, f) + phi_m + noise.sample(rng);
    let pi = if rng.gen_bool(0.5) { PI } else { 0.0 };
    AntennaPhase {
        antenna: port,
        channel: ch,
        frequency_hz: f,
        phase_report_rad: (-truth + pi).rem_euclid(TAU),
        rssi_dbm: Some(rssi),
    }
}

fn obs(
    epc: Epc,
    x: &Point3<f64>,
    ch: u16,
    phi_m: f64,
    rng: &mut ChaCha8Rng,
    noise: &Normal<f64>,
) -> TagObservation {
    TagObservation {
        epc,
        first: Some(read(x, 1, ch, phi_m, rng, noise)),
        second: Some(read(x, 2, ch, phi_m, rng, noise)),
    }
}

fn proposal_at(x: Point3<f64>, id: f32) -> Proposal {
    Proposal {
        bbox: PixelBox {
            x: id * 100.0,
            y: 0.0,
            w: 50.0,
            h: 50.0,
        },
        world: x,
    }
}

fn setup(method: Method) -> FocusSetup {
    FocusSetup {
        params: FocusParams {
            // Between the in-ROI tag's Γ̄ and the outside tag's in the conveyor test below.
            roi_threshold: 0.998,
            ..FocusParams::default()
        },
        antennas: pair(),
        offsets: table(),
        method,
    }
}

/// Three boxes moving along the belt (x) at 0.18 m/s (the thesis' toy train) in lanes
/// y = −0.2, 0, 0.2; tag A rides on box 0; tag B is a false-positive tag standing 0.9 m off
/// the belt, outside the ROI; channels hop every 2 s; multipath varies slowly per tag.
struct Conveyor {
    rng: ChaCha8Rng,
    noise: Normal<f64>,
}

impl Conveyor {
    fn boxes(frame: i64) -> [Point3<f64>; 3] {
        let s = 0.18 * frame as f64 * FRAME_NS as f64 * 1e-9;
        [
            Point3::new(-0.30 + s, -0.2, 0.0),
            Point3::new(-0.12 + s, 0.0, 0.0),
            Point3::new(-0.45 + s, 0.2, 0.0),
        ]
    }

    fn frame(&mut self, k: i64) -> (Vec<Proposal>, Vec<TagObservation>) {
        let boxes = Self::boxes(k);
        let proposals = boxes
            .iter()
            .enumerate()
            .map(|(i, b)| proposal_at(*b, i as f32))
            .collect();
        let ch = 1 + ((k * FRAME_NS / 2_000_000_000) % 16) as u16;
        let t = k as f64 / 30.0;
        let a = obs(
            epc(1),
            &boxes[0],
            ch,
            0.6 + 0.3 * (0.5 * t).sin(),
            &mut self.rng,
            &self.noise,
        );
        let b = obs(
            epc(2),
            &Point3::new(0.1, 0.9, 0.4),
            ch,
            -1.0 + 0.2 * t,
            &mut self.rng,
            &self.noise,
        );
        (proposals, vec![a, b])
    }
}

#[test]
fn conveyor_tag_is_matched_to_its_box_and_the_outside_tag_is_not() {
    let mut tracker = FocusTracker::new(setup(Method::RfFocus)).unwrap();
    let mut world = Conveyor {
        rng: ChaCha8Rng::seed_from_u64(3),
        noise: Normal::new(0.0, 0.03).unwrap(),
    };
    let mut last_a = None;
    let mut a_min = f64::MAX;
    let mut b_scores = Vec::new();
    let mut b_in_roi = 0;
    let mut correct = 0usize;
    let mut steps = 0usize;
    for k in 0..150 {
        let (proposals, tags) = world.frame(k);
        for d in tracker.push_frame(k * FRAME_NS, &proposals, &tags) {
            assert_eq!(d.trajectory.len(), 28);
            if d.epc == epc(1) {
                for s in &d.trajectory {
                    steps += 1;
                    let k_step = s.t / FRAME_NS;
                    let truth = Conveyor::boxes(k_step)[0];
                    if s.proposal.is_some_and(|p| (p.world - truth).norm() < 1e-9) {
                        correct += 1;
                    }
                }
                a_min = a_min.min(d.score);
                last_a = Some(d);
            } else {
                b_in_roi += usize::from(d.in_roi);
                b_scores.push(d.score);
            }
        }
    }
    let a = last_a.expect("tag A got decisions");
    assert!(a.in_roi, "A: Γ̄ = {}", a.score);
    assert!(a_min > 0.998, "A's lowest Γ̄ = {a_min}");
    assert!(
        correct as f64 >= 0.9 * steps as f64,
        "A matched its box in {correct}/{steps} steps"
    );
    // B, which no box carries, still scores high: Γ ≥ 0.707 always, and the best of three
    // boxes per sample is often near 1 (see `score.rs`). Seen here: 0.979–0.996. The margin
    // to A is what δ_ROI must sit in.
    let b_max = b_scores.iter().copied().fold(0.0, f64::max);
    assert!(
        !b_scores.is_empty() && b_max < a_min,
        "B (outside) peaked at {b_max}, A's low {a_min}"
    );
    assert!(b_in_roi == 0, "B was put inside the ROI {b_in_roi} times");
    let c = tracker.counters();
    assert_eq!(c.frames, 150);
    assert_eq!(c.decisions as usize, 2 * (150 - 29));
    assert_eq!(
        c.one_antenna_only + c.missing_offset + c.infeasible_centres,
        0,
        "{c:?}"
    );
}

#[test]
fn snap_output_box_reports_the_object_not_its_part_and_leaves_the_scores_alone() {
    // The conveyor with a part of box 0 (a smaller proposal 1 cm off its centre, listed after
    // the boxes: proposals come most object-like first) that Eq. 3.39 may choose instead.
    let run = |snap: bool| {
        let mut s = setup(Method::RfFocus);
        s.params.snap_output_box = snap;
        let mut tracker = FocusTracker::new(s).unwrap();
        let mut world = Conveyor {
            rng: ChaCha8Rng::seed_from_u64(3),
            noise: Normal::new(0.0, 0.03).unwrap(),
        };
        let mut out = Vec::new();
        for k in 0..150 {
            let (mut proposals, tags) = world.frame(k);
            let part = Conveyor::boxes(k)[0] + Vector3::new(0.01, 0.0, 0.0);
            proposals.push(proposal_at(part, 3.0));
            out.extend(
                tracker
                    .push_frame(k * FRAME_NS, &proposals, &tags)
                    .into_iter()
                    .filter(|d| d.epc == epc(1)),
            );
        }
        out
    };
    let (plain, snapped) = (run(false), run(true));
    assert_eq!(plain.len(), snapped.len());
    let mut parts = 0;
    for (p, s) in plain.iter().zip(&snapped) {
        assert_eq!((p.score, p.in_roi), (s.score, s.in_roi));
        for (a, b) in p.trajectory.iter().zip(&s.trajectory) {
            let truth = Conveyor::boxes(a.t / FRAME_NS)[0];
            // Where the plain rule reports box 0 or its part, the snapped one reports box 0.
            if let (Some(pa), Some(pb)) = (a.proposal, b.proposal) {
                if (pa.world - truth).norm() < 0.02 {
                    assert!((pb.world - truth).norm() < 1e-9, "{pb:?}");
                    parts += usize::from((pa.world - truth).norm() > 1e-9);
                }
            }
        }
    }
    // The part was chosen at some steps (else the test shows nothing).
    assert!(parts > 0);
}

#[test]
fn a_tag_leaving_the_roi_keeps_its_object_and_loses_score() {
    // The ROI ends at x = 0: A's box 0 crosses it at frame 50, box 2 (no tag) at frame 75.
    // While A's window straddles the border, box 2 is wholly inside and box 0 partly outside;
    // the trajectory must stay on box 0 (the chain is chosen over all steps) while the score
    // falls as the ROI rule says.
    for rule in [RoiRule::Majority, RoiRule::OutsideIsMissing] {
        let mut s = setup(Method::RfFocusCoherent);
        s.params.roi_m = Some([-1.0, -1.0, 0.0, 1.0]);
        s.params.roi_rule = Some(rule);
        let mut tracker = FocusTracker::new(s).unwrap();
        assert_eq!(tracker.roi_rule(), rule);
        let mut world = Conveyor {
            rng: ChaCha8Rng::seed_from_u64(5),
            noise: Normal::new(0.0, 0.03).unwrap(),
        };
        let (mut scores, mut correct, mut steps) = (Vec::new(), 0usize, 0usize);
        for k in 0..95 {
            let (proposals, tags) = world.frame(k);
            for d in tracker.push_frame(k * FRAME_NS, &proposals, &tags) {
                if d.epc != epc(1) {
                    continue;
                }
                for s in &d.trajectory {
                    steps += 1;
                    let truth = Conveyor::boxes(s.t / FRAME_NS)[0];
                    if s.proposal.is_some_and(|p| (p.world - truth).norm() < 1e-9) {
                        correct += 1;
                    }
                }
                scores.push((k, d.score));
            }
        }
        assert!(
            correct as f64 >= 0.95 * steps as f64,
            "{rule:?}: A matched its box in {correct}/{steps} steps"
        );
        let at = |k: i64| scores.iter().find(|s| s.0 == k).map(|s| s.1).unwrap();
        // Frame 45: the window (frames 16–45) is wholly inside; frame 58: 22 of its 30 steps
        // (frames 29–50; at frame 50 the box is on the border, x = 0, which is inside);
        // frame 75: 5 (frames 46–50).
        let (full, most, few) = (at(45), at(58), at(75));
        assert!(full > 0.95, "{rule:?}: {full}");
        match rule {
            RoiRule::Majority => {
                // Half or more inside: the full score; below, 2·share of it.
                assert!((most - full).abs() < 0.05, "{rule:?}: {most} vs {full}");
                assert!(few < 2.0 * 5.0 / 30.0 + 1e-9, "{rule:?}: {few}");
            }
            RoiRule::OutsideIsMissing => {
                assert!(most < 22.0 / 30.0 + 1e-9 && most > 0.65, "{rule:?}: {most}");
                assert!(few < 5.0 / 30.0 + 1e-9, "{rule:?}: {few}");
            }
        }
    }
}

#[test]
fn a_longer_chain_window_keeps_the_score_window_and_the_object() {
    // chain_samples = 60 > N = 30: decisions start at the 30th sample as before, trajectories
    // keep N − 2 steps, and tag A still rides its box.
    let mut s = setup(Method::RfFocusCoherent);
    s.params.chain_samples = 60;
    let mut tracker = FocusTracker::new(s).unwrap();
    let mut world = Conveyor {
        rng: ChaCha8Rng::seed_from_u64(6),
        noise: Normal::new(0.0, 0.03).unwrap(),
    };
    let (mut decisions, mut correct, mut steps) = (0usize, 0usize, 0usize);
    for k in 0..120 {
        let (proposals, tags) = world.frame(k);
        for d in tracker.push_frame(k * FRAME_NS, &proposals, &tags) {
            assert_eq!(d.trajectory.len(), 28);
            // The steps are the last N samples' interior: frames k − 28 ..= k − 1.
            assert_eq!(d.trajectory.first().map(|s| s.t), Some((k - 28) * FRAME_NS));
            assert!((0.0..=1.0).contains(&d.score));
            decisions += 1;
            if d.epc == epc(1) {
                for s in &d.trajectory {
                    steps += 1;
                    let truth = Conveyor::boxes(s.t / FRAME_NS)[0];
                    if s.proposal.is_some_and(|p| (p.world - truth).norm() < 1e-9) {
                        correct += 1;
                    }
                }
            }
        }
    }
    assert_eq!(decisions, 2 * (120 - 29));
    assert!(
        correct as f64 >= 0.95 * steps as f64,
        "A matched its box in {correct}/{steps} steps"
    );
}

#[test]
fn every_method_runs_on_the_conveyor_and_reports_scores_in_range() {
    for method in Method::ALL {
        let mut tracker = FocusTracker::new(setup(method)).unwrap();
        let mut world = Conveyor {
            rng: ChaCha8Rng::seed_from_u64(4),
            noise: Normal::new(0.0, 0.03).unwrap(),
        };
        let mut n = 0;
        for k in 0..40 {
            let (p, t) = world.frame(k);
            for d in tracker.push_frame(k * FRAME_NS, &p, &t) {
                assert!((0.0..=1.0).contains(&d.score), "{method}: {}", d.score);
                n += 1;
            }
        }
        assert_eq!(n, 2 * 11, "{method}");
        assert_eq!(tracker.method(), method);
    }
}

#[test]
fn incremental_window_equals_batch_recomputation() {
    // Random proposals and random phases; after each decision, recompute Eq. 3.39–3.41 from
    // the frames kept here, by brute-force enumeration of every triple.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let noise = Normal::new(0.0, 0.5).unwrap();
    let params = FocusParams {
        samples: 6,
        reach_m: 0.15,
        ..FocusParams::default()
    };
    let mut tracker =
        FocusTracker::with_scorer(params, pair(), table(), Method::RfFocus.scorer()).unwrap();
    let mut history: Vec<(Vec<Proposal>, Vec<f64>)> = Vec::new();
    let scorer = Method::RfFocus.scorer();
    for k in 0..40i64 {
        let m = rng.gen_range(1..6);
        let proposals: Vec<Proposal> = (0..m)
            .map(|i| {
                proposal_at(
                    Point3::new(rng.gen_range(-0.3..0.3), rng.gen_range(-0.3..0.3), 0.0),
                    i as f32,
                )
            })
            .collect();
        let x = Point3::new(rng.gen_range(-0.3..0.3), rng.gen_range(-0.3..0.3), 0.0);
        let o = obs(epc(9), &x, 3, 0.0, &mut rng, &noise);
        // Scores as the tracker will compute them (the scorer itself is tested elsewhere).
        let sample = dual_sample(k, &o, &pair(), &table()).unwrap();
        let d: Vec<[f64; 2]> = proposals
            .iter()
            .map(|p| pair().distances(&p.world))
            .collect();
        let start = TrackStart {
            sample,
            distances: d.clone().into(),
        };
        let mut s = Vec::new();
        scorer
            .score(
                &ScoreInput {
                    sample: &sample,
                    distances: &d,
                    track_start: &start,
                },
                &mut s,
            )
            .unwrap();
        history.push((proposals.clone(), s));
        let out = tracker.push_frame(k, &proposals, &[o]);
        if history.len() < 6 {
            assert!(out.is_empty());
            continue;
        }
        assert_eq!(out.len(), 1);
        let dec = &out[0];
        let w = &history[history.len() - 6..];
        let mut sum = 0.0;
        for c in 1..5 {
            let f = |i: usize| FrameScores {
                proposals: &w[i].0,
                scores: &w[i].1,
            };
            let bf = brute_force(f(c - 1), f(c), f(c + 1), 0.15, 0.15);
            let step = &dec.trajectory[c - 1];
            match bf {
                None => assert!(step.proposal.is_none()),
                Some(best) => {
                    // The chosen centre's triple reaches the brute-force optimum.
                    let j = w[c]
                        .0
                        .iter()
                        .position(|p| Some(*p) == step.proposal)
                        .unwrap();
                    let dp = best_centre_proposal(f(c - 1), f(c), f(c + 1), 0.15, 0.15).unwrap();
                    assert_eq!(dp.index, j);
                    assert!((dp.triple_score - best).abs() < 1e-12);
                    sum += w[c].1[j];
                }
            }
        }
        assert!(
            (dec.score - sum / 4.0).abs() < 1e-12,
            "{} vs {}",
            dec.score,
            sum / 4.0
        );
    }
}

#[test]
fn bad_input_is_skipped_and_counted_not_fatal() {
    let mut tracker = FocusTracker::new(setup(Method::RfFocus)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let noise = Normal::new(0.0, 0.01).unwrap();
    let x = Point3::new(0.0, 0.0, 0.0);
    let good = obs(epc(1), &x, 2, 0.0, &mut rng, &noise);
    let props = [proposal_at(x, 0.0)];

    // No proposals: nothing used, counted.
    assert!(tracker.push_frame(0, &[], &[good]).is_empty());
    // Only non-finite proposals: the same.
    let nan = Proposal {
        world: Point3::new(f64::NAN, 0.0, 0.0),
        ..props[0]
    };
    let huge = Proposal {
        world: Point3::new(1e300, 0.0, 0.0),
        ..props[0]
    };
    assert!(tracker.push_frame(1, &[nan, huge], &[good]).is_empty());
    // One antenna only.
    let mut one = good;
    one.second = None;
    tracker.push_frame(2, &props, &[one]);
    // Channel missing from the table (17 is not a China channel in the table).
    let mut off = good;
    for a in [&mut off.first, &mut off.second] {
        if let Some(a) = a.as_mut() {
            a.channel = 17;
        }
    }
    tracker.push_frame(3, &props, &[off]);
    // The two antennas on different channels.
    let mut hop = good;
    if let Some(a) = hop.second.as_mut() {
        a.channel = 3;
        a.frequency_hz = china(3);
    }
    tracker.push_frame(4, &props, &[hop]);
    // Duplicated EPC in one frame, then a sample older than the last.
    tracker.push_frame(10, &props, &[good, good]);
    tracker.push_frame(9, &props, &[good]);
    // Non-finite phase.
    let mut bad = good;
    if let Some(a) = bad.first.as_mut() {
        a.phase_report_rad = f64::INFINITY;
    }
    tracker.push_frame(11, &props, &[bad]);

    let c = tracker.counters();
    assert_eq!(c.frames, 8);
    assert_eq!(c.frames_without_proposals, 2);
    assert_eq!(c.proposals_rejected, 2);
    assert_eq!(c.one_antenna_only, 1);
    assert_eq!(c.missing_offset, 1);
    assert_eq!(c.channel_mismatch, 1);
    assert_eq!(c.duplicate_observations, 1);
    assert_eq!(c.out_of_order, 1);
    assert_eq!(c.invalid_value, 1);
    assert_eq!(tracker.tracked_tags(), 1);
}

#[test]
fn a_point_at_an_antenna_and_tracks_that_expire_or_overflow() {
    let mut params = FocusParams {
        samples: 3,
        max_tags: 2,
        ..FocusParams::default()
    };
    params.forget_after_ns = 100;
    let mut tracker = FocusTracker::new(FocusSetup {
        params,
        ..setup(Method::RssiDiff)
    })
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let noise = Normal::new(0.0, 0.01).unwrap();
    // A proposal exactly at antenna 1: distances 0 and 0.35. RSSI differencing is undefined
    // there (score 0), never NaN.
    let at = pair().first.position;
    let props = [proposal_at(at, 0.0), proposal_at(Point3::origin(), 1.0)];
    let o = obs(epc(1), &Point3::origin(), 1, 0.0, &mut rng, &noise);
    let mut last = Vec::new();
    for t in 0..3 {
        last = tracker.push_frame(t, &props, &[o]);
    }
    assert_eq!(last.len(), 1);
    assert!(last[0].score.is_finite());
    // Two more tags: the third pushes out the longest-unseen.
    tracker.push_frame(
        3,
        &props,
        &[obs(epc(2), &Point3::origin(), 1, 0.0, &mut rng, &noise)],
    );
    tracker.push_frame(
        4,
        &props,
        &[obs(epc(3), &Point3::origin(), 1, 0.0, &mut rng, &noise)],
    );
    assert_eq!(tracker.counters().tracks_evicted, 1);
    assert_eq!(tracker.tracked_tags(), 2);
    // Silence past forget_after_ns: every track expires.
    tracker.push_frame(1_000, &props, &[]);
    assert_eq!(tracker.tracked_tags(), 0);
    assert_eq!(tracker.counters().tracks_expired, 2);
}

#[test]
fn setup_errors_are_clear() {
    let mut s = setup(Method::RfFocus);
    s.params.samples = 2;
    s.params.reach_m = f64::NAN;
    match FocusTracker::new(s) {
        Err(FocusError::InvalidParams(p)) => {
            assert_eq!(p.len(), 2, "{p:?}");
            assert!(p[0].contains("samples") && p[1].contains("reach_m"));
        }
        other => panic!("{other:?}"),
    }
    let mut s = setup(Method::RfFocus);
    s.antennas.second.position = s.antennas.first.position;
    assert!(matches!(
        FocusTracker::new(s),
        Err(FocusError::Geometry(GeometryError::Coincident(1, 2)))
    ));
    // A method that needs the calibration, with an empty table: refused at start.
    let mut s = setup(Method::TagVision);
    s.offsets = PhaseOffsetTable::new();
    let e = FocusTracker::new(s).unwrap_err();
    assert!(e.to_string().contains("calibration"), "{e}");
    // One that does not: fine.
    let mut s = setup(Method::TellMeWhatISee);
    s.offsets = PhaseOffsetTable::new();
    assert!(FocusTracker::new(s).is_ok());
}

#[test]
fn reach_grows_with_the_time_step_only_when_asked() {
    assert_eq!(reach_bound(0.08, 0.0, 1_000_000_000), 0.08);
    assert!((reach_bound(0.08, 1.0, 500_000_000) - 0.5).abs() < 1e-12);
    assert_eq!(reach_bound(0.08, 1.0, -5), 0.08);
    let _ = Vector3::<f64>::x();
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        -1.0e3f64..1.0e3,
        proptest::num::f64::NORMAL,
        Just(0.0),
        Just(f64::MAX),
        Just(f64::MIN_POSITIVE),
    ]
}

fn any_phase() -> impl Strategy<Value = Option<AntennaPhase>> {
    proptest::option::of(
        (
            1u16..4,
            1u16..18,
            any_f64(),
            any_f64(),
            proptest::option::of(any_f64()),
        )
            .prop_map(|(antenna, channel, f, phase, rssi)| AntennaPhase {
                antenna,
                channel,
                // Half the time a real China frequency, so that some samples get through.
                frequency_hz: if f > 0.0 { china(channel.min(16)) } else { f },
                phase_report_rad: phase,
                rssi_dbm: rssi,
            }),
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn no_output_is_nan_for_finite_inputs(
        frames in proptest::collection::vec(
            (
                proptest::collection::vec((any_f64(), any_f64(), any_f64()), 0..5),
                proptest::collection::vec((0u8..3, any_phase(), any_phase()), 0..4),
            ),
            1..12,
        ),
        method in 0usize..4,
    ) {
        let params = FocusParams { samples: 3, max_speed_mps: 1.0, ..FocusParams::default() };
        let mut tracker = FocusTracker::new(FocusSetup { params, ..setup(Method::ALL[method]) }).unwrap();
        for (k, (props, tags)) in frames.iter().enumerate() {
            let proposals: Vec<Proposal> = props.iter().map(|&(x, y, z)| proposal_at(Point3::new(x, y, z), 0.0)).collect();
            let tags: Vec<TagObservation> = tags.iter().map(|&(e, first, second)| TagObservation { epc: epc(e), first, second }).collect();
            for d in tracker.push_frame(k as i64 * FRAME_NS, &proposals, &tags) {
                prop_assert!(d.score.is_finite() && (0.0..=1.0).contains(&d.score));
                for s in &d.trajectory {
                    prop_assert!(s.score.is_finite());
                    if let Some(p) = s.proposal {
                        prop_assert!(p.world.iter().all(|c| c.is_finite()));
                    }
                }
            }
        }
    }
}
