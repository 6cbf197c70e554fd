//! The focus task's published results turned back into one record per decision (thesis
//! Sec. 3.4.5): the [`Identity`] (Γ̄ of Eq. 3.41 and `in_roi`) paired with the [`Trajectory`]
//! (the N − 2 centre choices of Eq. 3.40) of the same decision.
//!
//! Pairing: the focus task (`crate::daemon::focus`) publishes, per decision, an identity and,
//! when at least one of the window's centre choices had a proposal, a trajectory, both carrying
//! the decision's time (the newest sample's frame). An identity is paired with the trajectory
//! of the same EPC and the same time (the first such, in the order given); an identity without
//! one is a decision whose every centre choice failed (no points: its localisation counts every
//! output wrong). A tag gets at most one decision per frame, so the pairing is unambiguous.
//! Whatever cannot be paired, or is not a focus result of the evaluated task, is counted in
//! [`ResultCounts`], never dropped unseen.

use std::collections::{BTreeMap, HashMap, VecDeque};

use serde::{Deserialize, Serialize};

use crate::model::{Epc, Timestamp};
use crate::results::{Identity, TaskId, TaskResult, Trajectory, TrajectoryPoint};

/// One decision about one tag, as the evaluation sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct DecisionRecord {
    /// The tag, lower-case hex (as `truth.json` writes EPCs).
    pub epc: String,
    /// The decision's time: the identity's (the newest sample's frame); never before the
    /// trajectory's newest point.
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
    /// Identities with no trajectory of the same EPC and time: decisions without points (the
    /// task publishes none when no centre choice had a proposal; their localisation, when
    /// positive, counts every output wrong).
    pub identities_without_trajectory: usize,
    /// Trajectories with no identity of the same EPC and time: no score, so no decision.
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
    let mut identities: BTreeMap<String, Vec<&Identity>> = BTreeMap::new();
    // Per EPC, per decision time, the trajectories in the order given.
    let mut trajectories: BTreeMap<String, HashMap<Timestamp, VecDeque<&Trajectory>>> =
        BTreeMap::new();
    let wanted = |t: TaskId| task.is_none_or(|w| w == t);
    for r in results {
        match r {
            TaskResult::Identity(i) if wanted(i.task) => {
                counts.identities += 1;
                if i.score.is_finite() {
                    identities.entry(epc_key(&i.epc)).or_default().push(i);
                } else {
                    counts.non_finite_scores += 1;
                }
            }
            TaskResult::Trajectory(t) if wanted(t.task) => {
                counts.trajectories += 1;
                trajectories
                    .entry(epc_key(&t.epc))
                    .or_default()
                    .entry(t.utc_ns)
                    .or_default()
                    .push_back(t);
            }
            TaskResult::Identity(_) | TaskResult::Trajectory(_) => counts.other_tasks += 1,
            TaskResult::Read(r) if !wanted(r.task) => counts.other_tasks += 1,
            TaskResult::Position(p) if !wanted(p.task) => counts.other_tasks += 1,
            TaskResult::Orientation(o) if !wanted(o.task) => counts.other_tasks += 1,
            TaskResult::RoiEvent(e) if !wanted(e.task) => counts.other_tasks += 1,
            TaskResult::Read(_)
            | TaskResult::Position(_)
            | TaskResult::Orientation(_)
            | TaskResult::RoiEvent(_) => counts.other_kinds += 1,
        }
    }
    let mut out: BTreeMap<String, Vec<DecisionRecord>> = BTreeMap::new();
    for (epc, ids) in identities {
        let mut trs = trajectories.remove(&epc).unwrap_or_default();
        let mut list = Vec::with_capacity(ids.len());
        for i in ids {
            let paired = trs.get_mut(&i.utc_ns).and_then(VecDeque::pop_front);
            let record = match paired {
                Some(t) => DecisionRecord {
                    epc: epc.clone(),
                    t: t.points.iter().map(|p| p.utc_ns).fold(i.utc_ns, i64::max),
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
        counts.trajectories_without_identity += trs.values().map(VecDeque::len).sum::<usize>();
        // Stable: equal times keep publication order.
        list.sort_by_key(|d| d.t);
        counts.decisions += list.len();
        out.insert(epc, list);
    }
    counts.trajectories_without_identity += trajectories
        .values()
        .flat_map(HashMap::values)
        .map(VecDeque::len)
        .sum::<usize>();
    (out, counts)
}

fn epc_key(epc: &Epc) -> String {
    epc.to_hex().to_ascii_lowercase()
}
