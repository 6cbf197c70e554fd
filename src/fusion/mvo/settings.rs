//! RF-MVO's parameters: the thesis' (Sec. 4.7.1, Algorithm 1), under the names and with the
//! defaults of the `mvo` task's config schema (`src/config/task.rs`, `MvoParams`; a test
//! keeps the two equal), and the few this implementation adds, each saying why.

use std::f64::consts::{PI, TAU};

use nalgebra::{Unit, Vector3};

use super::error::MvoError;

/// The period of the reported phase, and so of Eq. 4.3's ambiguity N_A.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PhaseModulus {
    /// Phases known mod 2π: the R420 in Max Throughput (DSB-ASK), the thesis' mode for RF-MVO
    /// (Table 4.2). Eq. 4.6 as written.
    #[default]
    TwoPi,
    /// Phases known mod π: the PR-ASK modes, where the reader adds π at random (R420 notes,
    /// "Phase ambiguity"; RF-Focus' Eq. 3.6). Eq. 4.6 with π in place of 2π, and the spectrum's
    /// cosine of Eq. 4.10 on doubled angles; consecutive reads must then be within λ/8.
    Pi,
}

impl PhaseModulus {
    /// The period, radians.
    pub fn period(self) -> f64 {
        match self {
            Self::TwoPi => TAU,
            Self::Pi => PI,
        }
    }

    /// 2π / period: the factor on a phase difference before Eq. 4.10's cosine.
    pub fn harmonic(self) -> f64 {
        match self {
            Self::TwoPi => 1.0,
            Self::Pi => 2.0,
        }
    }
}

/// How one tag's answer is made from its array groups.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Selection {
    /// Sec. 4.5: the group with the lowest HDOP.
    #[default]
    LowestHdop,
    /// Ours ([`super::track`]): Eq. 4.22 over every read of the tag at one γ, started from
    /// the groups' median.
    WholeTrack,
}

/// Everything RF-MVO is run with. `Default` is the thesis' setting.
#[derive(Debug, Clone, PartialEq)]
pub struct MvoSettings {
    /// L, elements per virtual array (Sec. 4.3.1); config `array_len`, default 60.
    pub array_len: usize,
    /// Δα = Δβ, the coarse DOA step of the spectrum (Eq. 4.10-4.12), degrees; config
    /// `doa_step_deg`, default 5.
    pub doa_step_deg: f64,
    /// Δγ, the scale step (Eq. 4.12); config `scale_step`, default 0.1.
    pub scale_step: f64,
    /// Lower bound on γ, intersected with Eq. 4.8's; config `scale_min`.
    pub scale_min: Option<f64>,
    /// Upper bound on γ, intersected with Eq. 4.9's; config `scale_max`.
    pub scale_max: Option<f64>,
    /// Δα_opt = Δβ_opt, the refinement step (Eq. 4.20), degrees; config `refine_step_deg`,
    /// default 1.
    pub refine_step_deg: f64,
    /// μ, the refinement half-window (Eq. 4.20), degrees; config `refine_window_deg`,
    /// default 20.
    pub refine_window_deg: f64,
    /// 𝕃, Algorithm 1's loop count; config `max_iterations`, default 30.
    pub max_iterations: u32,
    /// ξ, Algorithm 1's stopping threshold on the distance error e of Eq. 4.22, metres;
    /// config `stop_threshold_m`, default 1e-6.
    pub stop_threshold_m: f64,
    /// ρ¹, Algorithm 1's initial damping; config `initial_damping`, default 0.01.
    pub initial_damping: f64,

