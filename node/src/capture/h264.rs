//! What replay reads of an H.264 Annex-B stream besides its pictures: which
//! NAL units make up one access unit (one frame), whether a frame is an
//! IDR or all-intra picture (a point where decoding can start again after
//! damage), and its slices' `frame_num`, read from the headers without
//! decoding. A frame that the decoder rejects is so still counted, and the
//! frames after it keep their numbers.
//!
//! Access units are delimited as ITU-T H.264 §7.4.1.2.3 says, simplified
//! to what encoders without arbitrary slice order write: once the current
//! unit holds a slice, a new one begins with an access unit delimiter,
//! SEI, sequence or picture parameter set (NAL types 6–9, 14–18) or with a
//! slice whose `first_mb_in_slice` is 0. Parameter sets are read only as
//! far as `frame_num` needs them: its width (`log2_max_frame_num`), and
//! whether gaps in it are allowed.

use std::collections::HashMap;

const NAL_SLICE: u8 = 1;
const NAL_IDR: u8 = 5;
const NAL_SPS: u8 = 7;
const NAL_PPS: u8 = 8;

/// The kind of picture an access unit holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Picture {
    /// An IDR picture: decoding starts afresh here.
    Idr,
    /// Every slice intra-coded (I or SI), not IDR.
    Intra,
    /// At least one predicted slice, or a slice whose type could not be read.
    Predicted,
}

impl Picture {
    /// Whether the picture is decoded without reference to earlier ones.
    pub fn intra(self) -> bool {
        matches!(self, Self::Idr | Self::Intra)
    }
}

/// One access unit: a frame's NAL units (or, at the end of a stream, NAL
/// units without a slice).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AccessUnit {
    /// Its NAL units, each with its start code, as they were in the stream.
    pub data: Vec<u8>,
    /// `None` when it holds no slice.
    pub picture: Option<Picture>,
    /// The first slice's `frame_num` and the `MaxFrameNum` of its sequence
    /// parameter set, when both could be read and that set does not allow
    /// gaps in `frame_num`.
    pub frame_num: Option<(u32, u32)>,
    /// Whether the first slice's `nal_ref_idc` is not 0.
    pub reference: bool,
}

/// The NAL header byte of `unit` (which begins with its start code) and
/// the bytes after it; `None` when `unit` does not begin with a start code
/// followed by a header.
fn nal(unit: &[u8]) -> Option<(u8, &[u8])> {
    let one = unit.iter().position(|&b| b != 0)?;
    if one < 2 || unit[one] != 1 {
        return None;
    }
    let header = *unit.get(one + 1)?;
    Some((header, &unit[one + 2..]))
}

/// At most `max` bytes of the RBSP of a NAL payload: emulation prevention
/// bytes (a 3 after two zeros) removed.
fn rbsp(payload: &[u8], max: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len().min(max));
    let mut zeros = 0;
    for &b in payload {
        if out.len() >= max {
            break;
        }
        if zeros >= 2 && b == 3 {
            zeros = 0;
            continue;
        }
        zeros = if b == 0 { zeros + 1 } else { 0 };
        out.push(b);
    }
    out
}

/// Reads bits, most significant first; `None` past the end.
struct Bits<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> Bits<'a> {
    fn new(data: &'a [u8]) -> Self {
        Self { data, at: 0 }
    }

    fn bit(&mut self) -> Option<u32> {
        let byte = *self.data.get(self.at / 8)?;
        let b = (byte >> (7 - self.at % 8)) & 1;
        self.at += 1;
        Some(u32::from(b))
    }

    /// `u(n)`, `n` ≤ 32.
    fn bits(&mut self, n: u32) -> Option<u32> {
        let mut v = 0u64;
        for _ in 0..n {
            v = (v << 1) | u64::from(self.bit()?);
        }
        u32::try_from(v).ok()
    }

    /// `ue(v)`.
    fn ue(&mut self) -> Option<u32> {
        let mut zeros = 0;
        while self.bit()? == 0 {
            zeros += 1;
            if zeros > 31 {
                return None;
            }
        }
        let rest = u64::from(self.bits(zeros)?);
        u32::try_from((1u64 << zeros) - 1 + rest).ok()
    }

    /// `se(v)`.
    fn se(&mut self) -> Option<i64> {
        let k = i64::from(self.ue()?);
        Some(if k % 2 == 1 { (k + 1) / 2 } else { -(k / 2) })
    }
}

/// What a sequence parameter set says of `frame_num`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Sps {
    log2_max_frame_num: u32,
    separate_colour_plane: bool,
    gaps_allowed: bool,
}

fn skip_scaling_list(b: &mut Bits<'_>, size: usize) -> Option<()> {
    let (mut last, mut next) = (8i64, 8i64);
    for _ in 0..size {
        if next != 0 {
            next = (last + b.se()? + 256).rem_euclid(256);
        }
        if next != 0 {
            last = next;
        }
    }
    Some(())
}

