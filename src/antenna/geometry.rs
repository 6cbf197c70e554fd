//! Wire models of the antennas we simulate, from plain parameter structs: a straight dipole, a
//! meandered dipole (an RFID tag's printed antenna) and a pair of tags side by side.
//!
//! Everything is in the **array frame** of the thesis' Eq. 5.30 (and of `sim::scene`): x from
//! the first tag to the second, y along the (parallel) dipoles, z the normal of the board the
//! tags lie on, origin at the array centre. A single antenna is centred on the origin with its
//! dipole axis along y. A direction (azimuth α, elevation β) is
//! `(cos β cos α, cos β sin α, sin β)`, so NEC's polar angles are θ = 90° − β, φ = α.
//!
//! NEC2 models thin round wires only. A printed trace (a flat strip of width `w` and negligible
//! thickness) is replaced by the round wire of the same far field and nearly the same
//! impedance, the *equivalent radius* `a = w/4` (the strip's charge sits at its edges; Balanis,
//! "Antenna Theory", Sec. 9.7: a flat strip of width w ≈ a cylinder of radius w/4):
//! [`strip_equivalent_radius`]. The approximation holds while `w` is small against the
//! wavelength and against the gaps between neighbouring traces; the substrate (PET, a few µm of
//! adhesive) and the chip's package are not modelled at all.

use serde::{Deserialize, Serialize};

/// Speed of light in vacuum, m/s (SI, exact).
pub const SPEED_OF_LIGHT_MPS: f64 = 299_792_458.0;

/// The thesis' operating frequency: 920.625 MHz (Sec. 5.4, Table 5.2).
pub const THESIS_FREQUENCY_HZ: f64 = 920.625e6;

/// The thesis' tag spacing in the two-tag array, m (Sec. 5.7.2: 4 cm).
pub const THESIS_SPACING_M: f64 = 0.04;

/// Equivalent round-wire radius of a flat strip of width `width_m`: `w/4` (see the module
/// documentation).
pub fn strip_equivalent_radius(width_m: f64) -> f64 {
    width_m / 4.0
}

/// Wavelength in free space at `frequency_hz`, m.
pub fn wavelength_m(frequency_hz: f64) -> f64 {
    SPEED_OF_LIGHT_MPS / frequency_hz
}

/// A point in the array frame, metres.
pub type Point = [f64; 3];

/// One straight wire of the structure: NEC's GW card.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wire {
    /// NEC tag number (≥ 1); loads and sources address segments as (tag, segment).
    pub tag: u32,
    /// Number of segments (≥ 1).
    pub segments: u32,
    /// First end, m.
    pub start: Point,
    /// Second end, m.
    pub end: Point,
    /// Wire radius, m.
    pub radius_m: f64,
}

impl Wire {
    /// Length, m.
    pub fn length_m(&self) -> f64 {
        let d = [
            self.end[0] - self.start[0],
            self.end[1] - self.start[1],
            self.end[2] - self.start[2],
        ];
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    }

    /// Length of one segment, m.
    pub fn segment_length_m(&self) -> f64 {
        self.length_m() / f64::from(self.segments.max(1))
    }
}

/// Where an antenna's terminals are: one segment of one wire (NEC's delta-gap source or load
/// sits on a whole segment).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Port {
    /// NEC tag of the wire.
    pub tag: u32,
    /// Segment number within that wire, 1-based.
    pub segment: u32,
}

/// A wire structure with its antenna ports (one per tag of a pair).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Structure {
    /// The wires.
    pub wires: Vec<Wire>,
    /// The ports, in antenna order.
    pub ports: Vec<Port>,
}

impl Structure {
    /// Total number of segments.
    pub fn segments(&self) -> u64 {
        self.wires.iter().map(|w| u64::from(w.segments)).sum()
    }

