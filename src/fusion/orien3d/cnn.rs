//! The CNN of thesis Sec. 5.3.2 / 5.7.2 on CPU with `burn` (its `flex` backend), inference and
//! the weights file.
//!
//! Network (Sec. 5.7.2): input 3 × 46 × 23 (Eq. 5.14's image, channels × azimuth ×
//! elevation); four 3 × 3 'same' convolutions of 8, 16, 32, 32 filters, each followed by batch
//! normalisation and ReLU; 2 × 2 average pooling of stride 2 after the first two; dropout 0.2;
//! a fully connected layer of 2 outputs, `α/180°` and `β/90°`: **regression**, as the thesis
//! does (its "regression layer": mean squared error). The thesis' "first 9 layers" frozen in
//! fine-tuning are input, conv1, bn1, relu1, pool1, conv2, bn2, relu2, pool2: conv1/bn1 and
//! conv2/bn2 here ([`OrientationNet::freeze_early`]).
//!
//! Confidence: the network gives none, so [`infer`] reports `1 − ρ_m*` at the estimated
//! direction (bilinear in channel 2 of the image): how much of the fingerprint the coupling
//! model explains there without multipath (1: all of it; 0: it needs a multipath term as strong
//! as the direct path). Ours, not the thesis'.
//!
//! Weights file ([`save_weights`], [`load_weights`]): a magic line, one line of JSON header
//! (format version, architecture string, payload length and CRC-32, how it was trained), then
//! the payload: burn's burnpack bytes of the module record. Every mismatch is a typed
//! [`WeightsError`].

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{AvgPool2d, AvgPool2dConfig};
use burn::nn::{
    BatchNorm, BatchNormConfig, Dropout, DropoutConfig, Linear, LinearConfig, PaddingConfig2d,
};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::multipath::{FeatureImage, IMAGE_AZIMUTHS, IMAGE_CHANNELS, IMAGE_ELEVATIONS};

/// The architecture, as written in and checked against a weights file.
pub const ARCHITECTURE: &str = "rf-orien3d cnn v1: in 3x46x23; conv3x3 same 8,16,32,32 + batchnorm + relu; avgpool 2x2/2 after conv1, conv2; dropout 0.2; linear 1760->2 (azimuth/180, elevation/90), regression";

/// The weights file's first line.
pub const MAGIC: &[u8] = b"TAGSIGHT-ORIEN3D-CNN\n";
/// The weights file's format version.
pub const WEIGHTS_FORMAT_VERSION: u32 = 1;
/// Largest weights file read, bytes.
pub const MAX_WEIGHTS_BYTES: u64 = 16 << 20;
/// Flattened size after the convolutions: 32 × 11 × 5.
const FLAT: usize = 32 * 11 * 5;

/// The network.
#[derive(Module, Debug)]
pub struct OrientationNet {
    conv1: Conv2d,
    bn1: BatchNorm,
    conv2: Conv2d,
    bn2: BatchNorm,
    conv3: Conv2d,
    bn3: BatchNorm,
    conv4: Conv2d,
    bn4: BatchNorm,
    pool: AvgPool2d,
    dropout: Dropout,
    fc: Linear,
}

fn conv(i: usize, o: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([i, o], [3, 3])
        .with_padding(PaddingConfig2d::Same)
        .init(device)
}

impl OrientationNet {
    /// A freshly initialised network (burn's default initialisers, from the device's seed).
    pub fn new(device: &Device) -> Self {
        Self {
            conv1: conv(3, 8, device),
            bn1: BatchNormConfig::new(8).init(device),
            conv2: conv(8, 16, device),
            bn2: BatchNormConfig::new(16).init(device),
            conv3: conv(16, 32, device),
            bn3: BatchNormConfig::new(32).init(device),
            conv4: conv(32, 32, device),
            bn4: BatchNormConfig::new(32).init(device),
            pool: AvgPool2dConfig::new([2, 2]).with_strides([2, 2]).init(),
            dropout: DropoutConfig::new(0.2).init(),
            fc: LinearConfig::new(FLAT, 2).init(device),
        }
    }

