//! Scoring the ROI events (`roi_events`, [`crate::fusion::focus::events`]) against the truth,
//! per object pass: what an integrator who acts once per box would get right and wrong.
//!
//! - A **truth pass** is a run of consecutive truth frames in which an object carrying the tag
//!   is inside the ROI (`ObjectTruth::in_roi`, the box centre in the ROI); one per (object,
//!   EPC, run). Tags the task does not look at (its EPC prefixes) have none.
//! - An **entered** event is correct when a truth pass of its EPC overlaps the window its
//!   decision summarises: `[t − W, t]` with `W` = N samples at the session's median frame
//!   interval (Γ̄ of Eq. 3.41 is a mean over those N samples, and the trials of
//!   [`super::segments`] label a window the same way). Each truth pass takes at most one
//!   entered event (the first); a second one for the same pass is a duplicate, counted wrong.
//! - `precision` = correct entered / entered; `recall` = truth passes with a correct entered /
//!   truth passes. Left events are counted, not scored.

use serde::{Deserialize, Serialize};

use crate::model::Timestamp;
use crate::results::{RoiEvent, RoiEventKind};
use crate::sim::truth::Truth;

/// One run of frames in which an object carrying `epc` is inside the ROI.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TruthPass {
    /// Lower-case hex.
    pub epc: String,
    /// The object.
    pub object: u32,
    /// First frame inside, UTC ns.
    pub start_ns: Timestamp,
    /// Last frame inside, UTC ns.
    pub end_ns: Timestamp,
}

/// The events' scores.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct EventScores {
    /// Truth passes of the tags the task looks at.
    pub passes: usize,
    /// Entered events.
    pub entered: usize,
    /// Left events.
    pub left: usize,
    /// Entered events matched to a truth pass.
    pub correct: usize,
    /// `correct / entered`; `None` without entered events.
    pub precision: Option<f64>,
    /// `correct / passes`; `None` without truth passes.
    pub recall: Option<f64>,
    /// `W`, the decision window an entered event is matched over (ns).
    pub window_ns: i64,
}

/// The truth passes of `truth` for the EPCs `selects` accepts, in time order of their start.
pub fn truth_passes(truth: &Truth, selects: impl Fn(&str) -> bool) -> Vec<TruthPass> {
    let mut frames: Vec<&crate::sim::truth::FrameTruth> = truth.frames.iter().collect();
    frames.sort_by_key(|f| f.t_utc_ns);
    // (object, epc) -> the open pass.
    let mut open: std::collections::BTreeMap<(u32, String), TruthPass> = Default::default();
    let mut out = Vec::new();
    for f in frames {
        let mut inside: std::collections::BTreeSet<(u32, String)> = Default::default();
        for o in f.objects.iter().filter(|o| o.in_roi) {
            for e in o.epcs.iter().map(|e| e.to_ascii_lowercase()) {
                if selects(&e) {
                    inside.insert((o.id, e));
                }
            }
        }
        let ended: Vec<(u32, String)> = open
            .keys()
            .filter(|k| !inside.contains(*k))
            .cloned()
            .collect();
        for k in ended {
            if let Some(p) = open.remove(&k) {
                out.push(p);
            }
        }
        for (object, epc) in inside {
            open.entry((object, epc.clone()))
                .and_modify(|p| p.end_ns = f.t_utc_ns)
                .or_insert(TruthPass {
                    epc,
                    object,
                    start_ns: f.t_utc_ns,
                    end_ns: f.t_utc_ns,
                });
        }
    }
    out.extend(open.into_values());
    out.sort_by(|a, b| (a.start_ns, &a.epc).cmp(&(b.start_ns, &b.epc)));
    out
}

/// The median interval between consecutive truth frames (ns); `None` with fewer than two.
pub fn median_frame_interval_ns(truth: &Truth) -> Option<i64> {
    let mut t: Vec<i64> = truth.frames.iter().map(|f| f.t_utc_ns).collect();
    t.sort_unstable();
    let mut d: Vec<i64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    if d.is_empty() {
        return None;
    }
    d.sort_unstable();
    Some(d[d.len() / 2])
}

/// One pass as the task reported it, judged: a row of the demo's table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRow {
    /// The task's pass number.
    pub pass: u32,
    /// Lower-case hex.
    pub epc: String,
    /// When it entered, UTC ns.
    pub entered_ns: Timestamp,
    /// When it left (its Left event), if it did.
    pub left_ns: Option<Timestamp>,
    /// Where it entered (belt plane, world frame, m).
    pub entered_m: [f64; 3],
    /// Where it was last seen inside (the Left event's position), if it left.
    pub left_m: Option<[f64; 3]>,
    /// The Left event's confidence (mean Γ̄ inside), else the Entered event's.
    pub confidence: f64,
    /// The truth object of the pass it matched, when correct.
    pub object: Option<u32>,
    /// Matched to a truth pass (module doc).
    pub correct: bool,
}