    /// The mirror image through the y-z plane (x → −x).
    pub fn mirrored_x(&self) -> Self {
        let m = |p: Point| [-p[0], p[1], p[2]];
        Self {
            wires: self
                .wires
                .iter()
                .map(|w| Wire {
                    start: m(w.start),
                    end: m(w.end),
                    ..*w
                })
                .collect(),
            ports: self.ports.clone(),
        }
    }

    /// Moved by `d`, m.
    pub fn translated(&self, d: Point) -> Self {
        let t = |p: Point| [p[0] + d[0], p[1] + d[1], p[2] + d[2]];
        Self {
            wires: self
                .wires
                .iter()
                .map(|w| Wire {
                    start: t(w.start),
                    end: t(w.end),
                    ..*w
                })
                .collect(),
            ports: self.ports.clone(),
        }
    }

    /// This structure and `other` as one, `other`'s tags renumbered after this one's.
    pub fn joined(&self, other: &Structure) -> Self {
        let offset = self.wires.iter().map(|w| w.tag).max().unwrap_or(0);
        let mut out = self.clone();
        out.wires.extend(other.wires.iter().map(|w| Wire {
            tag: w.tag + offset,
            ..*w
        }));
        out.ports.extend(other.ports.iter().map(|p| Port {
            tag: p.tag + offset,
            segment: p.segment,
        }));
        out
    }
}

/// A wrong geometry parameter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value}: {why}")]
pub struct GeometryError {
    /// The parameter, as named in the structs and pattern files (`meander_dipole.turns`).
    pub field: String,
    /// Its value.
    pub value: f64,
    /// What is wrong.
    pub why: String,
}

fn check(field: &str, value: f64, ok: bool, why: &str) -> Result<(), GeometryError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(GeometryError {
            field: field.to_owned(),
            value,
            why: if value.is_finite() {
                why.to_owned()
            } else {
                "must be a finite number".to_owned()
            },
        })
    }
}

/// The chip's impedance, terminating a tag that is not the one being excited.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ChipImpedance {
    /// A short circuit across the terminals: a plain wire (a dipole without a chip).
    Short,
    /// A given impedance at the operating frequency (NEC LD type 4).
    Ohms {
        /// Resistance, Ω.
        resistance_ohm: f64,
        /// Reactance, Ω (a tag chip is capacitive: negative).
        reactance_ohm: f64,
    },
    /// The complex conjugate of the tag's own input impedance, alone in free space, at the
    /// operating frequency (computed by NEC2 first): the thesis' "the RFID chip impedance is
    /// matched to the tag antenna impedance" (Sec. 5.4).
    ConjugateMatch,
}

/// A straight centre-fed dipole along y, centred on the origin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StraightDipole {
    /// End-to-end length, m.
    pub length_m: f64,
    /// Wire radius, m.
    pub wire_radius_m: f64,
    /// Number of segments: odd, so that the feed is the centre segment.
    pub segments: u32,
    /// The chip across the feed when the dipole is the terminated one of a pair.
    pub chip: ChipImpedance,
}

impl StraightDipole {
    /// A half-wave dipole at `frequency_hz`: exact half wavelength, radius 1e-4 λ, 21
    /// segments, no chip (the textbook check of the solver chain).
    pub fn half_wave(frequency_hz: f64) -> Self {
        let lambda = wavelength_m(frequency_hz);
        Self {
            length_m: lambda / 2.0,
            wire_radius_m: 1e-4 * lambda,
            segments: 21,
            chip: ChipImpedance::Short,
        }
    }

    /// Checks the parameters (not the frequency-dependent segmentation: see
    /// [`super::deck::Deck::validate`]).
    pub fn validate(&self) -> Result<(), GeometryError> {
        check(
            "straight_dipole.length_m",
            self.length_m,
            self.length_m > 0.0,
            "must be > 0",
        )?;
        check(
            "straight_dipole.wire_radius_m",
            self.wire_radius_m,
            self.wire_radius_m > 0.0 && self.wire_radius_m < self.length_m / 2.0,
            "must be > 0 and well below the length",
        )?;
        check(
            "straight_dipole.segments",
            f64::from(self.segments),
            self.segments % 2 == 1 && self.segments <= MAX_WIRE_SEGMENTS,
            "must be odd (the feed is the centre segment) and at most 999",
        )?;
        check_chip("straight_dipole.chip", &self.chip)
    }

