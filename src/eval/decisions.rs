//! The focus task's published results turned back into one record per decision (thesis
//! Sec. 3.4.5): the [`Identity`] (Γ̄ of Eq. 3.41 and `in_roi`) paired with the [`Trajectory`]
//! (the N − 2 centre choices of Eq. 3.40) of the same decision.
//!
//! Pairing: the focus task publishes, per decision, one identity and one trajectory of the same
//! EPC. Within one EPC the i-th identity is paired with the i-th trajectory, in the order the
//! results were given (a task publishes in decision order; replay is lossless). This does not
//! depend on which frame time each carries. Whatever cannot be paired, or is not a focus result
//! of the evaluated task, is counted in [`ResultCounts`], never dropped unseen.

use std::collections::{BTreeMap, VecDeque};

use serde::{Deserialize, Serialize};

use crate::model::Timestamp;
use crate::results::{Identity, TaskId, TaskResult, Trajectory, TrajectoryPoint};

/// One decision about one tag, as the evaluation sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct DecisionRecord {
    /// The tag, upper-case hex (as `truth.json` writes EPCs).
    pub epc: String,
    /// The decision's time: the later of the identity's time and the trajectory's newest
    /// point.
    pub t: Timestamp,
    /// Γ̄ (Eq. 3.41), the score the ROC sweeps a threshold over.
    pub score: f64,
    /// What the task decided with its own δ_ROI (reported, not used by the ROC).
    pub in_roi: bool,
    /// The trajectory's points, oldest first; empty when no trajectory was paired.
    pub points: Vec<TrajectoryPoint>,
    /// Whether a trajectory was paired with the identity.
    pub has_trajectory: bool,
}

impl DecisionRecord {
    /// The time of the trajectory's oldest point, if it has one.
    pub fn first_point_t(&self) -> Option<Timestamp> {
        self.points.first().map(|p| p.utc_ns)
    }
}

/// What was in the results and what became of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ResultCounts {
    /// Results given.
    pub results: usize,
    /// Results of other tasks than the evaluated one (ignored).
    pub other_tasks: usize,
    /// Results of the evaluated task that are neither identities nor trajectories (ignored).
    pub other_kinds: usize,
    /// Identities of the evaluated task.
    pub identities: usize,
    /// Trajectories of the evaluated task.
    pub trajectories: usize,
    /// Identities with a non-finite score: they cannot be placed on a threshold axis and are
    /// left out of the decisions (the tracker never emits one).
    pub non_finite_scores: usize,
    /// Identities with no trajectory to pair with: decisions without points (their
    /// localisation, when positive, counts every point as wrong).
    pub identities_without_trajectory: usize,
    /// Trajectories with no identity to pair with: no score, so no decision.
    pub trajectories_without_identity: usize,
    /// Decisions formed.
    pub decisions: usize,
}

/// The decisions of task `task` (every task's when `None`) per EPC, in time order (ties kept
/// in the order given), and the counts of what went where.
pub fn decisions_from_results(
    results: &[TaskResult],
    task: Option<TaskId>,
) -> (BTreeMap<String, Vec<DecisionRecord>>, ResultCounts) {
    let mut counts = ResultCounts {
        results: results.len(),
        ..ResultCounts::default()
    };
    let mut identities: BTreeMap<String, VecDeque<&Identity>> = BTreeMap::new();
    let mut trajectories: BTreeMap<String, VecDeque<&Trajectory>> = BTreeMap::new();
    let wanted = |t: TaskId| task.is_none_or(|w| w == t);
    for r in results {
        match r {
            TaskResult::Identity(i) if wanted(i.task) => {
                counts.identities += 1;
                if i.score.is_finite() {
                    identities.entry(epc_key(i)).or_default().push_back(i);
                } else {
                    counts.non_finite_scores += 1;
                }
            }
            TaskResult::Trajectory(t) if wanted(t.task) => {
                counts.trajectories += 1;
                trajectories
                    .entry(t.epc.to_hex().to_ascii_uppercase())
                    .or_default()
                    .push_back(t);
            }
            TaskResult::Identity(_) | TaskResult::Trajectory(_) => counts.other_tasks += 1,
            TaskResult::Read(r) if !wanted(r.task) => counts.other_tasks += 1,
            TaskResult::Position(p) if !wanted(p.task) => counts.other_tasks += 1,
            TaskResult::Orientation(o) if !wanted(o.task) => counts.other_tasks += 1,
            TaskResult::Read(_) | TaskResult::Position(_) | TaskResult::Orientation(_) => {
                counts.other_kinds += 1
            }
        }
    }
    let mut out: BTreeMap<String, Vec<DecisionRecord>> = BTreeMap::new();
    for (epc, ids) in identities {
        let mut trs = trajectories.remove(&epc).unwrap_or_default();
        let mut list = Vec::with_capacity(ids.len());
        for i in ids {
            let record = match trs.pop_front() {
                Some(t) => DecisionRecord {
                    epc: epc.clone(),
                    t: t.points
                        .iter()
                        .map(|p| p.utc_ns)
                        .fold(i.utc_ns.max(t.utc_ns), i64::max),
                    score: i.score,
                    in_roi: i.in_roi,
                    points: t.points.clone(),
                    has_trajectory: true,
                },
                None => {
                    counts.identities_without_trajectory += 1;
                    DecisionRecord {
                        epc: epc.clone(),
                        t: i.utc_ns,
                        score: i.score,
                        in_roi: i.in_roi,
                        points: Vec::new(),
                        has_trajectory: false,
                    }
                }
            };
            list.push(record);
        }
        counts.trajectories_without_identity += trs.len();
        // Stable: equal times keep publication order.
        list.sort_by_key(|d| d.t);
        counts.decisions += list.len();
        out.insert(epc, list);
    }
    counts.trajectories_without_identity += trajectories.values().map(VecDeque::len).sum::<usize>();
    (out, counts)
}

fn epc_key(i: &Identity) -> String {
    i.epc.to_hex().to_ascii_uppercase()
}