    /// Forward pass: `[n, 3, 46, 23]` → `[n, 2]` (`α/180°`, `β/90°`).
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let x = self
            .pool
            .forward(relu(self.bn1.forward(self.conv1.forward(x))));
        let x = self
            .pool
            .forward(relu(self.bn2.forward(self.conv2.forward(x))));
        let x = relu(self.bn3.forward(self.conv3.forward(x)));
        let x = relu(self.bn4.forward(self.conv4.forward(x)));
        let n = x.dims()[0];
        let x = self.dropout.forward(x.reshape([n, FLAT]));
        self.fc.forward(x)
    }

    /// Freezes the thesis' "first 9 layers" (conv1, bn1, conv2, bn2) for fine-tuning.
    pub fn freeze_early(mut self) -> Self {
        self.conv1 = self.conv1.freeze();
        self.bn1 = self.bn1.freeze();
        self.conv2 = self.conv2.freeze();
        self.bn2 = self.bn2.freeze();
        self
    }
}

/// A batch of feature images as a `[n, 3, 46, 23]` tensor.
pub fn images_tensor(images: &[&FeatureImage], device: &Device) -> Tensor<4> {
    let per = IMAGE_CHANNELS * IMAGE_AZIMUTHS * IMAGE_ELEVATIONS;
    let mut data = Vec::with_capacity(images.len() * per);
    for im in images {
        data.extend_from_slice(&im.data);
    }
    Tensor::from_data(
        TensorData::new(
            data,
            [
                images.len(),
                IMAGE_CHANNELS,
                IMAGE_AZIMUTHS,
                IMAGE_ELEVATIONS,
            ],
        ),
        device,
    )
}

/// One orientation estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orientation {
    /// α, degrees, clamped to `[0, 180]`.
    pub azimuth_deg: f64,
    /// β, degrees, clamped to `[0, 90]`.
    pub elevation_deg: f64,
    /// `1 − ρ_m*` at (α, β) (module documentation), in `[0, 1]`.
    pub confidence: f64,
}

/// Why an image was not accepted for inference.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InferError {
    /// Not a 46 × 23 image.
    #[error("feature image is {0} x {1}, the network takes 46 x 23")]
    Size(usize, usize),
    /// A value is not finite.
    #[error("feature image has a non-finite value")]
    NonFinite,
    /// The network's output is not finite.
    #[error("the network's output is not finite")]
    Output,
}

fn check_image(im: &FeatureImage) -> Result<(), InferError> {
    if im.n_azimuth != IMAGE_AZIMUTHS
        || im.n_elevation != IMAGE_ELEVATIONS
        || im.data.len() != IMAGE_CHANNELS * IMAGE_AZIMUTHS * IMAGE_ELEVATIONS
    {
        return Err(InferError::Size(im.n_azimuth, im.n_elevation));
    }
    if im.data.iter().any(|v| !v.is_finite()) {
        return Err(InferError::NonFinite);
    }
    Ok(())
}

/// `ρ_m*` at fractional grid position `(a, e)`, bilinear.
fn rho_at(im: &FeatureImage, a: f64, e: f64) -> f64 {
    let a = a.clamp(0.0, (im.n_azimuth - 1) as f64);
    let e = e.clamp(0.0, (im.n_elevation - 1) as f64);
    let (a0, e0) = (a.floor() as usize, e.floor() as usize);
    let (a1, e1) = (
        (a0 + 1).min(im.n_azimuth - 1),
        (e0 + 1).min(im.n_elevation - 1),
    );
    let (fa, fe) = (a - a0 as f64, e - e0 as f64);
    let v = |a, e| f64::from(im.at(2, a, e));
    (v(a0, e0) * (1.0 - fe) + v(a0, e1) * fe) * (1.0 - fa)
        + (v(a1, e0) * (1.0 - fe) + v(a1, e1) * fe) * fa
}

