//! Per-frame cost of the RF-Focus tracker (`tagsight::fusion::focus`), the workload:
//! 10 proposals and 15 tags in view per frame, N = 30 fusion samples, windows full (steady
//! state). Also the two kernels: Γ (Eq. 3.38) for one tag against 10 proposals, and one
//! centre choice (Eq. 3.39) over 10 × 10 × 10 proposals.
//!
//! `cargo bench --bench focus` (results in docs/BENCHMARKS.md).

use std::f64::consts::{PI, TAU};
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tagsight::fusion::focus::observation::{AntennaSample, DualSample};
use tagsight::fusion::focus::score::RfFocus;
use tagsight::fusion::focus::scorer::{MatchScorer, ScoreInput, TrackStart};
use tagsight::fusion::focus::search::{best_centre_proposal, FrameScores};
use tagsight::fusion::focus::{
    Antenna, AntennaPair, AntennaPhase, FocusParams, FocusSetup, FocusTracker, Method, OffsetEntry,
    PhaseOffsetTable, Proposal, TagObservation,
};
use tagsight::model::Epc;
use tagsight::results::PixelBox;

const FRAME_NS: i64 = 33_333_333;
const PROPOSALS: usize = 10;
const TAGS: usize = 15;
const FRAMES: usize = 300;

fn pair() -> AntennaPair {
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

fn freq(ch: u16) -> f64 {
    920.625e6 + 250e3 * f64::from(ch - 1)
}

fn table() -> PhaseOffsetTable {
    let mut t = PhaseOffsetTable::new();
    for antenna in [1, 2] {
        for channel in 1..=16 {
            t.insert(OffsetEntry {
                antenna,
                channel,
                frequency_hz: freq(channel),
                offset_rad: 0.3 * f64::from(channel) + f64::from(antenna),
            })
            .expect("finite");
        }
    }
    t
}

/// Ten boxes moving along the belt, fifteen tags (ten on boxes, five standing outside), reads
/// from Eq. 3.7 with the reader's sign reversal; values matter only to keep the work realistic.
fn frames() -> Vec<(Vec<Proposal>, Vec<TagObservation>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let pair = pair();
    (0..FRAMES)
        .map(|k| {
            let s = 0.18 * k as f64 / 30.0;
            let boxes: Vec<Point3<f64>> = (0..PROPOSALS)
                .map(|i| Point3::new(-0.3 + s + 0.05 * i as f64, -0.25 + 0.05 * i as f64, 0.0))
                .collect();
            let proposals = boxes
                .iter()
                .map(|&world| Proposal {
                    bbox: PixelBox {
                        x: 10.0,
                        y: 10.0,
                        w: 40.0,
                        h: 40.0,
                    },
                    world,
                })
                .collect();
            let ch = 1 + ((k / 60) % 16) as u16;
            let tags = (0..TAGS)
                .map(|t| {
                    let x = boxes.get(t).copied().unwrap_or(Point3::new(0.5, 1.0, 0.3));
                    let mut read = |a: &Antenna| {
                        let d = (x - a.position).norm();
                        let phase =
                            4.0 * PI * freq(ch) * d / 299_792_458.0 + rng.gen_range(-0.05..0.05);
                        AntennaPhase {
                            antenna: a.port,
                            channel: ch,
                            frequency_hz: freq(ch),
                            phase_report_rad: (-phase).rem_euclid(TAU),
                            rssi_dbm: Some(-55.0),
                        }
                    };
                    TagObservation {
                        epc: Epc::from_slice(&[0xE2, 0x80, t as u8]).expect("short"),
                        first: Some(read(&pair.first)),
                        second: Some(read(&pair.second)),
                    }
                })
                .collect();
            (proposals, tags)
        })
        .collect()
}

fn per_frame(c: &mut Criterion) {
    let data = frames();
    let mut group = c.benchmark_group("focus");
    for method in Method::ALL {
        let mut tracker = FocusTracker::new(FocusSetup {
            params: FocusParams {
                samples: 30,
                ..FocusParams::default()
            },
            antennas: pair(),
            offsets: table(),
            method,
        })
        .expect("valid setup");
        let mut k = 0usize;
        // Fill every window first.
        for _ in 0..40 {
            let (p, t) = &data[k % FRAMES];
            black_box(tracker.push_frame(k as i64 * FRAME_NS, p, t));
            k += 1;
        }
        assert_eq!(tracker.tracked_tags(), TAGS);
        group.bench_function(
            format!("push_frame_10_proposals_15_tags_n30/{method}"),
            |b| {
                b.iter(|| {
                    let (p, t) = &data[k % FRAMES];
                    let out = tracker.push_frame(k as i64 * FRAME_NS, black_box(p), black_box(t));
                    k += 1;
                    assert_eq!(out.len(), TAGS);
                    out
                })
            },
        );
    }
    group.finish();
}

fn kernels(c: &mut Criterion) {
    let pair = pair();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let props: Vec<Proposal> = (0..PROPOSALS)
        .map(|_| Proposal {
            bbox: PixelBox::default(),
            world: Point3::new(rng.gen_range(-0.3..0.3), rng.gen_range(-0.3..0.3), 0.0),
        })
        .collect();
    let distances: Vec<[f64; 2]> = props.iter().map(|p| pair.distances(&p.world)).collect();
    let a = AntennaSample {
        channel: 1,
        frequency_hz: 920.625e6,
        phase_rad: 1.0,
        offset_rad: Some(0.2),
        rssi_dbm: None,
    };
    let sample = DualSample {
        t: 0,
        antennas: [
            a,
            AntennaSample {
                phase_rad: 2.0,
                ..a
            },
        ],
    };
    let start = TrackStart {
        sample,
        distances: distances.clone().into(),
    };
    let mut out = Vec::with_capacity(PROPOSALS);
    c.bench_function("focus/gamma_eq_3_38_one_tag_10_proposals", |b| {
        b.iter(|| {
            let input = ScoreInput {
                sample: black_box(&sample),
                distances: &distances,
                track_start: &start,
            };
            RfFocus.score(&input, &mut out).expect("offsets present");
            black_box(&out);
        })
    });
    let scores: Vec<Vec<f64>> = (0..3)
        .map(|_| (0..PROPOSALS).map(|_| rng.gen_range(0.7..1.0)).collect())
        .collect();
    c.bench_function("focus/centre_choice_eq_3_39_m10", |b| {
        b.iter(|| {
            let f = |i: usize| FrameScores {
                proposals: &props,
                scores: &scores[i],
            };
            black_box(best_centre_proposal(
                f(0),
                f(1),
                f(2),
                black_box(0.0812),
                0.0812,
            ))
        })
    });
}

criterion_group!(benches, per_frame, kernels);
criterion_main!(benches);