    // Not in the config schema.
    /// The scale when it is known (a metric path: wheel odometry, motion capture, `poses.csv`,
    /// Sec. 4.7.3's "real-world camera trajectory" case): Eq. 4.7-4.9 and the γ search are
    /// skipped and the joint optimisation moves the tag only. `None` (default): searched.
    pub known_scale: Option<f64>,
    /// The phases' period (default [`PhaseModulus::TwoPi`], the thesis' reader mode).
    pub phase_modulus: PhaseModulus,
    /// Eq. 4.9's bound on the antenna's step between consecutive reads, metres. The thesis
    /// writes "40/10": at most 40 cm/s and at least 10 reads/s, 4 cm (default 0.04).
    pub max_step_m: f64,
    /// Phase noise allowed for in Eq. 4.7-4.8, radians: a pair bounds γ from below by
    /// (|Δφ + ΔN| − margin)⁺ instead of |Δφ + ΔN|. Ours: Eq. 4.8 takes a maximum over L − 1
    /// pairs, and with the R420's phase noise (0.03-0.16 rad, R420 notes) one noisy pair of
    /// a short step lifts γ_min above the truth. 0 is Eq. 4.8 as written. Default 0.5.
    pub scale_bound_margin_rad: f64,
    /// Where the antennas look, in the VO frame: tags are searched for in the half-space in
    /// front of them (the spectrum's α, β ∈ [0°, 180°] cover one hemisphere). Default +z, the
    /// optical axis of the first camera frame (OpenCV convention, antennas mounted parallel
    /// to the camera as in Sec. 4.6).
    pub boresight: Unit<Vector3<f64>>,
    /// Up in the VO frame: HDOP (Eq. 4.28) takes the two axes perpendicular to it. Default −y
    /// (OpenCV camera frame: y points down).
    pub up: Unit<Vector3<f64>>,
    /// M, the fewest antennas an array group is estimated with (default 2, the thesis').
    pub min_antennas: usize,
    /// Fewest usable phase differences per array, as a fraction of L − 1 (default 0.5).
    pub min_pair_fraction: f64,
    /// RMS spread (m) below which the antenna positions of an array group count as lying on
    /// a line or in a plane, leaving a circle or a mirror pair of positions that fit equally
    /// (default 0.01).
    pub degenerate_extent_m: f64,
    /// How the tag's answer is chosen (default [`Selection::LowestHdop`], the thesis').
    pub selection: Selection,
}

impl Default for MvoSettings {
    fn default() -> Self {
        Self {
            array_len: 60,
            doa_step_deg: 5.0,
            scale_step: 0.1,
            scale_min: None,
            scale_max: None,
            refine_step_deg: 1.0,
            refine_window_deg: 20.0,
            max_iterations: 30,
            stop_threshold_m: 1e-6,
            initial_damping: 0.01,
            known_scale: None,
            phase_modulus: PhaseModulus::TwoPi,
            max_step_m: 0.04,
            scale_bound_margin_rad: 0.5,
            boresight: Vector3::z_axis(),
            up: -Vector3::y_axis(),
            min_antennas: 2,
            min_pair_fraction: 0.5,
            degenerate_extent_m: 0.01,
            selection: Selection::LowestHdop,
        }
    }
}

fn bad(field: &'static str, reason: String) -> MvoError {
    MvoError::InvalidSettings { field, reason }
}

fn positive(field: &'static str, v: f64, max: f64) -> Result<(), MvoError> {
    if v.is_finite() && v > 0.0 && v <= max {
        Ok(())
    } else {
        Err(bad(field, format!("must be > 0 and <= {max}, got {v}")))
    }
}

impl MvoSettings {
    /// Checks every field against the config schema's bounds (and the added fields' own).
    ///
    /// # Errors
    /// [`MvoError::InvalidSettings`] naming the first field out of range.
    pub fn validate(&self) -> Result<(), MvoError> {
        if !(2..=10_000).contains(&self.array_len) {
            return Err(bad(
                "array_len",
                format!("must be 2..=10000, got {}", self.array_len),
            ));
        }
        positive("doa_step_deg", self.doa_step_deg, 45.0)?;
        positive("scale_step", self.scale_step, 10.0)?;
        for (k, v) in [("scale_min", self.scale_min), ("scale_max", self.scale_max)] {
            if let Some(v) = v {
                positive(k, v, 1000.0)?;
            }
        }
        if let (Some(lo), Some(hi)) = (self.scale_min, self.scale_max) {
            if lo >= hi {
                return Err(bad(
                    "scale_max",
                    format!("must be greater than scale_min ({lo}), got {hi}"),
                ));
            }
        }
        positive("refine_step_deg", self.refine_step_deg, self.doa_step_deg)?;
        if !(self.refine_window_deg.is_finite()
            && self.refine_window_deg >= self.refine_step_deg
            && self.refine_window_deg <= 90.0)
        {
            return Err(bad(
                "refine_window_deg",
                format!(
                    "must be refine_step_deg..=90, got {}",
                    self.refine_window_deg
                ),
            ));
        }
        if !(1..=1000).contains(&self.max_iterations) {
            return Err(bad(
                "max_iterations",
                format!("must be 1..=1000, got {}", self.max_iterations),
            ));
        }
        positive("stop_threshold_m", self.stop_threshold_m, 1.0)?;
        positive("initial_damping", self.initial_damping, 1e6)?;
        if let Some(g) = self.known_scale {
            positive("known_scale", g, 1e6)?;
        }
        positive("max_step_m", self.max_step_m, 10.0)?;
        if !(self.scale_bound_margin_rad.is_finite()
            && (0.0..=PI).contains(&self.scale_bound_margin_rad))
        {
            return Err(bad(
                "scale_bound_margin_rad",
                format!("must be 0..=π, got {}", self.scale_bound_margin_rad),
            ));
        }
        for (k, v) in [("boresight", &self.boresight), ("up", &self.up)] {
            if !v.iter().all(|c| c.is_finite()) || (v.norm() - 1.0).abs() > 1e-6 {
                return Err(bad(k, format!("must be a finite unit vector, got {v:?}")));
            }
        }
        if self.min_antennas == 0 {
            return Err(bad("min_antennas", "must be at least 1".into()));
        }
        if !(self.min_pair_fraction.is_finite() && (0.0..=1.0).contains(&self.min_pair_fraction)) {
            return Err(bad(
                "min_pair_fraction",
                format!("must be 0..=1, got {}", self.min_pair_fraction),
            ));
        }
        positive("degenerate_extent_m", self.degenerate_extent_m, 10.0)?;
        Ok(())
    }