/// Inference on a batch: feature image → (azimuth, elevation, confidence). The network must be
/// in evaluation mode ([`Module::valid`]); images on the thesis' grid (α = 0..180°,
/// β = 0..88° in 4° steps).
pub fn infer(
    net: &OrientationNet,
    images: &[&FeatureImage],
    device: &Device,
) -> Result<Vec<Orientation>, InferError> {
    for im in images {
        check_image(im)?;
    }
    if images.is_empty() {
        return Ok(Vec::new());
    }
    let out = net.forward(images_tensor(images, device));
    let v: Vec<f32> = out
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|_| InferError::Output)?;
    let mut res = Vec::with_capacity(images.len());
    for (i, im) in images.iter().enumerate() {
        let (a, b) = (f64::from(v[2 * i]), f64::from(v[2 * i + 1]));
        if !(a.is_finite() && b.is_finite()) {
            return Err(InferError::Output);
        }
        let az = (a * 180.0).clamp(0.0, 180.0);
        let el = (b * 90.0).clamp(0.0, 90.0);
        let rho = rho_at(im, az / 4.0, el / 4.0);
        res.push(Orientation {
            azimuth_deg: az,
            elevation_deg: el,
            confidence: (1.0 - rho).clamp(0.0, 1.0),
        });
    }
    Ok(res)
}

/// How the weights were made (written in the header; not checked on load).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// The command line or tool.
    pub made_by: String,
    /// Seed.
    pub seed: u64,
    /// Pre-training samples seen.
    pub pretrain_samples: u64,
    /// Fine-tuning samples (the "measured" set).
    pub finetune_samples: u64,
    /// The pattern file the model was built from.
    pub pattern_file: String,
}

/// The weights file's header line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeightsHeader {
    /// [`WEIGHTS_FORMAT_VERSION`].
    pub format_version: u32,
    /// [`ARCHITECTURE`].
    pub architecture: String,
    /// Payload bytes.
    pub payload_bytes: u64,
    /// CRC-32 (IEEE) of the payload.
    pub payload_crc32: u32,
    /// How the weights were made.
    pub provenance: Provenance,
}

/// Why a weights file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// I/O.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// Larger than [`MAX_WEIGHTS_BYTES`].
    #[error("{}: {size} bytes, more than the {MAX_WEIGHTS_BYTES} a weights file may have", path.display())]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size.
        size: u64,
    },
    /// Not a weights file.
    #[error("{}: not an RF-Orien3D weights file (no {:?} first line)", path.display(), String::from_utf8_lossy(MAGIC))]
    BadMagic {
        /// The file.
        path: PathBuf,
    },
    /// The header line is not valid.
    #[error("{}: line 2 (header): {message}", path.display())]
    Header {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Another format version.
    #[error("{}: format version {found}, this build reads {WEIGHTS_FORMAT_VERSION}", path.display())]
    Version {
        /// The file.
        path: PathBuf,
        /// The file's version.
        found: u32,
    },
    /// Weights of another network.
    #[error("{}: weights of another network: {found:?}, this build runs {ARCHITECTURE:?}", path.display())]
    Architecture {
        /// The file.
        path: PathBuf,
        /// The file's architecture string.
        found: String,
    },
    /// The payload's length or checksum is wrong (truncated or corrupted).
    #[error("{}: payload {what} (truncated or corrupted file)", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Which check failed.
        what: String,
    },
    /// burn refused the record (missing tensors, shape mismatch).
    #[error("{}: the weights do not fit the network: {message}", path.display())]
    Record {
        /// The file.
        path: PathBuf,
        /// burn's message.
        message: String,
    },
}

/// Serialises a network and its header.
pub fn weights_bytes(net: &OrientationNet, provenance: Provenance) -> Result<Vec<u8>, String> {
    let payload = net
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| e.to_string())?;
    let payload: &[u8] = &payload;
    let header = WeightsHeader {
        format_version: WEIGHTS_FORMAT_VERSION,
        architecture: ARCHITECTURE.to_string(),
        payload_bytes: payload.len() as u64,
        payload_crc32: crc32fast::hash(payload),
        provenance,
    };
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(
        serde_json::to_string(&header)
            .map_err(|e| e.to_string())?
            .as_bytes(),
    );
    out.push(b'\n');
    out.extend_from_slice(payload);
    Ok(out)
}