    /// The wire model: one wire, the port on its centre segment.
    pub fn structure(&self) -> Result<Structure, GeometryError> {
        self.validate()?;
        let h = self.length_m / 2.0;
        Ok(Structure {
            wires: vec![Wire {
                tag: 1,
                segments: self.segments,
                start: [0.0, -h, 0.0],
                end: [0.0, h, 0.0],
                radius_m: self.wire_radius_m,
            }],
            ports: vec![Port {
                tag: 1,
                segment: self.segments / 2 + 1,
            }],
        })
    }
}

/// Most segments one wire may have (keeps a deck line and NEC's matrix small).
const MAX_WIRE_SEGMENTS: u32 = 999;

/// A meandered dipole, the usual shape of a UHF RFID tag's printed antenna: a straight feed
/// section across the chip in the middle, and on each side an arm folded into `turns`
/// rectangular meanders that zig-zag across the tag's width.
///
/// The layout (upper arm, y > 0; the lower arm is its mirror image y → −y):
///
/// ```text
///   y = L/2   +--------+            each turn: a riser of p/2 on one side, a crossing of
///             |        |            the full width, a riser of p/2 on the other side, a
///             +----    |            crossing back; p = (L/2 − g/2) / turns. The arm starts
///                 |    |            with a half crossing from the feed (x = 0) to x = +w/2
///   y = g/2       +----+            and ends on a riser at y = L/2.
///   feed      ====|====  (x = 0, from y = −g/2 to g/2: the chip's segment)
/// ```
///
/// The overall outline is `width_m` × `length_m` (x × y), as a tag's inlay is measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeanderDipole {
    /// Overall length along y (the long side of the inlay), m.
    pub length_m: f64,
    /// Overall width along x (the meanders' amplitude), m.
    pub width_m: f64,
    /// Meander turns in each arm (0: a straight dipole with a feed section).
    pub turns: u32,
    /// Wire radius, m; for a printed trace of width `t`, [`strip_equivalent_radius`]`(t)`.
    pub wire_radius_m: f64,
    /// Length of the feed section across the chip (one segment, the port), m.
    pub feed_gap_m: f64,
    /// Longest segment the arms are cut into, m (NEC2 wants ≤ λ/10 and ≥ ~8 radii); the feed
    /// section is always one segment.
    pub max_segment_m: f64,
    /// The chip across the feed.
    pub chip: ChipImpedance,
}

