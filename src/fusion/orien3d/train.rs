//! Training data and training of the RF-Orien3D CNN (thesis Sec. 5.3.2, 5.7.2).
//!
//! - **Pre-training** on fingerprints simulated from the fingerprint model ([`super::model`]),
//!   the thesis' set: every grid orientation (46 × 23) × every multipath case ρ_m = 0, 0.05,
//!   …, 1 (21) × φ_m = −180°, −160°, …, 180° (19), 422,142 cases ([`thesis_case`]). A seeded
//!   permutation of them is walked; `samples` of them are used (all, or fewer when time
//!   demands). Reader noise is added to each fingerprint ([`Noise`], assumed values), and the
//!   image is made from the noisy fingerprint (Eq. 5.13–5.14); the label is `(α/180°, β/90°)`.
//! - **Fine-tuning** on a few labelled samples from elsewhere (the thesis: measured, ~250), with
//!   conv1/bn1/conv2/bn2 frozen, batch 16, Adam at 1e-4.
//!
//! Images are rendered batch by batch (no set held in memory).

use burn::nn::loss::{MseLoss, Reduction};
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use num_complex::Complex64;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::cnn::{images_tensor, OrientationNet};
use super::model::{wrap_pi, Fingerprint, PairModel};
use super::multipath::{feature_image_eq_5_14, FeatureImage};

/// Number of the thesis' pre-training cases: 46 × 23 × 21 × 19.
pub const THESIS_CASES: usize = 46 * 23 * 21 * 19;

/// One pre-training case.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Case {
    /// Azimuth grid index.
    pub azimuth: usize,
    /// Elevation grid index.
    pub elevation: usize,
    /// ρ_m.
    pub rho: f64,
    /// φ_m, rad.
    pub phi_rad: f64,
}

/// Why a model cannot be trained or imaged for the CNN.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    /// The pattern grid is not the thesis' 4° one the network and its cases are built on.
    #[error(
        "spec.grid: azimuth {az_start}°+{az_step}°×{az_count}, elevation \
         {el_start}°+{el_step}°×{el_count}; the CNN needs the thesis' grid, azimuth 0°+4°×46 and \
         elevation 0°+4°×23 (tagsight pattern pair --azimuth 0:4:46 --elevation 0:4:23)"
    )]
    NotThesisGrid {
        /// Azimuth start, degrees.
        az_start: f64,
        /// Azimuth step, degrees.
        az_step: f64,
        /// Azimuths.
        az_count: u32,
        /// Elevation start, degrees.
        el_start: f64,
        /// Elevation step, degrees.
        el_step: f64,
        /// Elevations.
        el_count: u32,
    },
}

/// Checks that `model` is on the thesis' grid (α = 0..180°, β = 0..88°, 4° steps): the
/// network's input size, [`thesis_case`]'s indices and [`super::cnn::infer`]'s ρ lookup assume
/// it.
pub fn check_thesis_grid(model: &PairModel) -> Result<(), GridError> {
    let (a, e) = (model.azimuth, model.elevation);
    let ok = |s: crate::antenna::deck::AngleSteps, n: u32| {
        s.count == n && s.start_deg.abs() < 1e-9 && (s.step_deg - 4.0).abs() < 1e-9
    };
    if ok(a, 46) && ok(e, 23) {
        Ok(())
    } else {
        Err(GridError::NotThesisGrid {
            az_start: a.start_deg,
            az_step: a.step_deg,
            az_count: a.count,
            el_start: e.start_deg,
            el_step: e.step_deg,
            el_count: e.count,
        })
    }
}

/// Case `i` of [`THESIS_CASES`] (`i` in `0..THESIS_CASES`), in the order azimuth, elevation,
/// ρ_m, φ_m (φ_m fastest).
pub fn thesis_case(i: usize) -> Case {
    let phi = i % 19;
    let rho = (i / 19) % 21;
    let e = (i / (19 * 21)) % 23;
    let a = i / (19 * 21 * 23);
    Case {
        azimuth: a,
        elevation: e,
        rho: 0.05 * rho as f64,
        phi_rad: (-180.0 + 20.0 * phi as f64).to_radians(),
    }
}

