//! One fingerprint to one orientation: the CNN of Sec. 5.3.2 on Eq. 5.14's feature image when
//! the task has trained weights, else the orientation spectrum's argmin (Eq. 5.11, the
//! low-multipath estimator of Sec. 5.3.1).

use burn::tensor::Device;

use super::cnn::{infer, InferError, OrientationNet};
use super::model::{Fingerprint, PairModel};
use super::multipath::{feature_image_eq_5_14, FeatureError};
use super::spectrum::estimate_eq_5_11;

/// Which estimator made an estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstimateMethod {
    /// Eq. 5.11.
    Spectrum,
    /// The CNN.
    Cnn,
}

/// An orientation of the antenna seen from the array.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientationEstimate {
    /// α, degrees, in `[0, 180]`.
    pub azimuth_deg: f64,
    /// β, degrees, in `[0, 90]`.
    pub elevation_deg: f64,
    /// In `[0, 1]`: the spectrum's `1 − ℙ(α*, β*)` (ℙ = 0 where the coupling model explains
    /// the fingerprint exactly), the CNN's `1 − ρ_m*` ([`super::cnn`]). Ours, not the thesis'.
    pub confidence: f64,
    /// The estimator.
    pub method: EstimateMethod,
}

/// Why a fingerprint gave no estimate.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EstimateSkip {
    /// The fingerprint has a non-finite value.
    #[error("the fingerprint has a non-finite value")]
    NonFinite,
    /// No cell of the spectrum or feature image is valid.
    #[error("no valid cell")]
    NoValidCell,
    /// The network refused the image or gave a non-finite output.
    #[error("the CNN: {0}")]
    Cnn(InferError),
}

/// The estimate of `fp` by the CNN (`net`, on `device`) over `model`'s feature image, or by
/// Eq. 5.11 over `model` when `net` is `None`. Never returns a non-finite value.
///
/// # Errors
/// [`EstimateSkip`] says why there is none.
pub fn estimate_orientation(
    model: &PairModel,
    net: Option<(&OrientationNet, &Device)>,
    fp: &Fingerprint,
) -> Result<OrientationEstimate, EstimateSkip> {
    if !fp.is_finite() {
        return Err(EstimateSkip::NonFinite);
    }
    let est = match net {
        None => {
            let p = estimate_eq_5_11(model, fp).ok_or(EstimateSkip::NoValidCell)?;
            OrientationEstimate {
                azimuth_deg: p.azimuth_deg,
                elevation_deg: p.elevation_deg,
                confidence: (1.0 - p.value).clamp(0.0, 1.0),
                method: EstimateMethod::Spectrum,
            }
        }
        Some((net, device)) => {
            let image = feature_image_eq_5_14(model, fp).map_err(|e| match e {
                FeatureError::NonFinite => EstimateSkip::NonFinite,
                FeatureError::NoValidCell => EstimateSkip::NoValidCell,
            })?;
            let o = infer(net, &[&image], device)
                .map_err(EstimateSkip::Cnn)?
                .into_iter()
                .next()
                .ok_or(EstimateSkip::Cnn(InferError::Output))?;
            OrientationEstimate {
                azimuth_deg: o.azimuth_deg,
                elevation_deg: o.elevation_deg,
                confidence: o.confidence,
                method: EstimateMethod::Cnn,
            }
        }
    };
    if [est.azimuth_deg, est.elevation_deg, est.confidence]
        .iter()
        .all(|v| v.is_finite())
    {
        Ok(est)
    } else {
        Err(EstimateSkip::NonFinite)
    }
}
