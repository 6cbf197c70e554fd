//! The fast path: RO_ACCESS_REPORT bytes straight to [`TagRead`] values, with the same bounds
//! checks and errors as the full decoder ([`crate::message::Message::decode`]) but no
//! intermediate tree and no heap allocation beyond the caller's output buffer.
//!
//! A property test checks that this path and the full decoder agree on every message.

use crate::error::{DecodeError, DecodeErrorKind, DecodeResult};
use crate::message::{msg_type, HEADER_LEN};
use crate::params::custom::{impinj_subtype, CUSTOM_TYPE, IMPINJ_VENDOR_ID};
use crate::params::report::{tv, EPC_DATA_TYPE};
use crate::tagread::{channel_frequency_hz, Epc, TagRead, MAX_EPC_BYTES, PHASE_RAD_PER_STEP};
use crate::wire::{tv_len, Reader};

const TAG_REPORT_DATA: u16 = 240;

#[inline]
fn err(kind: DecodeErrorKind, at: usize) -> DecodeError {
    DecodeError::new(kind, at)
}

#[inline]
fn be16(b: &[u8], at: usize) -> Option<u16> {
    let s: [u8; 2] = b.get(at..at + 2)?.try_into().ok()?;
    Some(u16::from_be_bytes(s))
}

#[inline]
fn be32(b: &[u8], at: usize) -> Option<u32> {
    let s: [u8; 4] = b.get(at..at + 4)?.try_into().ok()?;
    Some(u32::from_be_bytes(s))
}

#[inline]
fn be64(b: &[u8], at: usize) -> Option<u64> {
    let s: [u8; 8] = b.get(at..at + 8)?.try_into().ok()?;
    Some(u64::from_be_bytes(s))
}

/// Reads the header of the parameter at `at` inside `msg[..end]` (`at < end <= msg.len()`):
/// (type, total length, header length, is TV). Fails exactly as
/// [`Reader::peek_param`](crate::wire::Reader::peek_param) does on the same bytes: same kind,
/// same offset.
#[inline(always)]
fn param_header(msg: &[u8], at: usize, end: usize) -> DecodeResult<(u16, usize, usize, bool)> {
    let available = end - at;
    let first = *msg.get(at).ok_or_else(|| truncated(1, 0, at))?;
    let (ty, len, hlen, is_tv) = if first & 0x80 != 0 {
        let ty = first & 0x7f;
        let len = tv_len(ty).ok_or_else(|| err(DecodeErrorKind::UnknownTvType(ty), at))?;
        (u16::from(ty), len, 1, true)
    } else {
        // The full decoder reads the second type byte, then the u16 length: a short header
        // fails at the field that does not fit.
        if available < 4 {
            return Err(if available < 2 {
                truncated(1, 0, at + 1)
            } else {
                truncated(2, available - 2, at + 2)
            });
        }
        let (Some(t), Some(l)) = (be16(msg, at), be16(msg, at + 2)) else {
            return Err(truncated(4, msg.len().saturating_sub(at), at));
        };
        if l < 4 {
            return Err(err(DecodeErrorKind::ParamTooShort(l), at));
        }
        (t & 0x03ff, usize::from(l), 4, false)
    };
    if len > available {
        return Err(err(
            DecodeErrorKind::ParamOverrunsParent {
                claimed: len,
                available,
            },
            at,
        ));
    }
    Ok((ty, len, hlen, is_tv))
}

#[cold]
fn truncated(needed: usize, available: usize, at: usize) -> DecodeError {
    err(DecodeErrorKind::Truncated { needed, available }, at)
}

