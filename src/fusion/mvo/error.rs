//! Why RF-MVO gives no estimate: one typed reason per way the input or the geometry can fail
//! (issue 13, "Bad input"). Every function of the module returns one of these instead of a
//! NaN or an infinite value.

/// What went wrong, with the numbers that show it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MvoError {
    /// A setting is out of its domain.
    #[error("mvo settings: {field}: {reason}")]
    InvalidSettings {
        /// The setting (the config key where there is one).
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// No virtual array was given.
    #[error("no antenna array given")]
    NoArrays,
    /// An antenna has fewer reads than one array needs (Sec. 4.3.1: L elements).
    #[error("antenna {antenna}: {reads} reads, an array needs {needed}")]
    TooFewReads {
        /// Reader antenna port.
        antenna: u16,
        /// Reads available.
        reads: usize,
        /// L.
        needed: usize,
    },
    /// An input value is NaN or infinite (or a coordinate beyond
    /// [`super::array::MAX_COORDINATE`]).
    #[error("{what} #{index} is not finite or out of range")]
    NonFinite {
        /// Which value.
        what: &'static str,
        /// Its position in the input.
        index: usize,
    },
    /// Reads of one antenna are not in strictly increasing time order.
    #[error("antenna {antenna}: read #{index} is not later than the read before it")]
    OutOfOrder {
        /// Reader antenna port.
        antenna: u16,
        /// The read that is not later.
        index: usize,
    },
    /// A carrier frequency outside 1 MHz..100 GHz.
    #[error("read #{index}: carrier frequency {frequency_hz} Hz is not usable")]
    InvalidFrequency {
        /// The read.
        index: usize,
        /// Its frequency.
        frequency_hz: f64,
    },
    /// An array's length differs from L.
    #[error("antenna {antenna}: an array of {len} elements, L is {expected}")]
    ArrayLength {
        /// Reader antenna port.
        antenna: u16,
        /// Its length.
        len: usize,
        /// L.
        expected: usize,
    },
    /// Two arrays of one antenna claim the same window index.
    #[error("antenna {antenna}: two arrays with index {index}")]
    DuplicateArray {
        /// Reader antenna port.
        antenna: u16,
        /// The index.
        index: usize,
    },
    /// Fewer antennas than Eq. 4.12 is run with (M).
    #[error("reads from {found} antenna(s), {needed} needed")]
    TooFewAntennas {
        /// Antennas with an array.
        found: usize,
        /// The setting `min_antennas`.
        needed: usize,
    },
    /// Too few usable phase differences in an array (frequency hops without hardware offsets
    /// leave pairs out, Eq. 4.5).
    #[error("antenna {antenna}: {usable} usable phase differences, {needed} needed")]
    TooFewPairs {
        /// Reader antenna port.
        antenna: u16,
        /// Pairs on one channel (or with both offsets known).
        usable: usize,
        /// The least the settings accept.
        needed: usize,
    },
    /// The camera did not move within an array: Eq. 4.8-4.9 divide by ‖ΔX_C‖.
    #[error("the camera does not move within the array")]
    NoMotion,
    /// Eq. 4.8's γ_min is not below Eq. 4.9's γ_max (intersected with the configured bounds).
    #[error("empty scale range: γ_min {min} >= γ_max {max} (Eq. 4.8-4.9)")]
    EmptyScaleRange {
        /// The lower bound.
        min: f64,
        /// The upper bound.
        max: f64,
    },
    /// The γ grid of Eq. 4.12 would have more steps than [`super::scale::MAX_SCALE_STEPS`].
    #[error("the scale grid would have {steps} steps")]
    ScaleGridTooLarge {
        /// Steps it would have.
        steps: f64,
    },
    /// Fewer than two lines for Eq. 4.15-4.18's intersection.
    #[error("{lines} line(s), an intersection needs 2")]
    TooFewLines {
        /// Lines given.
        lines: usize,
    },
    /// The lines are parallel or nearly so: no point is nearest to all of them.
    #[error("the DOA lines are (nearly) parallel: singular value ratio {condition:e}")]
    ParallelLines {
        /// Smallest over largest singular value of Σ(I − uuᵀ).
        condition: f64,
    },
    /// GᵀG of Eq. 4.30 is singular: the geometry does not constrain both horizontal axes.
    #[error("HDOP: GᵀG is singular (determinant {determinant:e}, Eq. 4.30)")]
    SingularHdop {
        /// det(GᵀG).
        determinant: f64,
    },
    /// The tag estimate coincides with an antenna position: Eq. 4.26 divides by d*.
    #[error("the tag estimate coincides with an antenna position")]
    TagAtAntenna,
    /// The estimate lies behind the antennas (against the boresight), where they cannot read a
    /// tag, and its mirror image across the antenna positions' plane does not fit in front.
    #[error("the tag estimate lies behind the antennas")]
    BehindAntennas,
    /// The optimisation left the domain (non-positive scale, non-finite value).
    #[error("the optimisation diverged: {what}")]
    Diverged {
        /// What left the domain.
        what: &'static str,
    },
    /// Every array failed; the most frequent reason is kept.
    #[error("no array gave an estimate ({arrays} tried); most often: {reason}")]
    NoEstimate {
        /// Arrays tried.
        arrays: usize,
        /// The most frequent reason.
        reason: Box<MvoError>,
    },
}

impl MvoError {
    /// A short stable name per variant, for counters on `status`.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::InvalidSettings { .. } => "invalid_settings",
            Self::NoArrays => "no_arrays",
            Self::TooFewReads { .. } => "too_few_reads",
            Self::NonFinite { .. } => "non_finite",
            Self::OutOfOrder { .. } => "out_of_order",
            Self::InvalidFrequency { .. } => "invalid_frequency",
            Self::ArrayLength { .. } => "array_length",
            Self::DuplicateArray { .. } => "duplicate_array",
            Self::TooFewAntennas { .. } => "too_few_antennas",
            Self::TooFewPairs { .. } => "too_few_pairs",
            Self::NoMotion => "no_motion",
            Self::EmptyScaleRange { .. } => "empty_scale_range",
            Self::ScaleGridTooLarge { .. } => "scale_grid_too_large",
            Self::TooFewLines { .. } => "too_few_lines",
            Self::ParallelLines { .. } => "parallel_lines",
            Self::SingularHdop { .. } => "singular_hdop",
            Self::TagAtAntenna => "tag_at_antenna",
            Self::BehindAntennas => "behind_antennas",
            Self::Diverged { .. } => "diverged",
            Self::NoEstimate { .. } => "no_estimate",
        }
    }
}