/// Reader noise added to simulated fingerprints (assumed: about the R420's RSSI quantum and
/// phase spread at a good link).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// σ of each tag's RSSI, dB.
    pub rssi_db: f64,
    /// σ of each tag's phase, rad.
    pub phase_rad: f64,
}

impl Noise {
    /// σ = 0.5 dB and 0.1 rad.
    pub const DEFAULT: Noise = Noise {
        rssi_db: 0.5,
        phase_rad: 0.1,
    };
    /// None.
    pub const NONE: Noise = Noise {
        rssi_db: 0.0,
        phase_rad: 0.0,
    };
}

/// Adds `noise` to a fingerprint.
pub fn add_noise(fp: &Fingerprint, noise: Noise, rng: &mut ChaCha8Rng) -> Fingerprint {
    let mut out = *fp;
    let n = |s: f64, rng: &mut ChaCha8Rng| {
        if s > 0.0 {
            Normal::new(0.0, s).map(|d| d.sample(rng)).unwrap_or(0.0)
        } else {
            0.0
        }
    };
    for t in [&mut out.tag1, &mut out.tag2] {
        t.rssi_dbm += n(noise.rssi_db, rng);
        t.phase_rad = wrap_pi(t.phase_rad + n(noise.phase_rad, rng));
    }
    out
}

/// A labelled training sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Eq. 5.14's image.
    pub image: FeatureImage,
    /// α, degrees.
    pub azimuth_deg: f64,
    /// β, degrees.
    pub elevation_deg: f64,
}

impl Sample {
    /// The regression target `(α/180°, β/90°)`.
    pub fn target(&self) -> [f32; 2] {
        [
            (self.azimuth_deg / 180.0) as f32,
            (self.elevation_deg / 90.0) as f32,
        ]
    }
}

/// A simulated pre-training sample of `case` (None if the image has no valid cell).
pub fn simulated_sample(
    model: &PairModel,
    case: Case,
    noise: Noise,
    rng: &mut ChaCha8Rng,
) -> Option<Sample> {
    let hm = Complex64::from_polar(case.rho, case.phi_rad);
    let fp = add_noise(
        &model.fingerprint(case.azimuth, case.elevation, hm),
        noise,
        rng,
    );
    let image = feature_image_eq_5_14(model, &fp).ok()?;
    Some(Sample {
        image,
        azimuth_deg: model.azimuth.at(case.azimuth as u32),
        elevation_deg: model.elevation.at(case.elevation as u32),
    })
}

/// A labelled sample from another world (`world`: a pattern set other than the estimator's,
/// another ε²ρ, φ_T), at a random direction off the grid and a random multipath term
/// `ρ_m ≤ rho_max`, imaged with the estimator's `model`: the stand-in for a measured sample.
pub fn world_sample(
    world: &PairModel,
    model: &PairModel,
    rho_max: f64,
    noise: Noise,
    rng: &mut ChaCha8Rng,
) -> Option<Sample> {
    let az = rng.gen_range(0.0..=180.0);
    let el = rng.gen_range(0.0..=88.0);
    let hm = Complex64::from_polar(
        rng.gen_range(0.0..=rho_max),
        rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
    );
    let fp = add_noise(
        &Fingerprint::from_delta_h(world.delta_h_at(az, el, hm)?),
        noise,
        rng,
    );
    let image = feature_image_eq_5_14(model, &fp).ok()?;
    Some(Sample {
        image,
        azimuth_deg: az,
        elevation_deg: el,
    })
}

/// Settings of one training phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitSettings {
    /// Passes over the samples.
    pub epochs: usize,
    /// Batch size (the thesis: 64 pre-training, 16 fine-tuning).
    pub batch: usize,
    /// Adam's learning rate (the thesis: 1e-3, 1e-4).
    pub learning_rate: f64,
}

/// The thesis' pre-training settings (one epoch).
pub const PRETRAIN: FitSettings = FitSettings {
    epochs: 1,
    batch: 64,
    learning_rate: 1e-3,
};

/// The thesis' fine-tuning settings (epochs assumed).
pub const FINETUNE: FitSettings = FitSettings {
    epochs: 30,
    batch: 16,
    learning_rate: 1e-4,
};

