//! ROI events (issue 12 item 8; ours, not the thesis'): what an integrator beside a conveyor
//! acts on. The focus task decides every frame whether a tag is inside the ROI (Γ̄ against the
//! configured δ_ROI, Eq. 3.41); a sorter wants one answer per box: "EPC e entered the ROI on
//! pass p at time t, here, with this confidence", and later "it left". This module turns the
//! per-frame decisions into those events, once per pass, with no thresholds of its own beyond
//! the two time rules below.
//!
//! - A **pass** of a tag is a run of its decisions with no gap longer than
//!   [`RoiEventParams::pass_gap_ns`] (the tracker decides on every sample while it follows the
//!   tag; a gap means the tag was lost: out of the reading zone or out of view).
//! - **Entered**: the first decision of a pass with `in_roi` (the task's own flag at its
//!   δ_ROI) and an object box (a position to report). At most one per pass: a pass that
//!   flickers in and out of the ROI is still one box.
//! - **Left**: after an Entered, the first of [`RoiEventParams::leave_after`] consecutive
//!   decisions without `in_roi`, or the pass's end (its last decision, when the gap rule or the
//!   end of input closes it). Its position is the last decision's inside the ROI, its
//!   confidence the mean Γ̄ of the pass's decisions inside.
//!
//! Pure state over plain data: the task actor feeds decisions and the clock in, and publishes
//! what comes out.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::model::{Epc, Timestamp};

/// The time rules (module doc). Both assumed, not tuned on any session: a tag read at the
/// R420's rates is decided several times a second while tracked, so a second without a
/// decision means the tag is gone; ten frames (1/3 s at 30 fps) without `in_roi` after being
/// in is a box that has moved out rather than one noisy frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RoiEventParams {
    /// A pass ends after this long without a decision about its tag (ns).
    pub pass_gap_ns: i64,
    /// Consecutive decisions without `in_roi` after which an entered tag has left.
    pub leave_after: u32,
}

impl Default for RoiEventParams {
    fn default() -> Self {
        Self {
            pass_gap_ns: 1_000_000_000,
            leave_after: 10,
        }
    }
}

/// Which way a tag crossed the ROI's border.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoiEventKind {
    /// It is inside now.
    Entered,
    /// It was inside and is no longer.
    Left,
}

/// One event of a pass (the task adds its id: [`crate::results::RoiEvent`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PassEvent {
    /// The tag.
    pub epc: Epc,
    /// The deciding frame's time (Entered), or the last frame inside with a box (Left).
    pub utc_ns: Timestamp,
    /// Entered or left.
    pub kind: RoiEventKind,
    /// The pass: numbered from 1 in the order tags entered, per task; an Entered and its Left
    /// share it.
    pub pass: u32,
    /// The object's point on the belt plane at `utc_ns` (world frame, m).
    pub position_m: [f64; 3],
    /// Γ̄ of the deciding decision (Entered), or the mean Γ̄ of the pass's decisions inside
    /// the ROI (Left); in [0, 1].
    pub confidence: f64,
    /// Decisions inside the ROI behind it (1 for Entered).
    pub decisions: u32,
}

/// One decision as the events see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecisionPoint {
    /// The tag.
    pub epc: Epc,
    /// The decision's frame time.
    pub t: Timestamp,
    /// The task's flag at its δ_ROI.
    pub in_roi: bool,
    /// Γ̄.
    pub score: f64,
    /// The object's point on the belt plane, when the decision has a box.
    pub position_m: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Copy)]
struct Pass {
    last_t: Timestamp,
    /// Set by the Entered event.
    entered: Option<u32>,
    /// The Left event has been sent.
    left: bool,
    outs_in_a_row: u32,
    last_in_t: Timestamp,
    last_in_position: [f64; 3],
    score_sum: f64,
    inside: u32,
}

/// The per-task event state (module doc).
#[derive(Debug, Clone, Default)]
pub struct RoiEvents {
    params: RoiEventParams,
    next_pass: u32,
    passes: BTreeMap<Epc, Pass>,
}

impl RoiEvents {
    /// No pass open yet.
    pub fn new(params: RoiEventParams) -> Self {
        Self {
            params,
            next_pass: 1,
            passes: BTreeMap::new(),
        }
    }

