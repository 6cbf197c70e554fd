//! Which EPCs a subscription wants: a list of hex prefixes, matched nibble by nibble against
//! the EPC's hex form (case-insensitive); an empty list matches every EPC. No thesis equation:
//! this is how a task names the tags it fuses (thesis Sec. 3.4.4 synchronises "an RFID tag"
//! at a time, Eq. 3.37's EPC(A_1) = EPC(A_2)).

use llrp::tagread::MAX_EPC_BYTES;
use serde::Deserialize;

use crate::model::Epc;

/// Longest prefix accepted: every nibble of the longest EPC (496 bits).
pub const MAX_PREFIX_DIGITS: usize = 2 * MAX_EPC_BYTES;

/// A set of EPC hex prefixes; an EPC matches when any prefix is a prefix of its hex form.
///
/// Built from config text with [`EpcFilter::from_hex_prefixes`] (or deserialised from a list of
/// strings); [`EpcFilter::all`] (the default) matches everything.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(try_from = "Vec<String>")]
pub struct EpcFilter {
    prefixes: Vec<Prefix>,
}

/// One prefix: `digits` nibbles, packed two per byte, high nibble first (as an EPC's hex).
#[derive(Debug, Clone, PartialEq, Eq)]
struct Prefix {
    bytes: Vec<u8>,
    digits: usize,
}

/// Why a prefix was refused: which one (0-based in the list), its text, and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("EPC prefix #{index} {text:?}: {problem}")]
pub struct EpcFilterError {
    /// Its place in the list, 0-based.
    pub index: usize,
    /// The prefix as given.
    pub text: String,
    /// What is wrong with it.
    pub problem: EpcPrefixProblem,
}

/// What can be wrong with one prefix.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EpcPrefixProblem {
    /// The empty string (it would match everything: leave the list empty for that).
    #[error("empty (an empty list matches every EPC)")]
    Empty,
    /// A character that is not a hex digit.
    #[error("character {found:?} at position {position} is not a hex digit")]
    NotHex {
        /// 0-based character position.
        position: usize,
        /// The character.
        found: char,
    },
    /// Longer than any EPC.
    #[error("{digits} hex digits, more than the {MAX_PREFIX_DIGITS} of the longest EPC")]
    TooLong {
        /// How many digits it has.
        digits: usize,
    },
}

impl EpcFilter {
    /// The filter that matches every EPC.
    pub fn all() -> Self {
        Self::default()
    }

    /// A filter from hex prefixes (any number of digits, odd counts included, upper or lower
    /// case; no `0x`).
    ///
    /// # Errors
    /// The first prefix that is empty, holds a non-hex character, or is longer than
    /// [`MAX_PREFIX_DIGITS`], with its index and text.
    pub fn from_hex_prefixes<I, S>(prefixes: I) -> Result<Self, EpcFilterError>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<str>,
    {
        let mut out = Vec::new();
        for (index, text) in prefixes.into_iter().enumerate() {
            let text = text.as_ref();
            let fail = |problem| EpcFilterError {
                index,
                text: text.to_owned(),
                problem,
            };
            let digits = text.chars().count();
            if digits == 0 {
                return Err(fail(EpcPrefixProblem::Empty));
            }
            if digits > MAX_PREFIX_DIGITS {
                return Err(fail(EpcPrefixProblem::TooLong { digits }));
            }
            let mut bytes = vec![0u8; digits.div_ceil(2)];
            for (position, c) in text.chars().enumerate() {
                let Some(v) = c.to_digit(16) else {
                    return Err(fail(EpcPrefixProblem::NotHex { position, found: c }));
                };
                // `v < 16` and `position / 2 < bytes.len()` by construction.
                let shift = if position % 2 == 0 { 4 } else { 0 };
                if let Some(b) = bytes.get_mut(position / 2) {
                    *b |= (v as u8) << shift;
                }
            }
            out.push(Prefix { bytes, digits });
        }
        Ok(Self { prefixes: out })
    }