    /// Fewest usable phase differences an array needs (at least 3: Eq. 4.10 on fewer says
    /// nothing about a 3-D direction).
    pub fn min_pairs(&self) -> usize {
        let n = self.array_len.saturating_sub(1) as f64;
        ((self.min_pair_fraction * n).ceil() as usize).max(3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MvoParams;

    #[test]
    fn defaults_are_the_config_schemas() {
        let p = MvoParams::default();
        let s = MvoSettings::default();
        assert_eq!(s.array_len, p.array_len as usize);
        assert_eq!(s.doa_step_deg, p.doa_step_deg);
        assert_eq!(s.scale_step, p.scale_step);
        assert_eq!(s.scale_min, p.scale_min);
        assert_eq!(s.scale_max, p.scale_max);
        assert_eq!(s.refine_step_deg, p.refine_step_deg);
        assert_eq!(s.refine_window_deg, p.refine_window_deg);
        assert_eq!(s.max_iterations, p.max_iterations);
        assert_eq!(s.stop_threshold_m, p.stop_threshold_m);
        assert_eq!(s.initial_damping, p.initial_damping);
        assert_eq!(s.max_step_m, p.max_step_m);
        // Sec. 4.7.1 and Algorithm 1.
        assert_eq!((s.array_len, s.doa_step_deg, s.scale_step), (60, 5.0, 0.1));
        assert_eq!((s.refine_step_deg, s.refine_window_deg), (1.0, 20.0));
        assert_eq!(
            (s.max_iterations, s.stop_threshold_m, s.initial_damping),
            (30, 1e-6, 0.01)
        );
        s.validate().unwrap();
    }

    #[test]
    fn out_of_range_settings_name_the_field() {
        let cases: Vec<(&str, MvoSettings)> = vec![
            (
                "array_len",
                MvoSettings {
                    array_len: 1,
                    ..Default::default()
                },
            ),
            (
                "doa_step_deg",
                MvoSettings {
                    doa_step_deg: f64::NAN,
                    ..Default::default()
                },
            ),
            (
                "refine_step_deg",
                MvoSettings {
                    refine_step_deg: 6.0,
                    ..Default::default()
                },
            ),
            (
                "scale_max",
                MvoSettings {
                    scale_min: Some(2.0),
                    scale_max: Some(1.0),
                    ..Default::default()
                },
            ),
            (
                "refine_window_deg",
                MvoSettings {
                    refine_window_deg: 0.5,
                    ..Default::default()
                },
            ),
            (
                "known_scale",
                MvoSettings {
                    known_scale: Some(-1.0),
                    ..Default::default()
                },
            ),
            (
                "up",
                MvoSettings {
                    up: Unit::new_unchecked(Vector3::new(0.0, 2.0, 0.0)),
                    ..Default::default()
                },
            ),
        ];
        for (field, s) in cases {
            match s.validate() {
                Err(MvoError::InvalidSettings { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
    }
}