/// For each entered event of `entered` (sorted by time), the index of the truth pass it
/// matches, if any (module doc).
fn match_entered(
    passes: &[TruthPass],
    entered: &[&RoiEvent],
    window_ns: i64,
) -> Vec<Option<usize>> {
    let mut taken = vec![false; passes.len()];
    entered
        .iter()
        .map(|e| {
            let hex = e.epc.to_hex();
            let from = e.utc_ns.saturating_sub(window_ns);
            let hit = passes.iter().enumerate().position(|(i, p)| {
                !taken[i] && p.epc == hex && p.start_ns <= e.utc_ns && p.end_ns >= from
            });
            if let Some(i) = hit {
                taken[i] = true;
            }
            hit
        })
        .collect()
}

/// The entered events of `events`, sorted by time.
fn entered_of(events: &[RoiEvent]) -> Vec<&RoiEvent> {
    let mut entered: Vec<&RoiEvent> = events
        .iter()
        .filter(|e| e.kind == RoiEventKind::Entered)
        .collect();
    entered.sort_by_key(|e| e.utc_ns);
    entered
}

/// One row per entered event (its Left joined by task and pass), judged against `passes`.
pub fn event_rows(passes: &[TruthPass], events: &[RoiEvent], window_ns: i64) -> Vec<EventRow> {
    let entered = entered_of(events);
    let matched = match_entered(passes, &entered, window_ns);
    entered
        .iter()
        .zip(matched)
        .map(|(e, m)| {
            let left = events
                .iter()
                .find(|l| l.kind == RoiEventKind::Left && l.task == e.task && l.pass == e.pass);
            EventRow {
                pass: e.pass,
                epc: e.epc.to_hex(),
                entered_ns: e.utc_ns,
                left_ns: left.map(|l| l.utc_ns),
                entered_m: e.position_m,
                left_m: left.map(|l| l.position_m),
                confidence: left.map_or(e.confidence, |l| l.confidence),
                object: m.and_then(|i| passes.get(i)).map(|p| p.object),
                correct: m.is_some(),
            }
        })
        .collect()
}

/// `rows` as a fixed-width text table (times in seconds from `start_ns`, the session start),
/// with a last line of the scores: what `make demo` prints.
pub fn table_text(rows: &[EventRow], scores: &EventScores, start_ns: Timestamp) -> String {
    let secs = |t: Timestamp| (t - start_ns) as f64 / 1e9;
    let mut s = format!(
        "{:>4}  {:<24}  {:>8}  {:>8}  {:>15}  {:>5}  {}\n",
        "pass", "EPC", "entered", "left", "entered at x,y", "conf", "against the truth"
    );
    for r in rows {
        let left = r
            .left_ns
            .map_or_else(|| "-".to_owned(), |t| format!("{:.2} s", secs(t)));
        let truth = match r.object {
            Some(o) => format!("right (object {o})"),
            None => "WRONG (no box of this tag in the ROI)".to_owned(),
        };
        s.push_str(&format!(
            "{:>4}  {:<24}  {:>6.2} s  {:>8}  {:>6.2},{:>6.2} m  {:>5.3}  {}\n",
            r.pass,
            r.epc,
            secs(r.entered_ns),
            left,
            r.entered_m[0],
            r.entered_m[1],
            r.confidence,
            truth
        ));
    }
    let pct = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{:.1} %", 100.0 * v));
    s.push_str(&format!(
        "{} entered ({} right), {} left; truth: {} object passes through the ROI; precision {}, recall {}\n",
        scores.entered,
        scores.correct,
        scores.left,
        scores.passes,
        pct(scores.precision),
        pct(scores.recall)
    ));
    s
}

/// Scores `events` against `passes` with decision window `window_ns` (module doc).
pub fn score_events(passes: &[TruthPass], events: &[RoiEvent], window_ns: i64) -> EventScores {
    scores_of(
        &event_rows(passes, events, window_ns),
        passes,
        events,
        window_ns,
    )
}