    /// Whether it matches every EPC (no prefixes).
    pub fn is_all(&self) -> bool {
        self.prefixes.is_empty()
    }

    /// Whether `epc` matches.
    pub fn matches(&self, epc: &Epc) -> bool {
        self.is_all() || self.prefixes.iter().any(|p| p.is_prefix_of(epc.as_bytes()))
    }
}

impl Prefix {
    fn is_prefix_of(&self, epc: &[u8]) -> bool {
        if self.digits > 2 * epc.len() {
            return false;
        }
        let whole = self.digits / 2;
        let (Some(head), Some(ours)) = (epc.get(..whole), self.bytes.get(..whole)) else {
            return false;
        };
        if head != ours {
            return false;
        }
        if self.digits % 2 == 1 {
            // The odd last digit is the high nibble of the next byte.
            match (epc.get(whole), self.bytes.get(whole)) {
                (Some(e), Some(p)) => e & 0xf0 == p & 0xf0,
                _ => false,
            }
        } else {
            true
        }
    }
}

impl TryFrom<Vec<String>> for EpcFilter {
    type Error = EpcFilterError;

    fn try_from(v: Vec<String>) -> Result<Self, Self::Error> {
        Self::from_hex_prefixes(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn epc(hex: &str) -> Epc {
        Epc::from_hex(hex).unwrap()
    }

    #[test]
    fn empty_list_matches_everything() {
        let f = EpcFilter::all();
        assert!(f.is_all());
        assert!(f.matches(&epc("300833b2ddd9014000000001")));
        assert!(f.matches(&Epc::EMPTY));
    }

    #[test]
    fn prefixes_match_by_nibble_case_insensitive() {
        let f = EpcFilter::from_hex_prefixes(["3008", "E2801"]).unwrap();
        assert!(f.matches(&epc("300833b2ddd9014000000001")));
        assert!(!f.matches(&epc("300933b2ddd9014000000001")));
        // Odd digit count: the fifth nibble decides.
        assert!(f.matches(&epc("e28011700000020000000001")));
        assert!(!f.matches(&epc("e28021700000020000000001")));
        // A prefix longer than the EPC never matches.
        let long = EpcFilter::from_hex_prefixes(["300833b2ddd90140000000010"]).unwrap();
        assert!(!long.matches(&epc("300833b2ddd9014000000001")));
        let whole = EpcFilter::from_hex_prefixes(["300833b2ddd9014000000001"]).unwrap();
        assert!(whole.matches(&epc("300833b2ddd9014000000001")));
    }

    #[test]
    fn bad_prefixes_name_index_and_position() {
        let e = EpcFilter::from_hex_prefixes(["30", "30g8"]).unwrap_err();
        assert_eq!(e.index, 1);
        assert_eq!(
            e.problem,
            EpcPrefixProblem::NotHex {
                position: 2,
                found: 'g'
            }
        );
        assert!(e.to_string().contains("#1"), "{e}");
        let e = EpcFilter::from_hex_prefixes([""]).unwrap_err();
        assert_eq!(e.problem, EpcPrefixProblem::Empty);
        let e = EpcFilter::from_hex_prefixes(["0".repeat(125)]).unwrap_err();
        assert_eq!(e.problem, EpcPrefixProblem::TooLong { digits: 125 });
        // Multi-byte characters are refused, not sliced.
        let e = EpcFilter::from_hex_prefixes(["3é"]).unwrap_err();
        assert_eq!(
            e.problem,
            EpcPrefixProblem::NotHex {
                position: 1,
                found: 'é'
            }
        );
    }

    #[test]
    fn deserialises_from_a_list_of_strings() {
        let f: EpcFilter = serde_json::from_str(r#"["30"]"#).unwrap();
        assert!(f.matches(&epc("3008")));
        assert!(serde_json::from_str::<EpcFilter>(r#"["x"]"#).is_err());
    }
}