/// A sequence parameter set's id and what it says of `frame_num`
/// (§7.3.2.1.1).
fn parse_sps(payload: &[u8]) -> Option<(u32, Sps)> {
    let data = rbsp(payload, 1024);
    let mut b = Bits::new(&data);
    let profile = b.bits(8)?;
    b.bits(16)?; // constraint flags, level
    let id = b.ue()?;
    let mut separate_colour_plane = false;
    if matches!(
        profile,
        100 | 110 | 122 | 244 | 44 | 83 | 86 | 118 | 128 | 138 | 139 | 134 | 135
    ) {
        let chroma_format = b.ue()?;
        if chroma_format == 3 {
            separate_colour_plane = b.bit()? == 1;
        }
        b.ue()?; // bit depths
        b.ue()?;
        b.bit()?; // qpprime_y_zero_transform_bypass
        if b.bit()? == 1 {
            let lists = if chroma_format == 3 { 12 } else { 8 };
            for i in 0..lists {
                if b.bit()? == 1 {
                    skip_scaling_list(&mut b, if i < 6 { 16 } else { 64 })?;
                }
            }
        }
    }
    let log2_max_frame_num = b.ue()?.checked_add(4).filter(|&n| n <= 16)?;
    match b.ue()? {
        0 => {
            b.ue()?; // log2_max_pic_order_cnt_lsb_minus4
        }
        1 => {
            b.bit()?;
            b.se()?;
            b.se()?;
            for _ in 0..b.ue()? {
                b.se()?;
            }
        }
        _ => {}
    }
    b.ue()?; // max_num_ref_frames
    let gaps_allowed = b.bit()? == 1;
    Some((
        id,
        Sps {
            log2_max_frame_num,
            separate_colour_plane,
            gaps_allowed,
        },
    ))
}

/// A picture parameter set's id and its sequence parameter set's.
fn parse_pps(payload: &[u8]) -> Option<(u32, u32)> {
    let data = rbsp(payload, 16);
    let mut b = Bits::new(&data);
    Some((b.ue()?, b.ue()?))
}

/// What the start of a slice header says.
#[derive(Debug, Clone, Copy)]
struct Slice {
    first_mb: u32,
    /// `slice_type` modulo 5, when it could be read.
    slice_type: Option<u32>,
    /// `frame_num` and `MaxFrameNum`, when its parameter sets are known
    /// and allow no gaps.
    frame_num: Option<(u32, u32)>,
}

/// Splits a stream's NAL units into access units.
#[derive(Debug, Default)]
pub struct AccessUnits {
    sps: HashMap<u32, Sps>,
    pps: HashMap<u32, u32>,
    current: Option<Building>,
}

#[derive(Debug, Default)]
struct Building {
    data: Vec<u8>,
    first: Option<(bool, Option<Slice>)>,
    idr: bool,
    all_intra: bool,
}

impl Building {
    fn done(self) -> AccessUnit {
        let picture = self.first.map(|_| {
            if self.idr {
                Picture::Idr
            } else if self.all_intra {
                Picture::Intra
            } else {
                Picture::Predicted
            }
        });
        let (reference, slice) = self.first.unwrap_or((false, None));
        AccessUnit {
            data: self.data,
            picture,
            frame_num: slice.and_then(|s| s.frame_num),
            reference,
        }
    }
}

impl AccessUnits {
    fn slice(&self, payload: &[u8]) -> Option<Slice> {
        let data = rbsp(payload, 32);
        let mut b = Bits::new(&data);
        let first_mb = b.ue()?;
        let slice_type = b.ue().map(|t| t % 5);
        let frame_num = (|| {
            let pps = b.ue()?;
            let sps = self.sps.get(self.pps.get(&pps)?)?;
            if sps.gaps_allowed {
                return None;
            }
            if sps.separate_colour_plane {
                b.bits(2)?;
            }
            let f = b.bits(sps.log2_max_frame_num)?;
            Some((f, 1u32 << sps.log2_max_frame_num))
        })();
        Some(Slice {
            first_mb,
            slice_type,
            frame_num,
        })
    }

    /// Adds the next NAL unit (with its start code); returns the access
    /// unit it ends by beginning a new one.
    pub fn push(&mut self, unit: &[u8]) -> Option<AccessUnit> {
        let Some((header, payload)) = nal(unit) else {
            self.current
                .get_or_insert_with(Building::default)
                .data
                .extend_from_slice(unit);
            return None;
        };
        let kind = header & 0x1f;
        match kind {
            NAL_SPS => {
                if let Some((id, sps)) = parse_sps(payload) {
                    self.sps.insert(id, sps);
                }
            }
            NAL_PPS => {
                if let Some((id, sps)) = parse_pps(payload) {
                    self.pps.insert(id, sps);
                }
            }
            _ => {}
        }
        let slice = matches!(kind, NAL_SLICE | NAL_IDR).then(|| self.slice(payload));
        let has_slice = self.current.as_ref().is_some_and(|b| b.first.is_some());
        let begins = has_slice
            && match kind {
                6..=9 | 14..=18 => true,
                NAL_SLICE | NAL_IDR => slice.flatten().is_some_and(|s| s.first_mb == 0),
                _ => false,
            };
        let done = if begins {
            self.current.take().map(Building::done)
        } else {
            None
        };
        let b = self.current.get_or_insert_with(Building::default);
        b.data.extend_from_slice(unit);
        if let Some(s) = slice {
            let intra = s
                .and_then(|s| s.slice_type)
                .is_some_and(|t| t == 2 || t == 4);
            if b.first.is_none() {
                b.first = Some((header & 0x60 != 0, s));
                b.all_intra = intra;
            } else {
                b.all_intra &= intra;
            }
            b.idr |= kind == NAL_IDR;
        }
        done
    }