    /// Passes open (tags decided about within the gap).
    pub fn open_passes(&self) -> usize {
        self.passes.len()
    }

    /// A decision in; events out. Decisions of one tag come in time order (the tracker's).
    pub fn on_decision(&mut self, d: &DecisionPoint, out: &mut Vec<PassEvent>) {
        if let Some(p) = self.passes.get(&d.epc).copied() {
            if d.t.saturating_sub(p.last_t) > self.params.pass_gap_ns {
                self.close(d.epc, out);
            }
        }
        let p = self.passes.entry(d.epc).or_insert(Pass {
            last_t: d.t,
            entered: None,
            left: false,
            outs_in_a_row: 0,
            last_in_t: d.t,
            last_in_position: [0.0; 3],
            score_sum: 0.0,
            inside: 0,
        });
        p.last_t = d.t;
        if p.left {
            return;
        }
        if d.in_roi {
            // Inside without a box: it counts towards the confidence once entered, but
            // neither enters nor moves the reported position.
            if p.entered.is_some() {
                p.outs_in_a_row = 0;
                p.score_sum += d.score;
                p.inside += 1;
            }
            let Some(position) = d.position_m else {
                return;
            };
            p.last_in_t = d.t;
            p.last_in_position = position;
            if p.entered.is_none() {
                p.outs_in_a_row = 0;
                p.score_sum += d.score;
                p.inside += 1;
                let pass = self.next_pass;
                self.next_pass = self.next_pass.wrapping_add(1).max(1);
                p.entered = Some(pass);
                out.push(PassEvent {
                    epc: d.epc,
                    utc_ns: d.t,
                    kind: RoiEventKind::Entered,
                    pass,
                    position_m: position,
                    confidence: d.score,
                    decisions: 1,
                });
            }
        } else if p.entered.is_some() {
            p.outs_in_a_row += 1;
            if p.outs_in_a_row >= self.params.leave_after {
                p.left = true;
                out.push(left_event(d.epc, p));
            }
        }
    }

    /// The clock in: passes whose tag has not been decided about for longer than the gap end
    /// (a Left for those that entered and have not left).
    pub fn on_time(&mut self, t: Timestamp, out: &mut Vec<PassEvent>) {
        let gap = self.params.pass_gap_ns;
        let ended: Vec<Epc> = self
            .passes
            .iter()
            .filter(|(_, p)| t.saturating_sub(p.last_t) > gap)
            .map(|(e, _)| *e)
            .collect();
        for e in ended {
            self.close(e, out);
        }
    }

    /// The end of input: every open pass ends.
    pub fn finish(&mut self, out: &mut Vec<PassEvent>) {
        let all: Vec<Epc> = self.passes.keys().copied().collect();
        for e in all {
            self.close(e, out);
        }
    }

    fn close(&mut self, epc: Epc, out: &mut Vec<PassEvent>) {
        if let Some(p) = self.passes.remove(&epc) {
            if p.entered.is_some() && !p.left {
                out.push(left_event(epc, &p));
            }
        }
    }
}