impl MeanderDipole {
    /// A tag shaped like the thesis' Impinj E51 (Sec. 5.4: 8 mm × 95 mm; its photo-derived
    /// model is 8.02 mm × 94.05 mm): 94 mm × 8 mm, 9 turns a side, a 1 mm trace (equivalent
    /// radius 0.25 mm), a 2 mm feed section, segments of at most 1.5 mm, the chip conjugate-
    /// matched. The trace width and the number of turns are assumed (the thesis gives only the
    /// outline): with them NEC2 gives 44.3 + j166.7 Ω at 920.625 MHz, inductive as a tag's
    /// antenna is made to be (the thesis' Matlab model of the outline: 9.04 + j182.23 Ω).
    ///
    /// The segment length is a compromise NEC2 imposes on a meander: the folds want short
    /// segments, the thin-wire kernel wants segments of at least ~8 radii. Measured on this tag
    /// (docs/BENCHMARKS.md): segments of 3 mm (one per 2.6 mm riser) put X 15 % high (192.6 Ω);
    /// 2, 1.5 and 1 mm agree within 4 % (161.9, 166.7, 160.2 Ω), the pair's peak embedded
    /// directivity within 0.2 dB (4.55, 4.53, 4.33 dBi). 1.5 mm is 5 radii on the risers.
    pub fn e51_like() -> Self {
        Self {
            length_m: 0.094,
            width_m: 0.008,
            turns: 9,
            wire_radius_m: strip_equivalent_radius(0.001),
            feed_gap_m: 0.002,
            max_segment_m: 0.0015,
            chip: ChipImpedance::ConjugateMatch,
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), GeometryError> {
        let f = |k: &str| format!("meander_dipole.{k}");
        check(
            &f("length_m"),
            self.length_m,
            self.length_m > 0.0,
            "must be > 0",
        )?;
        check(
            &f("width_m"),
            self.width_m,
            self.width_m > 0.0,
            "must be > 0",
        )?;
        check(
            &f("feed_gap_m"),
            self.feed_gap_m,
            self.feed_gap_m > 0.0 && self.feed_gap_m < self.length_m,
            "must be > 0 and shorter than the length",
        )?;
        check(
            &f("wire_radius_m"),
            self.wire_radius_m,
            self.wire_radius_m > 0.0,
            "must be > 0",
        )?;
        check(
            &f("max_segment_m"),
            self.max_segment_m,
            self.max_segment_m > 0.0,
            "must be > 0",
        )?;
        check(
            &f("turns"),
            f64::from(self.turns),
            self.turns <= 200,
            "must be at most 200",
        )?;
        if self.turns > 0 {
            let half_pitch = self.half_pitch_m();
            // Neighbouring crossings are half_pitch apart, risers on one side `width` apart:
            // thin-wire theory needs gaps of several radii.
            check(
                &f("turns"),
                f64::from(self.turns),
                half_pitch >= 4.0 * self.wire_radius_m,
                "too many turns for the length: neighbouring crossings closer than 4 wire radii",
            )?;
            check(
                &f("width_m"),
                self.width_m,
                self.width_m >= 4.0 * self.wire_radius_m,
                "must be at least 4 wire radii",
            )?;
        }
        check_chip("meander_dipole.chip", &self.chip)
    }

    fn half_pitch_m(&self) -> f64 {
        (self.length_m - self.feed_gap_m) / 2.0 / f64::from(self.turns.max(1)) / 2.0
    }

    /// The polyline of the upper arm, from the feed end (0, g/2) to the tip.
    fn arm(&self) -> Vec<Point> {
        let y0 = self.feed_gap_m / 2.0;
        if self.turns == 0 {
            return vec![[0.0, y0, 0.0], [0.0, self.length_m / 2.0, 0.0]];
        }
        let hp = self.half_pitch_m();
        let mut x = self.width_m / 2.0;
        let mut pts = vec![[0.0, y0, 0.0], [x, y0, 0.0]];
        let risers = 2 * self.turns;
        for k in 1..=risers {
            // The last riser ends exactly at the tip (no accumulated rounding).
            let y = if k == risers {
                self.length_m / 2.0
            } else {
                y0 + hp * f64::from(k)
            };
            pts.push([x, y, 0.0]);
            if k < risers {
                x = -x;
                pts.push([x, y, 0.0]);
            }
        }
        pts
    }

    /// The wire model: tag 1 is the feed section (one segment, the port), then the upper arm's
    /// wires, then the lower arm's.
    pub fn structure(&self) -> Result<Structure, GeometryError> {
        self.validate()?;
        let y0 = self.feed_gap_m / 2.0;
        let mut wires = vec![Wire {
            tag: 1,
            segments: 1,
            start: [0.0, -y0, 0.0],
            end: [0.0, y0, 0.0],
            radius_m: self.wire_radius_m,
        }];
        let arm = self.arm();
        for sign in [1.0, -1.0] {
            for pair in arm.windows(2) {
                let (a, b) = (pair[0], pair[1]);
                let start = [a[0], sign * a[1], 0.0];
                let end = [b[0], sign * b[1], 0.0];
                let mut w = Wire {
                    tag: wires.len() as u32 + 1,
                    segments: 1,
                    start,
                    end,
                    radius_m: self.wire_radius_m,
                };
                let n = (w.length_m() / self.max_segment_m).ceil();
                check(
                    "meander_dipole.max_segment_m",
                    self.max_segment_m,
                    n <= f64::from(MAX_WIRE_SEGMENTS),
                    "too short for the wires: more than 999 segments on one wire",
                )?;
                w.segments = (n as u32).max(1);
                wires.push(w);
            }
        }
        Ok(Structure {
            wires,
            ports: vec![Port { tag: 1, segment: 1 }],
        })
    }
}

fn check_chip(field: &str, chip: &ChipImpedance) -> Result<(), GeometryError> {
    if let ChipImpedance::Ohms {
        resistance_ohm,
        reactance_ohm,
    } = *chip
    {
        check(
            &format!("{field}.resistance_ohm"),
            resistance_ohm,
            resistance_ohm >= 0.0,
            "must be >= 0 (a passive chip)",
        )?;
        check(&format!("{field}.reactance_ohm"), reactance_ohm, true, "")?;
    }
    Ok(())
}

/// One tag's antenna.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TagModel {
    /// A straight dipole.
    StraightDipole(StraightDipole),
    /// A meandered dipole.
    MeanderDipole(MeanderDipole),
}