/// Decodes one complete RO_ACCESS_REPORT message (header included) and appends one
/// [`TagRead`] per TagReportData to `out`. `hop_table_khz` maps ChannelIndex to frequency
/// (empty: frequencies stay `None`). Returns the number of reads appended; on error nothing
/// is appended.
///
/// Agrees with [`Message::decode`](crate::message::Message::decode) followed by
/// [`TagRead::from_report`] on every input: the same reads when both succeed, the same error
/// when the full decoder fails, and [`DecodeErrorKind::EpcTooLong`] exactly when the full
/// decoder succeeds but an EPC is longer than 496 bits (which `from_report` refuses).
///
/// # Errors
/// A wrong message type, and every error the full decoder would report for these bytes.
pub fn decode_ro_access_report(
    msg: &[u8],
    hop_table_khz: &[u32],
    out: &mut Vec<TagRead>,
) -> DecodeResult<usize> {
    let start_len = out.len();
    let r = decode_inner(msg, hop_table_khz, out);
    if r.is_err() {
        out.truncate(start_len);
    }
    r.map(|()| out.len() - start_len)
}

fn decode_inner(msg: &[u8], hop_table_khz: &[u32], out: &mut Vec<TagRead>) -> DecodeResult<()> {
    let ty = crate::message::check_header(msg, msg.len())?.ty;
    if ty != msg_type::RO_ACCESS_REPORT {
        return Err(err(
            DecodeErrorKind::WrongMessageType {
                expected: msg_type::RO_ACCESS_REPORT,
                got: ty,
            },
            0,
        ));
    }
    let end = msg.len();
    let mut at = HEADER_LEN;
    // Like the full decoder, liberal in order: every TagReportData is a read and every Custom
    // is validated wherever they stand; RFSurveyReportData and unknown parameters are kept raw
    // there (headers checked, contents not decoded), so here they are skipped.
    // An EPC too long for `TagRead` is reported only once the full decoder would have accepted
    // the whole message: its own errors come first.
    let mut too_long: Option<DecodeError> = None;
    while at < end {
        let (ty, len, hlen, is_tv) =
            param_header(msg, at, end).map_err(|e| e.within("RO_ACCESS_REPORT"))?;
        match (is_tv, ty) {
            (false, TAG_REPORT_DATA) => {
                decode_tag_report_data(msg, at + hlen, at + len, hop_table_khz, out, &mut too_long)
                    .map_err(|e| e.within("TagReportData").within("RO_ACCESS_REPORT"))?;
            }
            (false, CUSTOM_TYPE) => {
                validate_custom(msg, at, len).map_err(|e| e.within("RO_ACCESS_REPORT"))?;
            }
            _ => {}
        }
        at += len;
    }
    match too_long {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

// Bits of `seen`, one per 0..1 field, to reject duplicates as the full decoder does.
const SEEN_EPC: u32 = 1 << 31;

#[inline(always)]
fn once(seen: &mut u32, bit: u32, name: &'static str, at: usize) -> DecodeResult<()> {
    if *seen & bit != 0 {
        return Err(duplicate(name, at));
    }
    *seen |= bit;
    Ok(())
}

#[cold]
fn duplicate(name: &'static str, at: usize) -> DecodeError {
    err(DecodeErrorKind::DuplicateParameter(name), at)
}

/// Decodes the TagReportData whose body is `msg[body..end]` and pushes its [`TagRead`] onto
/// `out`, or, if its EPC is too long for one, records that in `too_long` (first one only).
/// Fields are gathered in locals and the read is built once, at the end: no copy of the
/// (63-byte) EPC per parameter.
#[inline(always)]
fn decode_tag_report_data(
    msg: &[u8],
    body: usize,
    end: usize,
    hop_table_khz: &[u32],
    out: &mut Vec<TagRead>,
    too_long: &mut Option<DecodeError>,
) -> DecodeResult<()> {
    let mut antenna = None;
    let mut channel_index = None;
    let mut first_seen_utc_us = None;
    let mut rospec_id = None;
    let mut tag_seen_count = None;
    let mut std_rssi: Option<i8> = None;
    let mut impinj = Impinj::default();
    // The EPC: where its bytes start in `msg` and how many there are (valid once SEEN_EPC).
    let mut epc_at = 0usize;
    let mut epc_len = 0usize;
    let mut seen = 0u32;
    let mut at = body;
    while at < end {
        let (ty, len, _hlen, is_tv) = param_header(msg, at, end)?;
        let v = at + 1; // first value byte of a TV parameter
        if is_tv {
            let bit = 1u32 << (ty & 31); // TV types are 1..=20 here
            match ty as u8 {
                tv::EPC_96 => {
                    once(&mut seen, SEEN_EPC, "EPC-96", at)?;
                    epc_at = v;
                    epc_len = 12;
                }
                tv::ANTENNA_ID => {
                    once(&mut seen, bit, "AntennaID", at)?;
                    antenna = be16(msg, v);
                }
                tv::PEAK_RSSI => {
                    once(&mut seen, bit, "PeakRSSI", at)?;
                    std_rssi = msg.get(v).map(|b| *b as i8);
                }
                tv::CHANNEL_INDEX => {
                    once(&mut seen, bit, "ChannelIndex", at)?;
                    channel_index = be16(msg, v);
                }
                tv::FIRST_SEEN_UTC => {
                    once(&mut seen, bit, "FirstSeenTimestampUTC", at)?;
                    first_seen_utc_us = be64(msg, v);
                }
                tv::ROSPEC_ID => {
                    once(&mut seen, bit, "ROSpecID", at)?;
                    rospec_id = be32(msg, v);
                }
                tv::TAG_SEEN_COUNT => {
                    once(&mut seen, bit, "TagSeenCount", at)?;
                    tag_seen_count = be16(msg, v);
                }
                tv::FIRST_SEEN_UPTIME
                | tv::LAST_SEEN_UTC
                | tv::LAST_SEEN_UPTIME
                | tv::SPEC_INDEX
                | tv::INVENTORY_PARAMETER_SPEC_ID
                | tv::C1G2_PC
                | tv::C1G2_XPCW1
                | tv::C1G2_XPCW2
                | tv::C1G2_CRC
                | tv::ACCESS_SPEC_ID => once(&mut seen, bit, tv_name(ty as u8), at)?,
                _ => {} // kept raw by the full decoder; nothing to extract
            }
        } else if ty == CUSTOM_TYPE {
            decode_custom(msg, at, len, &mut impinj)?;
        } else if ty == EPC_DATA_TYPE {
            // The full decoder decodes EPCData first and checks for a duplicate after.
            let (bits, n) = epc_data_len(msg, at, len).map_err(|e| e.within("EPCData"))?;
            once(&mut seen, SEEN_EPC, "EPCData", at)?;
            epc_at = at + 6;
            epc_len = n;
            if n > MAX_EPC_BYTES && too_long.is_none() {
                *too_long = Some(epc_too_long(bits, at));
            }
        }
        at += len;
    }
    if seen & SEEN_EPC == 0 {
        return Err(err(
            DecodeErrorKind::MissingParameter("EPCData or EPC-96"),
            body,
        ));
    }
    let Some(epc_bytes) = msg.get(epc_at..epc_at + epc_len) else {
        // Unreachable: both EPC parameters were checked to lie inside the TagReportData.
        return Err(truncated(epc_len, msg.len().saturating_sub(epc_at), epc_at));
    };
    let epc = match <[u8; 12]>::try_from(epc_bytes) {
        Ok(b) => Epc::from_epc96(b), // fixed-size copy: no memcpy call
        Err(_) => match Epc::from_slice(epc_bytes) {
            Some(e) => e,
            // Too long: recorded in `too_long`; the message fails once fully checked.
            None => return Ok(()),
        },
    };
    out.push(TagRead {
        epc,
        antenna,
        channel_index,
        frequency_hz: channel_index.and_then(|c| channel_frequency_hz(hop_table_khz, c)),
        phase_rad: impinj.phase.map(|v| f64::from(v) * PHASE_RAD_PER_STEP),
        rssi_dbm: impinj
            .rssi
            .map(|v| f64::from(v) / 100.0)
            .or(std_rssi.map(f64::from)),
        doppler_hz: impinj.doppler.map(|v| f64::from(v) / 16.0),
        first_seen_utc_us,
        rospec_id,
        tag_seen_count,
    });
    Ok(())
}

/// The fast path's own error: an EPCData longer than a [`TagRead`] holds, with the path the
/// full decoder would give an error inside that EPCData.
#[cold]
fn epc_too_long(bits: u16, at: usize) -> DecodeError {
    err(DecodeErrorKind::EpcTooLong(bits), at)
        .within("EPCData")
        .within("TagReportData")
        .within("RO_ACCESS_REPORT")
}

fn tv_name(ty: u8) -> &'static str {
    match ty {
        tv::FIRST_SEEN_UPTIME => "FirstSeenTimestampUptime",
        tv::LAST_SEEN_UTC => "LastSeenTimestampUTC",
        tv::LAST_SEEN_UPTIME => "LastSeenTimestampUptime",
        tv::SPEC_INDEX => "SpecIndex",
        tv::INVENTORY_PARAMETER_SPEC_ID => "InventoryParameterSpecID",
        tv::C1G2_PC => "C1G2-PC",
        tv::C1G2_XPCW1 => "C1G2-XPC-W1",
        tv::C1G2_XPCW2 => "C1G2-XPC-W2",
        tv::C1G2_CRC => "C1G2-CRC",
        tv::ACCESS_SPEC_ID => "AccessSpecID",
        _ => "TV parameter",
    }
}

/// Checks the EPCData parameter at `msg[at..at + len]` as the full decoder does (bit count,
/// then exactly that many bits padded to whole bytes): returns (bits, byte count); the bytes
/// start at `at + 6`.
fn epc_data_len(msg: &[u8], at: usize, len: usize) -> DecodeResult<(u16, usize)> {
    let available = len - 4;
    let bits = be16(msg, at + 4)
        .filter(|_| available >= 2)
        .ok_or_else(|| truncated(2, available, at + 4))?;
    let n = usize::from(bits).div_ceil(8);
    if n + 2 > available {
        return Err(truncated(n, available - 2, at + 6));
    }
    if n + 2 < available {
        return Err(err(
            DecodeErrorKind::TrailingBytes(available - 2 - n),
            at + 6 + n,
        ));
    }
    Ok((bits, n))
}

/// The first ImpinjRFPhaseAngle, ImpinjPeakRSSI and ImpinjRFDopplerFrequency of a
/// TagReportData (the full decoder's accessors take the first too), raw.
#[derive(Default)]
struct Impinj {
    phase: Option<u16>,
    rssi: Option<i16>,
    doppler: Option<i16>,
}

#[inline(always)]
fn decode_custom(msg: &[u8], at: usize, len: usize, impinj: &mut Impinj) -> DecodeResult<()> {
    // The three per-read Impinj parameters are exactly 14 bytes: header, vendor, subtype, u16.
    // Those bytes are what the full decoder accepts for them; anything else goes through it.
    if len == 14 {
        if let Some(p) = msg.get(at..at + 14) {
            let vendor = u32::from_be_bytes([p[4], p[5], p[6], p[7]]);
            let subtype = u32::from_be_bytes([p[8], p[9], p[10], p[11]]);
            let raw = u16::from_be_bytes([p[12], p[13]]);
            if vendor == IMPINJ_VENDOR_ID {
                match subtype {
                    impinj_subtype::RF_PHASE_ANGLE => {
                        impinj.phase.get_or_insert(raw);
                        return Ok(());
                    }
                    impinj_subtype::PEAK_RSSI => {
                        impinj.rssi.get_or_insert(raw as i16);
                        return Ok(());
                    }
                    impinj_subtype::RF_DOPPLER_FREQUENCY => {
                        impinj.doppler.get_or_insert(raw as i16);
                        return Ok(());
                    }
                    _ => {}
                }
            }
        }
    }
    validate_custom(msg, at, len)
}

/// Anything else: validate exactly as the full decoder does (rare in reports).
#[cold]
#[inline(never)]
fn validate_custom(msg: &[u8], at: usize, len: usize) -> DecodeResult<()> {
    let mut r = Reader::new(msg.get(..at + len).unwrap_or(msg), at);
    r.custom().map(|_| ())
}

#[cfg(test)]
mod tests {
    //! The fast path against the full decoder: [`reference`] is what it must return.
    use super::*;
    use crate::message::{with_header, Message, MessageBody};
    use proptest::prelude::*;

    const HOP: [u32; 4] = [902_750, 903_250, 903_750, 904_250];

    /// What the fast path must return for `msg`: the full decoder's error, or the reads
    /// `TagRead::from_report` makes, or `None` when one of them has an EPC too long for it.
    fn reference(msg: &[u8]) -> Result<Option<Vec<TagRead>>, DecodeError> {
        let ty = crate::message::check_header(msg, msg.len())?.ty;
        if ty != msg_type::RO_ACCESS_REPORT {
            return Err(err(
                DecodeErrorKind::WrongMessageType {
                    expected: msg_type::RO_ACCESS_REPORT,
                    got: ty,
                },
                0,
            ));
        }
        let MessageBody::RoAccessReport { tag_reports, .. } = Message::decode(msg)?.body else {
            unreachable!("type 61 decodes as RO_ACCESS_REPORT");
        };
        Ok(tag_reports
            .iter()
            .map(|t| TagRead::from_report(t, &HOP))
            .collect())
    }

    /// Asserts that the fast path agrees with [`reference`]; returns the fast path's result.
    fn check(msg: &[u8]) -> DecodeResult<usize> {
        let mut out = vec![TagRead::from_report(
            &crate::params::report::TagReportData::new(crate::params::report::EpcParam::Epc96(
                [7; 12],
            )),
            &[],
        )
        .unwrap()];
        let before = out.clone();
        let got = decode_ro_access_report(msg, &HOP, &mut out);
        match reference(msg) {
            Ok(Some(reads)) => {
                assert_eq!(got, Ok(reads.len()), "bytes {msg:02x?}");
                assert_eq!(out[1..], reads[..], "bytes {msg:02x?}");
            }
            Ok(None) => {
                let e = got.clone().unwrap_err();
                assert!(
                    matches!(e.kind, DecodeErrorKind::EpcTooLong(_)),
                    "{e:?}, bytes {msg:02x?}"
                );
                assert_eq!(out, before);
            }
            Err(want) => {
                assert_eq!(got, Err(want), "bytes {msg:02x?}");
                assert_eq!(out, before);
            }
        }
        got
    }

    fn tlv(ty: u16, body: &[u8]) -> Vec<u8> {
        let mut v = ty.to_be_bytes().to_vec();
        v.extend_from_slice(&((4 + body.len()) as u16).to_be_bytes());
        v.extend_from_slice(body);
        v
    }

    fn custom(vendor: u32, subtype: u32, data: &[u8]) -> Vec<u8> {
        let mut b = vendor.to_be_bytes().to_vec();
        b.extend_from_slice(&subtype.to_be_bytes());
        b.extend_from_slice(data);
        tlv(CUSTOM_TYPE, &b)
    }

    fn epc96(last: u8) -> Vec<u8> {
        let mut v = vec![
            0x8d, 0x30, 0x08, 0x33, 0xb2, 0xdd, 0xd9, 0x01, 0x40, 0, 0, 0,
        ];
        v.push(last);
        v
    }

    fn epc_data(bits: u16, bytes: &[u8]) -> Vec<u8> {
        let mut b = bits.to_be_bytes().to_vec();
        b.extend_from_slice(bytes);
        tlv(EPC_DATA_TYPE, &b)
    }

    fn report(params: &[Vec<u8>]) -> Vec<u8> {
        with_header(msg_type::RO_ACCESS_REPORT, 1, &params.concat())
    }

    /// The benchmark's message (see `llrp/benches/decode.rs`).
    fn bench_trd() -> Vec<u8> {
        let mut c = epc96(1);
        c.extend_from_slice(&[0x81, 0, 1, 0x86, 0xce, 0x87, 0, 5, 0x82]);
        c.extend_from_slice(&1_765_000_000_000_000u64.to_be_bytes());
        c.extend(custom(IMPINJ_VENDOR_ID, 56, &1234u16.to_be_bytes()));
        c.extend(custom(IMPINJ_VENDOR_ID, 57, &(-5012i16).to_be_bytes()));
        c.extend(custom(IMPINJ_VENDOR_ID, 68, &160i16.to_be_bytes()));
        tlv(TAG_REPORT_DATA, &c)
    }

    #[test]
    fn benchmark_message_agrees() {
        let m = report(&[bench_trd()]);
        assert_eq!(m.len(), 86);
        assert_eq!(check(&m), Ok(1));
        assert_eq!(check(&report(&[bench_trd(), bench_trd()])), Ok(2));
        assert_eq!(check(&report(&[])), Ok(0));
    }

    #[test]
    fn short_tlv_headers_fail_where_the_full_decoder_does() {
        for n in 1..4 {
            let junk = vec![0u8; n];
            // Inside a TagReportData, after its EPC.
            let mut body = epc96(1);
            body.extend_from_slice(&junk);
            assert!(check(&report(&[tlv(TAG_REPORT_DATA, &body)])).is_err());
            // At message level: the path names the message.
            let e = check(&report(&[bench_trd(), junk])).unwrap_err();
            assert_eq!(e.path, ["RO_ACCESS_REPORT"]);
        }
    }

    #[test]
    fn malformed_epc_data_after_epc96_is_a_epc_data_error_not_a_duplicate() {
        let mut body = epc96(1);
        body.extend(epc_data(96, &[0; 10]));
        let e = check(&report(&[tlv(TAG_REPORT_DATA, &body)])).unwrap_err();
        assert!(matches!(e.kind, DecodeErrorKind::Truncated { .. }));
        assert_eq!(e.path, ["RO_ACCESS_REPORT", "TagReportData", "EPCData"]);
        // Well-formed but too long, and a duplicate: the duplicate is reported.
        let mut body = epc96(1);
        body.extend(epc_data(600, &[0; 75]));
        let e = check(&report(&[tlv(TAG_REPORT_DATA, &body)])).unwrap_err();
        assert_eq!(e.kind, DecodeErrorKind::DuplicateParameter("EPCData"));
    }

    #[test]
    fn too_long_epc_is_reported_after_the_full_decoders_errors() {
        let long = tlv(TAG_REPORT_DATA, &epc_data(600, &[0; 75]));
        let e = check(&report(std::slice::from_ref(&long))).unwrap_err();
        assert_eq!(e.kind, DecodeErrorKind::EpcTooLong(600));
        assert_eq!(e.path, ["RO_ACCESS_REPORT", "TagReportData", "EPCData"]);
        // A later TagReportData the full decoder rejects: its error wins.
        let mut bad = epc96(1);
        bad.extend_from_slice(&[0x80 | 99]);
        let e = check(&report(&[long, tlv(TAG_REPORT_DATA, &bad)])).unwrap_err();
        assert_eq!(e.kind, DecodeErrorKind::UnknownTvType(99));
    }

    #[test]
    fn report_parameters_are_decoded_in_any_order_as_the_full_decoder_does() {
        let other = custom(7, 1, &[]);
        let no_epc = tlv(TAG_REPORT_DATA, &[0x81, 0, 1]);
        let short_phase = custom(IMPINJ_VENDOR_ID, 56, &[1]);
        // A TagReportData after a Custom, an RFSurveyReportData or an unknown parameter is
        // still a tag report (the full decoder is liberal in order too).
        assert_eq!(check(&report(&[other.clone(), bench_trd()])), Ok(1));
        assert_eq!(check(&report(&[tlv(242, &[1, 2]), bench_trd()])), Ok(1));
        let unknown = tlv(300, &[]);
        assert_eq!(check(&report(&[unknown.clone(), bench_trd()])), Ok(1));
        // ... and a bad one is an error wherever it is.
        assert!(check(&report(&[other, no_epc.clone()])).is_err());
        assert!(check(&report(&[unknown.clone(), no_epc])).is_err());
        // A bad Custom is an error wherever it is.
        assert!(check(&report(&[bench_trd(), unknown, short_phase.clone()])).is_err());
        assert!(check(&report(&[bench_trd(), short_phase])).is_err());
    }

    #[test]
    fn sllurp_stream_messages_decode_on_the_fast_path() {
        let data = include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/sllurp-ro-access-report-stream.bin"
        ));
        let (frames, err) = crate::framer::split_stream(data, 1 << 16);
        assert!(err.is_none());
        let mut out = Vec::new();
        for f in &frames {
            decode_ro_access_report(&f.bytes, &[], &mut out).unwrap();
        }
        assert_eq!(out.len(), 45);
        assert!(out
            .iter()
            .all(|r| r.antenna.is_some() && r.rssi_dbm.is_some()));
    }

    #[test]
    fn wrong_message_type_is_refused() {
        let bytes = with_header(crate::message::msg_type::KEEPALIVE, 1, &[]);
        let e = decode_ro_access_report(&bytes, &[], &mut Vec::new()).unwrap_err();
        assert!(matches!(
            e.kind,
            DecodeErrorKind::WrongMessageType {
                expected: 61,
                got: 62
            }
        ));
    }

    /// One child of a TagReportData, well-formed or not.
    fn trd_child() -> impl Strategy<Value = Vec<u8>> {
        prop_oneof![
            any::<u8>().prop_map(epc96),
            (0u16..600, proptest::collection::vec(any::<u8>(), 0..80))
                .prop_map(|(bits, b)| epc_data(bits, &b)),
            proptest::collection::vec(any::<u8>(), 0..80)
                .prop_map(|b| epc_data((b.len() * 8) as u16, &b)),
            (1u8..=21, any::<[u8; 12]>()).prop_map(|(ty, v)| {
                let mut p = vec![0x80 | ty];
                p.extend_from_slice(&v[..tv_len(ty).map_or(2, |l| l - 1)]);
                p
            }),
            (
                prop_oneof![Just(IMPINJ_VENDOR_ID), Just(7u32)],
                prop_oneof![
                    Just(56u32),
                    Just(57),
                    Just(68),
                    Just(22),
                    Just(50),
                    Just(99)
                ],
                proptest::collection::vec(any::<u8>(), 0..4),
            )
                .prop_map(|(v, s, d)| custom(v, s, &d)),
            (128u16..1024, proptest::collection::vec(any::<u8>(), 0..4))
                .prop_map(|(ty, b)| tlv(ty, &b)),
        ]
    }

    /// One parameter of the report body, well-formed or not.
    fn report_param() -> impl Strategy<Value = Vec<u8>> {
        prop_oneof![
            4 => proptest::collection::vec(trd_child(), 0..6)
                .prop_map(|c| tlv(TAG_REPORT_DATA, &c.concat())),
            1 => Just(bench_trd()),
            1 => (
                prop_oneof![Just(IMPINJ_VENDOR_ID), Just(7u32)],
                prop_oneof![Just(56u32), Just(23), Just(99)],
                proptest::collection::vec(any::<u8>(), 0..4),
            )
                .prop_map(|(v, s, d)| custom(v, s, &d)),
            1 => proptest::collection::vec(any::<u8>(), 0..6).prop_map(|b| tlv(242, &b)),
            1 => (128u16..1024, proptest::collection::vec(any::<u8>(), 0..4))
                .prop_map(|(ty, b)| tlv(ty, &b)),
            1 => proptest::collection::vec(any::<u8>(), 0..4),
        ]
    }

    proptest! {
        /// Well-formed reports with every TV field and Impinj parameter: the same reads.
        #[test]
        fn well_formed_reports_give_the_full_decoders_reads(
            tags in proptest::collection::vec(crate::params::report::strategies::tag_report_data(), 0..5)
        ) {
            let m = Message::new(9, MessageBody::RoAccessReport {
                tag_reports: tags.clone(),
                rf_survey_reports: Vec::new(),
                custom: Vec::new(),
            });
            let bytes = m.encode();
            prop_assert_eq!(check(&bytes), Ok(tags.len()));
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3000))]
        #[test]
        fn agrees_with_the_full_decoder(
            params in proptest::collection::vec(report_param(), 0..4),
            flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..3),
        ) {
            let mut m = report(&params);
            for (i, b) in flips {
                let i = i.index(m.len());
                m[i] = b;
            }
            let _ = check(&m);
        }
    }
}