/// Writes a weights file (atomically: a temporary file renamed).
pub fn save_weights(
    path: &Path,
    net: &OrientationNet,
    provenance: Provenance,
) -> Result<(), WeightsError> {
    let io = |source| WeightsError::Io {
        path: path.to_path_buf(),
        source,
    };
    let bytes = weights_bytes(net, provenance).map_err(|m| WeightsError::Record {
        path: path.to_path_buf(),
        message: m,
    })?;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(io)?;
    std::io::Write::write_all(&mut tmp, &bytes).map_err(io)?;
    tmp.persist(path).map_err(|e| io(e.error))?;
    Ok(())
}

/// Reads a weights file into a network on `device` (in evaluation mode).
pub fn load_weights(
    path: &Path,
    device: &Device,
) -> Result<(OrientationNet, WeightsHeader), WeightsError> {
    let bytes = match crate::bounded_read::read_capped(path, MAX_WEIGHTS_BYTES) {
        Err(source) => {
            return Err(WeightsError::Io {
                path: path.to_path_buf(),
                source,
            })
        }
        Ok(Err(t)) => {
            return Err(WeightsError::TooLarge {
                path: path.to_path_buf(),
                size: t.size,
            })
        }
        Ok(Ok(b)) => b,
    };
    parse_weights(path, &bytes, device)
}

/// [`load_weights`] on bytes already read (`path` names them in errors).
pub fn parse_weights(
    path: &Path,
    bytes: &[u8],
    device: &Device,
) -> Result<(OrientationNet, WeightsHeader), WeightsError> {
    let p = || path.to_path_buf();
    let rest = bytes
        .strip_prefix(MAGIC)
        .ok_or_else(|| WeightsError::BadMagic { path: p() })?;
    let nl = rest
        .iter()
        .take(64 << 10)
        .position(|&b| b == b'\n')
        .ok_or_else(|| WeightsError::Header {
            path: p(),
            message: "no end of line within 64 KiB".into(),
        })?;
    let (line, payload) = (&rest[..nl], &rest[nl + 1..]);
    // The version first, so that a future header is refused by its version, not its fields.
    #[derive(Deserialize)]
    struct Version {
        format_version: u32,
    }
    let v: Version = serde_json::from_slice(line).map_err(|e| WeightsError::Header {
        path: p(),
        message: e.to_string(),
    })?;
    if v.format_version != WEIGHTS_FORMAT_VERSION {
        return Err(WeightsError::Version {
            path: p(),
            found: v.format_version,
        });
    }
    let mut de = serde_json::Deserializer::from_slice(line);
    let header: WeightsHeader =
        serde_path_to_error::deserialize(&mut de).map_err(|e| WeightsError::Header {
            path: p(),
            message: e.to_string(),
        })?;
    if header.architecture != ARCHITECTURE {
        return Err(WeightsError::Architecture {
            path: p(),
            found: header.architecture,
        });
    }
    if payload.len() as u64 != header.payload_bytes {
        return Err(WeightsError::Corrupt {
            path: p(),
            what: format!(
                "is {} bytes, the header says {}",
                payload.len(),
                header.payload_bytes
            ),
        });
    }
    if crc32fast::hash(payload) != header.payload_crc32 {
        return Err(WeightsError::Corrupt {
            path: p(),
            what: "checksum differs".into(),
        });
    }
    let owned = payload.to_vec();
    let device2 = device.clone();
    // burn's decoder is not ours: a panic in it is an error here, never a crash.
    let loaded = std::panic::catch_unwind(move || {
        let record =
            burn::store::ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(owned))
                .map_err(|e| e.to_string())?;
        OrientationNet::new(&device2)
            .try_load_record(record)
            .map_err(|e| e.to_string())
    })
    .map_err(|_| WeightsError::Record {
        path: p(),
        message: "the record decoder panicked".into(),
    })?
    .map_err(|m| WeightsError::Record {
        path: p(),
        message: m,
    })?;
    Ok((loaded.valid(), header))
}