fn left_event(epc: Epc, p: &Pass) -> PassEvent {
    PassEvent {
        epc,
        utc_ns: p.last_in_t,
        kind: RoiEventKind::Left,
        pass: p.entered.unwrap_or(0),
        position_m: p.last_in_position,
        confidence: if p.inside > 0 {
            p.score_sum / f64::from(p.inside)
        } else {
            0.0
        },
        decisions: p.inside,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    fn epc(n: u8) -> Epc {
        Epc::from_hex(&format!("e280117000000000000000{n:02x}")).expect("hex")
    }

    fn d(e: u8, t_ms: i64, in_roi: bool, score: f64) -> DecisionPoint {
        DecisionPoint {
            epc: epc(e),
            t: t_ms * MS,
            in_roi,
            score,
            position_m: Some([t_ms as f64 / 1000.0, 0.0, 0.0]),
        }
    }

    fn params() -> RoiEventParams {
        RoiEventParams {
            pass_gap_ns: 500 * MS,
            leave_after: 3,
        }
    }

    #[test]
    fn one_pass_gives_one_entered_and_one_left_hand_worked() {
        let mut ev = RoiEvents::new(params());
        let mut out = Vec::new();
        // Out, out, in (0.9), in (0.7), out (flicker), in (0.8), then three outs: left.
        let seq = [
            (0, false, 0.2),
            (33, false, 0.3),
            (66, true, 0.9),
            (100, true, 0.7),
            (133, false, 0.4),
            (166, true, 0.8),
            (200, false, 0.3),
            (233, false, 0.2),
            (266, false, 0.1),
            (300, true, 0.95),
        ];
        for (t, i, s) in seq {
            ev.on_decision(&d(1, t, i, s), &mut out);
        }
        assert_eq!(out.len(), 2);
        let (a, b) = (out[0], out[1]);
        assert_eq!(
            (a.kind, a.pass, a.utc_ns, a.confidence),
            (RoiEventKind::Entered, 1, 66 * MS, 0.9)
        );
        assert_eq!(a.position_m[0], 0.066);
        assert_eq!(b.kind, RoiEventKind::Left);
        assert_eq!((b.pass, b.utc_ns, b.decisions), (1, 166 * MS, 3));
        assert!((b.confidence - (0.9 + 0.7 + 0.8) / 3.0).abs() < 1e-12);
        assert_eq!(b.position_m[0], 0.166);
        // The in at 300 ms is the same pass: nothing more, not even at its end.
        ev.finish(&mut out);
        assert_eq!(out.len(), 2);
    }

    #[test]
    fn a_gap_ends_the_pass_and_a_new_pass_may_enter_again() {
        let mut ev = RoiEvents::new(params());
        let mut out = Vec::new();
        ev.on_decision(&d(1, 0, true, 0.9), &mut out);
        ev.on_decision(&d(2, 10, false, 0.1), &mut out);
        // 600 ms later (> 500 ms gap): the clock closes tag 1's pass with a Left at 0 ms.
        ev.on_time(600 * MS, &mut out);
        assert_eq!(out.len(), 2);
        assert_eq!(
            (out[1].kind, out[1].pass, out[1].utc_ns),
            (RoiEventKind::Left, 1, 0)
        );
        // Tag 2 never entered: its pass closes without an event.
        assert_eq!(ev.open_passes(), 0);
        // A new pass of tag 1 (a second box with the same EPC, or the same one again).
        ev.on_decision(&d(1, 2000, true, 0.8), &mut out);
        assert_eq!((out[2].kind, out[2].pass), (RoiEventKind::Entered, 2));
        // A decision after a gap closes the old pass first even without the clock.
        ev.on_decision(&d(1, 3000, true, 0.85), &mut out);
        assert_eq!((out[3].kind, out[3].pass), (RoiEventKind::Left, 2));
        assert_eq!((out[4].kind, out[4].pass), (RoiEventKind::Entered, 3));
        ev.finish(&mut out);
        assert_eq!(
            (out[5].kind, out[5].pass, out.len()),
            (RoiEventKind::Left, 3, 6)
        );
    }

    #[test]
    fn a_tag_never_in_has_no_events_and_entering_waits_for_a_box() {
        let mut ev = RoiEvents::new(params());
        let mut out = Vec::new();
        for t in 0..20 {
            ev.on_decision(&d(3, t * 33, false, 0.2), &mut out);
        }
        assert!(out.is_empty());
        let boxless = |t| DecisionPoint {
            position_m: None,
            ..d(4, t, true, 0.99)
        };
        ev.on_decision(&boxless(0), &mut out);
        assert!(out.is_empty());
        ev.on_decision(&d(4, 33, true, 0.9), &mut out);
        assert_eq!(
            (out[0].kind, out[0].utc_ns, out[0].decisions),
            (RoiEventKind::Entered, 33 * MS, 1)
        );
        // Inside without a box once entered: counted in the confidence, position kept.
        ev.on_decision(&boxless(66), &mut out);
        ev.finish(&mut out);
        let left = out[1];
        assert_eq!(
            (left.kind, left.utc_ns, left.decisions),
            (RoiEventKind::Left, 33 * MS, 2)
        );
        assert!((left.confidence - (0.9 + 0.99) / 2.0).abs() < 1e-12);
        assert_eq!(left.position_m[0], 0.033);
    }
}