/// Trains `net` (on an autodiff `device`) for `settings` over `n` samples that `sample(i, rng)`
/// renders, shuffled per epoch with `rng`; `on_step(step, loss)` after each batch. Returns the
/// network and the loss of every step.
pub fn fit(
    mut net: OrientationNet,
    n: usize,
    sample: &dyn Fn(usize, &mut ChaCha8Rng) -> Option<Sample>,
    settings: FitSettings,
    rng: &mut ChaCha8Rng,
    device: &Device,
    on_step: &mut dyn FnMut(usize, f32),
) -> (OrientationNet, Vec<f32>) {
    let mut optim = AdamConfig::new().init();
    let mut losses = Vec::new();
    let mut order: Vec<usize> = (0..n).collect();
    let mut step = 0;
    for _ in 0..settings.epochs {
        order.shuffle(rng);
        for chunk in order.chunks(settings.batch.max(1)) {
            let samples: Vec<Sample> = chunk.iter().filter_map(|&i| sample(i, rng)).collect();
            if samples.is_empty() {
                continue;
            }
            let images: Vec<&FeatureImage> = samples.iter().map(|s| &s.image).collect();
            let targets: Vec<f32> = samples.iter().flat_map(|s| s.target()).collect();
            let x = images_tensor(&images, device);
            let y = Tensor::<2>::from_data(TensorData::new(targets, [samples.len(), 2]), device);
            let loss = MseLoss::new().forward(net.forward(x), y, Reduction::Mean);
            let lv: f32 = loss.clone().into_scalar();
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = optim.step(settings.learning_rate, net, grads);
            losses.push(lv);
            on_step(step, lv);
            step += 1;
        }
    }
    (net, losses)
}

/// Absolute azimuth and elevation errors, degrees, of `net` (evaluation mode) on `samples`.
pub fn errors_deg(net: &OrientationNet, samples: &[Sample], device: &Device) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(samples.len());
    for chunk in samples.chunks(256) {
        let images: Vec<&FeatureImage> = chunk.iter().map(|s| &s.image).collect();
        if let Ok(res) = super::cnn::infer(net, &images, device) {
            for (r, s) in res.iter().zip(chunk) {
                out.push((
                    (r.azimuth_deg - s.azimuth_deg).abs(),
                    (r.elevation_deg - s.elevation_deg).abs(),
                ));
            }
        }
    }
    out
}

/// The seeded permutation of the thesis' cases whose first `samples` are pre-trained on.
pub fn case_order(seed: u64) -> Vec<u32> {
    let mut v: Vec<u32> = (0..THESIS_CASES as u32).collect();
    v.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x6f_7269_656e_3364));
    v
}

#[cfg(test)]
mod tests {
    use super::super::cnn::{self, infer, Provenance, WeightsError};
    use super::super::model::tests::synthetic_model;
    use super::*;
    use burn::module::Module;

    fn device() -> Device {
        Device::flex()
    }

    #[test]
    fn thesis_cases_cover_the_grid() {
        assert_eq!(THESIS_CASES, 422_142);
        let first = thesis_case(0);
        assert_eq!((first.azimuth, first.elevation, first.rho), (0, 0, 0.0));
        assert!((first.phi_rad + std::f64::consts::PI).abs() < 1e-12);
        let last = thesis_case(THESIS_CASES - 1);
        assert_eq!((last.azimuth, last.elevation), (45, 22));
        assert!(
            (last.rho - 1.0).abs() < 1e-12 && (last.phi_rad - std::f64::consts::PI).abs() < 1e-12
        );
    }

    fn tiny_set() -> Vec<Sample> {
        let m = synthetic_model(1.027);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        [
            (3, 4, 0.1),
            (20, 10, 0.3),
            (40, 18, 0.0),
            (10, 20, 0.5),
            (30, 2, 0.2),
            (44, 12, 0.4),
            (25, 15, 0.1),
            (5, 8, 0.6),
        ]
        .iter()
        .map(|&(a, e, r)| {
            simulated_sample(
                &m,
                Case {
                    azimuth: a,
                    elevation: e,
                    rho: r,
                    phi_rad: 0.5,
                },
                Noise::NONE,
                &mut rng,
            )
            .unwrap()
        })
        .collect()
    }

