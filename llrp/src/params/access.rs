//! The AccessSpec (LLRP 1.0.1 sections 11.2.1 and 16.2.5.1): its fixed fields typed, its
//! sub-parameters (AccessSpecStopTrigger, AccessCommand with its TagSpec and OpSpecs,
//! AccessReportSpec, Custom) kept verbatim. This project runs no access operations; it needs
//! to accept, hold and report AccessSpecs as a reader does (ADD_ACCESSSPEC, GET_ACCESSSPECS),
//! not to execute them.

use crate::error::DecodeResult;
use crate::wire::{put_raw, RawParam, Reader, TlvParam, WriteExt};

/// Type number of AccessSpecStopTrigger (LLRP 1.0.1 section 16.2.5.1.1).
pub const ACCESS_SPEC_STOP_TRIGGER_TYPE: u16 = 208;
/// Type number of AccessCommand (LLRP 1.0.1 section 16.2.5.1.2).
pub const ACCESS_COMMAND_TYPE: u16 = 209;

/// AccessSpec (type 207).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct AccessSpec {
    /// AccessSpecID; 0 is illegal.
    pub access_spec_id: u32,
    /// Antenna the spec applies to; 0: all.
    pub antenna_id: u16,
    /// Air protocol (1: EPCGlobal Class 1 Gen 2).
    pub protocol_id: u8,
    /// CurrentState: false disabled, true active. ADD_ACCESSSPEC must carry false.
    pub current_state: bool,
    /// ROSpec the spec applies to; 0: all.
    pub rospec_id: u32,
    /// The sub-parameters in order, verbatim (AccessSpecStopTrigger, AccessCommand,
    /// AccessReportSpec, Custom).
    pub params: Vec<RawParam>,
}

impl AccessSpec {
    /// Whether a sub-parameter of type `ty` is present.
    pub fn has_param(&self, ty: u16) -> bool {
        self.params.iter().any(|p| p.ty == ty)
    }
}

impl TlvParam for AccessSpec {
    const TYPE: u16 = 207;
    const NAME: &'static str = "AccessSpec";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let access_spec_id = r.u32()?;
        let antenna_id = r.u16()?;
        let protocol_id = r.u8()?;
        let current_state = r.u8()? & 0x80 != 0;
        let rospec_id = r.u32()?;
        let mut params = Vec::new();
        while r.peek_param()?.is_some() {
            params.push(r.raw_param()?);
        }
        Ok(Self {
            access_spec_id,
            antenna_id,
            protocol_id,
            current_state,
            rospec_id,
            params,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u32(self.access_spec_id);
        w.put_u16(self.antenna_id);
        w.put_u8(self.protocol_id);
        w.put_u8(if self.current_state { 0x80 } else { 0 });
        w.put_u32(self.rospec_id);
        put_raw(w, &self.params);
    }
}

/// proptest strategies for the AccessSpec, for reuse by other modules' tests.
#[cfg(test)]
pub(crate) mod strategies {
    use super::*;
    use proptest::collection::vec;
    use proptest::prelude::*;

    /// A TLV sub-parameter of type `ty` with a random body.
    fn sub_param(ty: u16) -> impl Strategy<Value = RawParam> {
        vec(any::<u8>(), 0..8).prop_map(move |body| {
            let mut bytes = Vec::new();
            crate::wire::put_tlv(&mut bytes, ty, |w| w.extend_from_slice(&body));
            RawParam { ty, bytes }
        })
    }

    /// An AccessSpec with a stop trigger, an access command and maybe a report spec.
    pub(crate) fn access_spec() -> impl Strategy<Value = AccessSpec> {
        (
            any::<u32>(),
            any::<u16>(),
            any::<u8>(),
            any::<bool>(),
            any::<u32>(),
            sub_param(ACCESS_SPEC_STOP_TRIGGER_TYPE),
            sub_param(ACCESS_COMMAND_TYPE),
            proptest::option::of(sub_param(crate::params::config::AccessReportSpec::TYPE)),
        )
            .prop_map(
                |(access_spec_id, antenna_id, protocol_id, current_state, rospec_id, s, c, rep)| {
                    AccessSpec {
                        access_spec_id,
                        antenna_id,
                        protocol_id,
                        current_state,
                        rospec_id,
                        params: [Some(s), Some(c), rep].into_iter().flatten().collect(),
                    }
                },
            )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{decode_param, encode_param};
    use proptest::prelude::*;

    /// The AccessSpec of the ADD_ACCESSSPEC sllurp 3.0.5 sends for a C1G2Read of two TID words
    /// (what its `LLRPReaderState.startAccess` builds: ID 1, all antennas, Gen2, disabled, all
    /// ROSpecs, stop after 1 operation, one default C1G2TargetTag, AccessReportSpec "end of
    /// access"), serialized by sllurp itself (`LLRPMessage(msgdict=...).msgbytes`, the header
    /// cut off).
    const SLLURP_READ_ACCESS_SPEC: &str =
        "00cf003e00000001000001000000000000d0000701000100d1002201\
        52000f0153000b200000000000000155000f000100000000800000000200ef000501";

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.split_whitespace().collect();
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    #[test]
    fn sllurps_access_spec_decodes_and_re_encodes_to_the_same_bytes() {
        let bytes = hex(SLLURP_READ_ACCESS_SPEC);
        let s: AccessSpec = decode_param(&bytes).unwrap();
        assert_eq!(s.access_spec_id, 1);
        assert_eq!(
            (s.antenna_id, s.protocol_id, s.current_state),
            (0, 1, false)
        );
        assert_eq!(s.rospec_id, 0);
        let types: Vec<u16> = s.params.iter().map(|p| p.ty).collect();
        assert_eq!(
            types,
            [
                ACCESS_SPEC_STOP_TRIGGER_TYPE,
                ACCESS_COMMAND_TYPE,
                crate::params::config::AccessReportSpec::TYPE
            ]
        );
        assert_eq!(encode_param(&s), bytes);
    }

    proptest! {
        #[test]
        fn access_spec_round_trips(s in strategies::access_spec()) {
            let bytes = encode_param(&s);
            let back: AccessSpec = decode_param(&bytes).unwrap();
            prop_assert_eq!(&back, &s);
            prop_assert_eq!(encode_param(&back), bytes);
        }
    }
}
