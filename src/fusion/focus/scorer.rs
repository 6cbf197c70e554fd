//! The interface every matching score implements, so the trajectory search (Eq. 3.39–3.41)
//! and the evaluation can run any of them: RF-Focus' Γ (Eq. 3.38, `score.rs`) and the three
//! baselines of the thesis' Sec. 3.5.4 (`baselines.rs`). The thesis ran every baseline
//! through "our proposed method" for the trajectory; so does this code.

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use super::baselines::{RssiDifference, TagVision, TellMeWhatISee};
use super::observation::DualSample;
use super::score::RfFocus;
use super::search::RoiRule;

/// The tag's first fusion sample of its current track: TagVision's "initial motion blobs".
#[derive(Debug, Clone, PartialEq)]
pub struct TrackStart {
    /// The RF sample.
    pub sample: DualSample,
    /// `[d(A₁), d(A₂)]` of each proposal of that frame, m.
    pub distances: Arc<[[f64; 2]]>,
}

/// What a scorer sees for one tag at one frame.
#[derive(Debug, Clone, Copy)]
pub struct ScoreInput<'a> {
    /// The tag's cleaned reads at this frame.
    pub sample: &'a DualSample,
    /// `[d(A₁), d(A₂)]` of each proposal of this frame, m.
    pub distances: &'a [[f64; 2]],
    /// The tag's first sample of its track (for temporal-difference scores).
    pub track_start: &'a TrackStart,
}

/// Why a scorer could not score a sample (the tracker skips and counts it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScoreSkip {
    /// An antenna's channel is missing from the phase offset table.
    MissingOffset,
    /// An antenna's read has no RSSI.
    MissingRssi,
}

/// A matching score between one tag's RF sample and each proposal of a frame.
pub trait MatchScorer: fmt::Debug + Send + Sync {
    /// Which method this is.
    fn method(&self) -> Method;

    /// Whether it needs the hardware phase offset table (then an empty table is a start-up
    /// error, not a per-sample skip).
    fn needs_offsets(&self) -> bool;

    /// Writes one score per entry of `input.distances` into `out` (cleared first): finite, in
    /// `[0, 1]`, higher meaning the tag is more likely in that proposal.
    ///
    /// # Errors
    /// [`ScoreSkip`] when the sample lacks what the method needs; `out` is then empty.
    fn score(&self, input: &ScoreInput<'_>, out: &mut Vec<f64>) -> Result<(), ScoreSkip>;
}

/// The selectable methods (`--method` in evaluation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// RF-Focus, Eq. 3.38.
    RfFocus,
    /// TagVision-style temporal phase differencing.
    #[serde(rename = "tagvision")]
    TagVision,
    /// "Tell me what I see"-style antenna phase differencing.
    #[serde(rename = "tellme")]
    TellMeWhatISee,
    /// RSSI differencing, Eq. 3.42.
    RssiDiff,
    /// Ours: RF-Focus' trajectory (Eq. 3.38–3.40) scored by its phase coherence per antenna
    /// and channel instead of Eq. 3.41 (coherence.rs).
    RfFocusCoherent,
}

impl Method {
    /// Every method, RF-Focus first.
    pub const ALL: [Method; 5] = [
        Method::RfFocus,
        Method::TagVision,
        Method::TellMeWhatISee,
        Method::RssiDiff,
        Method::RfFocusCoherent,
    ];

    /// The ROI rule used when a task does not set one: the thesis' for its methods and the
    /// baselines, [`RoiRule::Majority`] for ours (docs/RESULTS.md has both for each).
    pub fn default_roi_rule(self) -> RoiRule {
        match self {
            Method::RfFocusCoherent => RoiRule::Majority,
            _ => RoiRule::OutsideIsMissing,
        }
    }

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Method::RfFocus => "rf-focus",
            Method::TagVision => "tagvision",
            Method::TellMeWhatISee => "tellme",
            Method::RssiDiff => "rssi-diff",
            Method::RfFocusCoherent => "rf-focus-coherent",
        }
    }

    /// The per-sample scorer, with the thesis' settings (`rf-focus-coherent` scores samples
    /// as RF-Focus does; only its trajectory score differs).
    pub fn scorer(self) -> Box<dyn MatchScorer> {
        match self {
            Method::RfFocus | Method::RfFocusCoherent => Box::new(RfFocus),
            Method::TagVision => Box::new(TagVision),
            Method::TellMeWhatISee => Box::new(TellMeWhatISee::default()),
            Method::RssiDiff => Box::new(RssiDifference),
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown method name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown method {0:?} (expected rf-focus, tagvision, tellme, rssi-diff or rf-focus-coherent)"
)]
pub struct UnknownMethod(pub String);

impl FromStr for Method {
    type Err = UnknownMethod;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| UnknownMethod(s.to_owned()))
    }
}

/// A score forced into `[0, 1]`, NaN → 0 (the last line of every scorer).
pub(crate) fn unit_score(x: f64) -> f64 {
    if x.is_finite() {
        x.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
            if m != Method::RfFocusCoherent {
                assert_eq!(m.scorer().method(), m);
            }
            let json = serde_json::to_string(&m).unwrap();
            assert_eq!(json, format!("\"{}\"", m.name()));
        }
        assert!("focus".parse::<Method>().is_err());
        assert_eq!(unit_score(f64::NAN), 0.0);
        assert_eq!(unit_score(1.5), 1.0);
    }
}