    #[test]
    fn cnn_overfits_a_tiny_set_and_its_weights_reload_identically() {
        let dev = device().autodiff();
        dev.seed(5);
        let set = tiny_set();
        let net = OrientationNet::new(&dev);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let s = |i: usize, _: &mut ChaCha8Rng| Some(set[i].clone());
        let (net, losses) = fit(
            net,
            set.len(),
            &s,
            FitSettings {
                // 800 steps: at 150 the loss has fallen tenfold but the worst training sample is
                // still 17° off (dropout and batch norm slow it); at 800 (~5 s) 4° and 3.7°.
                epochs: 800,
                batch: 8,
                learning_rate: 3e-3,
            },
            &mut rng,
            &dev,
            &mut |_, _| {},
        );
        let first = losses[..5].iter().sum::<f32>() / 5.0;
        let last = losses[losses.len() - 5..].iter().sum::<f32>() / 5.0;
        assert!(last < 0.01 * first, "loss {first} -> {last}");
        let net = net.valid();
        let inf = device();
        let errs = errors_deg(&net, &set, &inf);
        let worst_az = errs.iter().map(|e| e.0).fold(0.0, f64::max);
        let worst_el = errs.iter().map(|e| e.1).fold(0.0, f64::max);
        assert!(worst_az < 10.0 && worst_el < 8.0, "{errs:?}");

        // Saved and reloaded: identical outputs.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.bin");
        let prov = Provenance {
            made_by: "test".into(),
            seed: 5,
            pretrain_samples: 8,
            finetune_samples: 0,
            pattern_file: "synthetic".into(),
        };
        cnn::save_weights(&path, &net, prov.clone()).unwrap();
        let (back, header) = cnn::load_weights(&path, &inf).unwrap();
        assert_eq!(header.provenance, prov);
        let imgs: Vec<&FeatureImage> = set.iter().map(|s| &s.image).collect();
        let a = infer(&net, &imgs, &inf).unwrap();
        let b = infer(&back, &imgs, &inf).unwrap();
        assert_eq!(a, b);

        // Corrupted and mismatched files are typed errors.
        let good = std::fs::read(&path).unwrap();
        let check = |bytes: Vec<u8>| {
            cnn::parse_weights(&path, &bytes, &inf)
                .map(|_| ())
                .unwrap_err()
        };
        let mut flipped = good.clone();
        let n = flipped.len();
        flipped[n - 10] ^= 0x55;
        assert!(matches!(check(flipped), WeightsError::Corrupt { .. }));
        assert!(matches!(
            check(good[..n - 100].to_vec()),
            WeightsError::Corrupt { .. }
        ));
        assert!(matches!(
            check(b"hello".to_vec()),
            WeightsError::BadMagic { .. }
        ));
        let text = String::from_utf8_lossy(&good).into_owned();
        let other_arch = text.replacen("rf-orien3d cnn v1", "rf-orien3d cnn v0", 1);
        assert!(matches!(
            check(other_arch.into_bytes()),
            WeightsError::Architecture { .. }
        ));
        let other_version = String::from_utf8_lossy(&good).replacen(
            "\"format_version\":1",
            "\"format_version\":9",
            1,
        );
        assert!(matches!(
            check(other_version.into_bytes()),
            WeightsError::Version { .. }
        ));
        let mut header_bad = cnn::MAGIC.to_vec();
        header_bad.extend_from_slice(b"{\"format_version\":1,\"architecture\":3}\n");
        assert!(matches!(check(header_bad), WeightsError::Header { .. }));
        // A payload of the right length and checksum that is not a record.
        let junk = vec![7u8; 64];
        let hdr = cnn::WeightsHeader {
            format_version: 1,
            architecture: cnn::ARCHITECTURE.into(),
            payload_bytes: 64,
            payload_crc32: crc32fast::hash(&junk),
            provenance: prov,
        };
        let mut f = cnn::MAGIC.to_vec();
        f.extend_from_slice(serde_json::to_string(&hdr).unwrap().as_bytes());
        f.push(b'\n');
        f.extend_from_slice(&junk);
        assert!(matches!(check(f), WeightsError::Record { .. }));
    }
}