/// The scores of `rows` ([`event_rows`] of the same `passes` and `events`): the matching is
/// done once, there.
pub fn scores_of(
    rows: &[EventRow],
    passes: &[TruthPass],
    events: &[RoiEvent],
    window_ns: i64,
) -> EventScores {
    let correct = rows.iter().filter(|r| r.correct).count();
    let ratio = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
    EventScores {
        passes: passes.len(),
        entered: rows.len(),
        left: events
            .iter()
            .filter(|e| e.kind == RoiEventKind::Left)
            .count(),
        correct,
        precision: ratio(correct, rows.len()),
        recall: ratio(correct, passes.len()),
        window_ns,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Epc;
    use crate::sim::truth::{FrameTruth, ObjectTruth, TRUTH_FORMAT_VERSION};

    const A: &str = "e28011700000020a00000001";
    const B: &str = "e28011700000020a00000002";
    const S: i64 = 1_000_000_000;

    /// Ten frames a second for 10 s; object 1 (tag A) inside during 1.0-2.0 s and again
    /// 5.0-5.5 s; object 2 (tag B) inside 3.0-4.0 s.
    fn truth() -> Truth {
        let inside = |id: u32, t: i64| match id {
            1 => (S..=2 * S).contains(&t) || (5 * S..=5 * S + S / 2).contains(&t),
            _ => (3 * S..=4 * S).contains(&t),
        };
        let frames = (0..100)
            .map(|i| {
                let t = i * S / 10;
                FrameTruth {
                    index: i as u64,
                    t_utc_ns: t,
                    objects: [(1, A), (2, B)]
                        .into_iter()
                        .map(|(id, e)| ObjectTruth {
                            id,
                            epcs: vec![e.to_ascii_uppercase()],
                            bbox: None,
                            world_position: [0.0; 3],
                            in_roi: inside(id, t),
                        })
                        .collect(),
                }
            })
            .collect();
        Truth {
            version: TRUTH_FORMAT_VERSION,
            scene: "hand-made".into(),
            seed: 0,
            start_utc_ns: 0,
            frames,
            tags: Vec::new(),
            arrays: Vec::new(),
            camera_path: Vec::new(),
        }
    }

    fn ev(epc: &str, t: i64, kind: RoiEventKind) -> RoiEvent {
        RoiEvent {
            task: 0,
            utc_ns: t,
            epc: Epc::from_hex(epc).expect("hex"),
            kind,
            pass: 1,
            position_m: [0.0; 3],
            confidence: 0.9,
            decisions: 1,
        }
    }

    #[test]
    fn passes_are_the_runs_inside_per_object_and_tag() {
        let p = truth_passes(&truth(), |_| true);
        let spans: Vec<(&str, i64, i64)> = p
            .iter()
            .map(|p| (p.epc.as_str(), p.start_ns, p.end_ns))
            .collect();
        assert_eq!(
            spans,
            [(A, S, 2 * S), (B, 3 * S, 4 * S), (A, 5 * S, 5 * S + S / 2)]
        );
        assert!(truth_passes(&truth(), |e| e == B)
            .iter()
            .all(|p| p.epc == B));
        assert_eq!(median_frame_interval_ns(&truth()), Some(S / 10));
    }

    #[test]
    fn entered_events_are_matched_once_per_pass_within_the_window_hand_counted() {
        let t = truth();
        let passes = truth_passes(&t, |_| true);
        use RoiEventKind::{Entered, Left};
        let events = [
            ev(A, 1_500_000_000, Entered), // A's first pass: correct
            ev(A, 1_800_000_000, Entered), // A's first pass again: a duplicate, wrong
            ev(A, 2_700_000_000, Left),    // counted, not scored
            ev(B, 4_900_000_000, Entered), // 0.9 s after B's pass ended: inside W = 1 s, correct
            ev(B, 7_000_000_000, Entered), // no pass of B near: wrong
            ev(A, 4_000_000_000, Entered), // before A's second pass started: wrong
        ];
        let s = score_events(&passes, &events, S);
        assert_eq!((s.passes, s.entered, s.left, s.correct), (3, 5, 1, 2));
        assert_eq!(s.precision, Some(2.0 / 5.0));
        assert_eq!(s.recall, Some(2.0 / 3.0));
        // With a window of 0.5 s the late one for B misses.
        assert_eq!(score_events(&passes, &events, S / 2).correct, 1);
        assert_eq!(score_events(&[], &[], S).recall, None);
        let rows = event_rows(&passes, &events, S);
        assert_eq!(rows.len(), 5);
        assert_eq!((rows[0].object, rows[0].correct), (Some(1), true));
        // The Left (pass 1 of task 0) is joined to every entered of pass 1 here: all carry 1.
        assert_eq!(rows[0].left_ns, Some(2_700_000_000));
        assert!(!rows[1].correct && rows[1].object.is_none());
    }
}