impl TagModel {
    /// The wire model, centred on the origin, dipole along y.
    pub fn structure(&self) -> Result<Structure, GeometryError> {
        match self {
            TagModel::StraightDipole(d) => d.structure(),
            TagModel::MeanderDipole(m) => m.structure(),
        }
    }

    /// The chip across the feed.
    pub fn chip(&self) -> ChipImpedance {
        match self {
            TagModel::StraightDipole(d) => d.chip,
            TagModel::MeanderDipole(m) => m.chip,
        }
    }

    /// Extent along x, m (for the spacing check): the meander's width, or the wire diameter.
    pub fn width_m(&self) -> f64 {
        match self {
            TagModel::StraightDipole(d) => 2.0 * d.wire_radius_m,
            TagModel::MeanderDipole(m) => m.width_m + 2.0 * m.wire_radius_m,
        }
    }
}

/// Two identical tags side by side, parallel, `spacing_m` apart along x (centre to centre):
/// tag 1 at x = −D/2, tag 2 its mirror image at x = +D/2 (the thesis' "two mirror-symmetric
/// tag elements", Sec. 5.4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagPair {
    /// Each tag's antenna (tag 2 is mirrored).
    pub tag: TagModel,
    /// Centre-to-centre spacing D, m.
    pub spacing_m: f64,
}

impl TagPair {
    /// Checks the parameters: the tags must not touch.
    pub fn validate(&self) -> Result<(), GeometryError> {
        self.tag.structure()?;
        check(
            "tag_pair.spacing_m",
            self.spacing_m,
            self.spacing_m > self.tag.width_m(),
            &format!(
                "must exceed the tag's width ({} m): the tags would touch",
                self.tag.width_m()
            ),
        )
    }

    /// The wire model: ports\[0\] is tag 1's feed, ports\[1\] tag 2's.
    pub fn structure(&self) -> Result<Structure, GeometryError> {
        self.validate()?;
        let one = self.tag.structure()?;
        let h = self.spacing_m / 2.0;
        let t1 = one.translated([-h, 0.0, 0.0]);
        let t2 = one.mirrored_x().translated([h, 0.0, 0.0]);
        Ok(t1.joined(&t2))
    }