    /// The last access unit, at the end of the stream.
    pub fn finish(&mut self) -> Option<AccessUnit> {
        self.current.take().map(Building::done)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes bits for the tests' NAL units.
    #[derive(Default)]
    struct Writer {
        bits: Vec<bool>,
    }

    impl Writer {
        fn u(&mut self, n: u32, v: u32) -> &mut Self {
            for i in (0..n).rev() {
                self.bits.push((v >> i) & 1 == 1);
            }
            self
        }
        fn ue(&mut self, v: u32) -> &mut Self {
            let x = v + 1;
            let n = 32 - x.leading_zeros();
            self.u(n - 1, 0).u(n, x)
        }
        fn nal(&self, header: u8) -> Vec<u8> {
            let mut out = vec![0, 0, 0, 1, header];
            for chunk in self.bits.chunks(8) {
                let mut b = 0u8;
                for (i, &bit) in chunk.iter().enumerate() {
                    b |= u8::from(bit) << (7 - i);
                }
                out.push(b);
            }
            out.push(0x80);
            out
        }
    }

    /// Baseline SPS 0 with `log2_max_frame_num` 4 + `extra`.
    fn sps(extra: u32) -> Vec<u8> {
        let mut w = Writer::default();
        w.u(8, 66).u(16, 0).ue(0).ue(extra).ue(2).ue(1).u(1, 0);
        w.nal(0x67)
    }

    fn pps() -> Vec<u8> {
        let mut w = Writer::default();
        w.ue(0).ue(0);
        w.nal(0x68)
    }

    fn slice(header: u8, first_mb: u32, slice_type: u32, frame_num: u32) -> Vec<u8> {
        let mut w = Writer::default();
        w.ue(first_mb).ue(slice_type).ue(0).u(4, frame_num).ue(0);
        w.nal(header)
    }

    #[test]
    fn exp_golomb_and_emulation_prevention() {
        // 1 | 010 | 011 | 00100 → 0, 1, 2, 3; then se: 010 → +1, 011 → -1.
        let data = [0b1010_0110, 0b0100_0100, 0b1100_0000];
        let mut b = Bits::new(&data);
        assert_eq!(
            (b.ue(), b.ue(), b.ue(), b.ue(), b.se(), b.se()),
            (Some(0), Some(1), Some(2), Some(3), Some(1), Some(-1))
        );
        assert_eq!(
            rbsp(&[0, 0, 3, 1, 0, 0, 3, 0, 3], 99),
            vec![0, 0, 1, 0, 0, 0, 3]
        );
    }

    #[test]
    fn frames_split_at_parameter_sets_and_first_slices() {
        let mut units = AccessUnits::default();
        let stream = [
            sps(0),
            pps(),
            slice(0x65, 0, 7, 0), // IDR, two slices
            slice(0x65, 40, 7, 0),
            slice(0x41, 0, 5, 1), // P
            slice(0x01, 0, 5, 2), // P, not a reference
            slice(0x41, 0, 2, 2), // I, not IDR
            sps(0),
        ];
        let mut out: Vec<AccessUnit> = stream.iter().filter_map(|u| units.push(u)).collect();
        out.extend(units.finish());
        let got: Vec<_> = out
            .iter()
            .map(|a| (a.picture, a.frame_num, a.reference))
            .collect();
        assert_eq!(
            got,
            vec![
                (Some(Picture::Idr), Some((0, 16)), true),
                (Some(Picture::Predicted), Some((1, 16)), true),
                (Some(Picture::Predicted), Some((2, 16)), false),
                (Some(Picture::Intra), Some((2, 16)), true),
                (None, None, false),
            ]
        );
        assert_eq!(
            out[0].data,
            [sps(0), pps(), slice(0x65, 0, 7, 0), slice(0x65, 40, 7, 0)].concat()
        );
    }

    #[test]
    fn frame_num_is_not_reported_without_its_parameter_sets() {
        let mut units = AccessUnits::default();
        assert!(units.push(&slice(0x41, 0, 5, 3)).is_none());
        let au = units.push(&slice(0x41, 0, 5, 4)).expect("a frame");
        assert_eq!((au.picture, au.frame_num), (Some(Picture::Predicted), None));
    }
}