    /// The centres of the two tags, m.
    pub fn centres(&self) -> [Point; 2] {
        let h = self.spacing_m / 2.0;
        [[-h, 0.0, 0.0], [h, 0.0, 0.0]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_wave_dipole_is_one_wire_fed_in_the_middle() {
        let d = StraightDipole::half_wave(299.792458e6);
        let s = d.structure().unwrap();
        assert_eq!(s.wires.len(), 1);
        assert!((s.wires[0].length_m() - 0.5).abs() < 1e-12);
        assert_eq!(
            s.ports,
            vec![Port {
                tag: 1,
                segment: 11
            }]
        );
    }

    #[test]
    fn even_segment_counts_are_refused() {
        let mut d = StraightDipole::half_wave(1e9);
        d.segments = 20;
        let e = d.structure().unwrap_err();
        assert_eq!(e.field, "straight_dipole.segments");
    }

    #[test]
    fn meander_arm_fills_the_outline_and_is_connected() {
        let m = MeanderDipole::e51_like();
        let s = m.structure().unwrap();
        // feed + 2 arms of (1 half crossing + 2·turns risers + (2·turns − 1) crossings)
        assert_eq!(s.wires.len(), 1 + 2 * (4 * m.turns as usize));
        let (mut xmax, mut ymax) = (0.0f64, 0.0f64);
        for w in &s.wires {
            for p in [w.start, w.end] {
                xmax = xmax.max(p[0].abs());
                ymax = ymax.max(p[1].abs());
            }
        }
        assert!((xmax - m.width_m / 2.0).abs() < 1e-12);
        assert!((ymax - m.length_m / 2.0).abs() < 1e-12);
        // Each arm is a chain: every wire starts where the previous one ended.
        let arm = &s.wires[1..1 + 4 * m.turns as usize];
        for w in arm.windows(2) {
            assert_eq!(w[0].end, w[1].start);
        }
        assert_eq!(arm[0].start, s.wires[0].end);
        // Segments no longer than asked (the feed section is one segment whatever its length),
        // at least 5 radii for this default.
        for w in &s.wires[1..] {
            assert!(w.segment_length_m() <= m.max_segment_m + 1e-12);
            assert!(w.segment_length_m() >= 5.0 * m.wire_radius_m - 1e-12);
        }
    }

    #[test]
    fn pair_is_mirror_symmetric_and_spaced() {
        let pair = TagPair {
            tag: TagModel::MeanderDipole(MeanderDipole::e51_like()),
            spacing_m: 0.04,
        };
        let s = pair.structure().unwrap();
        let n = s.wires.len() / 2;
        for (a, b) in s.wires[..n].iter().zip(&s.wires[n..]) {
            assert_eq!(b.tag, a.tag + n as u32);
            for (p, q) in [(a.start, b.start), (a.end, b.end)] {
                assert!((p[0] + q[0]).abs() < 1e-12);
                assert_eq!(p[1], q[1]);
            }
        }
        assert_eq!(s.ports[0], Port { tag: 1, segment: 1 });
        assert_eq!(
            s.ports[1],
            Port {
                tag: 1 + n as u32,
                segment: 1
            }
        );
        assert!((s.wires[0].start[0] + 0.02).abs() < 1e-12);
    }

    #[test]
    fn touching_tags_are_refused() {
        let pair = TagPair {
            tag: TagModel::MeanderDipole(MeanderDipole::e51_like()),
            spacing_m: 0.008,
        };
        assert_eq!(pair.validate().unwrap_err().field, "tag_pair.spacing_m");
    }

    #[test]
    fn too_many_turns_are_refused() {
        let mut m = MeanderDipole::e51_like();
        m.turns = 60;
        assert_eq!(m.validate().unwrap_err().field, "meander_dipole.turns");
        m.turns = 9;
        m.width_m = f64::NAN;
        let e = m.validate().unwrap_err();
        assert_eq!(e.why, "must be a finite number");
    }

    #[test]
    fn strip_radius_is_a_quarter_of_the_width() {
        assert_eq!(strip_equivalent_radius(0.001), 0.00025);
    }
}
