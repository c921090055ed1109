//! Replay of a recorded stream as if it were a camera.
//!
//! Two layouts are read:
//!
//! - the project's stream directory (`manifest.toml`, `camera.toml`,
//!   `video.h264`, `video.pts`, `index.csv`; see `deckwatch_proto::stream`):
//!   every frame gets the capture and GPS times of its index line;
//! - a directory with what `rpicam-vid --codec h264 --inline -o video.h264
//!   --save-pts video.pts` writes on a Pi: capture times from the timestamp
//!   file, no GPS time (frames are `unsynced`), and the camera config from
//!   the node's config.
//!
//! The H.264 file is read in chunks and split into NAL units and access
//! units as it goes (a day of video does not fit in memory); access unit k
//! of the video is frame k of the index, and is decoded with OpenH264 as a
//! whole.
//!
//! Damage is skipped, not fatal. A frame that does not decode is skipped,
//! and so is every frame after it up to the next IDR or all-intra picture
//! that decodes (they are predicted from it, directly or not): skipped
//! frames are counted ([`Capture::losses`]), each run of them is logged
//! once ([`Skips`]), and the frames after keep their numbers and times. A
//! picture whose `frame_num` contradicts the count (a start code lost or
//! made by the damage) is skipped the same way, and two consecutive ones
//! that agree correct the count. A video that ends before its index ends
//! the replay normally with the warning "video ends after N frames; its
//! index has M"; one with more frames than its index ends after the
//! index's last frame, with a warning. An empty video file, and a video in
//! which no frame decodes, are errors naming the file.

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use deckwatch_proto::stream::{index_from_pts, read_pts, RecordedStream, MANIFEST_FILE};
use deckwatch_proto::{CameraConfig, IndexRecord, SyncState};
use openh264::decoder::Decoder;
use openh264::formats::YUVSource;

use super::h264::{AccessUnit, AccessUnits, Picture};
use super::{Capture, CaptureError, Losses, Skips};
use crate::frame::{Frame, GpsStamp};

const CHUNK: usize = 1 << 20;

/// Splits an Annex-B byte stream into NAL units (each with its start code)
/// as bytes arrive.
#[derive(Debug, Default)]
pub struct AnnexB {
    buf: Vec<u8>,
    /// Bytes before this were handed out.
    head: usize,
    /// Where the search for the next start code resumes.
    scan: usize,
}

fn start_code_at(b: &[u8], i: usize) -> bool {
    i + 3 <= b.len() && b[i] == 0 && b[i + 1] == 0 && b[i + 2] == 1
}

impl AnnexB {
    pub fn push(&mut self, bytes: &[u8]) {
        if self.head > 0 {
            self.buf.drain(..self.head);
            self.scan -= self.head.min(self.scan);
            self.head = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Where the first unit starts: its start code, with the leading zero
    /// of a four-byte one.
    fn first(&self) -> Option<usize> {
        let b = &self.buf;
        let i = (self.head..b.len()).find(|&i| start_code_at(b, i))?;
        Some(if i > self.head && b[i - 1] == 0 {
            i - 1
        } else {
            i
        })
    }

    /// The next complete NAL unit (one followed by another start code).
    pub fn next_unit(&mut self) -> Option<Vec<u8>> {
        let first = self.first()?;
        let body = if start_code_at(&self.buf, first) {
            first + 3
        } else {
            first + 4
        };
        let from = self.scan.max(body);
        match (from..self.buf.len()).find(|&i| start_code_at(&self.buf, i)) {
            Some(n) => {
                let unit = self.buf[first..n].to_vec();
                self.head = n;
                self.scan = n;
                Some(unit)
            }
            None => {
                // Resume two bytes back: a start code may straddle chunks.
                self.scan = self.buf.len().saturating_sub(2).max(body);
                None
            }
        }
    }

    /// What is left at the end of the stream.
    pub fn finish(&mut self) -> Option<Vec<u8>> {
        let first = self.first()?;
        let unit = self.buf[first..].to_vec();
        self.buf.clear();
        self.head = 0;
        self.scan = 0;
        (unit.len() > 4).then_some(unit)
    }
}

/// What OpenH264's decoding state bits mean (`DECODING_STATE`).
const DECODER_STATES: [(i64, &str); 11] = [
    (0x01, "frame pending"),
    (0x02, "reference lost"),
    (0x04, "bitstream error"),
    (0x08, "dependency layer lost"),
    (0x10, "no parameter sets"),
    (0x20, "data error concealed"),
    (0x40, "reference list incomplete"),
    (0x1000, "invalid argument"),
    (0x2000, "initial option expected"),
    (0x4000, "out of memory"),
    (0x8000, "output buffer too small"),
];

/// Why a frame did not decode, in words.
fn decoding_failed(e: &openh264::Error) -> String {
    let code = e.native_code();
    let names: Vec<&str> = DECODER_STATES
        .iter()
        .filter(|(bit, _)| code & bit != 0)
        .map(|(_, name)| *name)
        .collect();
    if names.is_empty() {
        format!("H.264 decoding failed: {e}")
    } else {
        format!("H.264 decoding failed (OpenH264: {})", names.join(", "))
    }
}

/// What a picture's `frame_num` says of the count of access units.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Count {
    /// Agrees, or cannot tell.
    Fits,
    /// Disagrees: the picture's number is in doubt.
    Doubtful,
    /// Two consecutive pictures agree that this one is frame `k`.
    Corrected(u64),
}

/// Checks the count of access units against `frame_num`. While every
/// picture since the last IDR is a reference picture (and the sequence
/// allows no gaps in `frame_num`), a picture's `frame_num` is its distance
/// from that IDR modulo `MaxFrameNum`; a non-reference picture ends the
/// check until the next IDR.
#[derive(Debug, Default)]
struct Numbering {
    idr: Option<u64>,
    regular: bool,
    /// The correction the last picture asked for.
    proposed: Option<i64>,
}

impl Numbering {
    fn check(&mut self, au: &AccessUnit, counted: u64) -> Count {
        if au.picture == Some(Picture::Idr) {
            *self = Self {
                idr: Some(counted),
                regular: true,
                proposed: None,
            };
            return Count::Fits;
        }
        if !au.reference {
            self.regular = false;
        }
        let (Some(idr), true, Some((f, m))) = (self.idr, self.regular, au.frame_num) else {
            self.proposed = None;
            return Count::Fits;
        };
        let m = i64::from(m);
        let expected = (counted.saturating_sub(idr) as i64).rem_euclid(m);
        let mut d = (i64::from(f) - expected).rem_euclid(m);
        if d == 0 {
            self.proposed = None;
            return Count::Fits;
        }
        if d > m / 2 {
            d -= m;
        }
        let k = counted as i64 + d;
        if k <= idr as i64 {
            self.proposed = None;
            return Count::Doubtful;
        }
        if self.proposed == Some(d) {
            self.proposed = None;
            return Count::Corrected(k as u64);
        }
        self.proposed = Some(d);
        Count::Doubtful
    }
}

/// A recorded stream opened for replay.
pub struct Replay {
    video: PathBuf,
    file: File,
    splitter: AnnexB,
    units: AccessUnits,
    eof: bool,
    /// No more frames: the video or its index has ended.
    ended: bool,
    decoder: Decoder,
    index: Vec<IndexRecord>,
    /// Whether the index carries GPS times (project streams) or not.
    timed: bool,
    /// The number of the next access unit.
    next: u64,
    numbering: Numbering,
    /// Frames are being skipped until an intra picture decodes.
    damaged: bool,
    delivered: u64,
    skips: Skips,
    /// Why the first skipped frame was skipped.
    first_skip: Option<String>,
    missing: u64,
    ready: Option<Frame>,
    width: u32,
    height: u32,
    fps: f64,
}

impl Replay {
    /// Opens `dir`. `camera` is the node's camera config, required for an
    /// `rpicam-vid` recording and checked against a project stream's size.
    /// Returns the replay and the camera config to use. An empty video file
    /// is an error naming it.
    pub fn open(
        dir: &Path,
        camera: Option<&CameraConfig>,
    ) -> Result<(Self, CameraConfig), CaptureError> {
        let src = |message: String| CaptureError::Source {
            path: dir.display().to_string(),
            message,
        };
        let (video, index, cam, timed, fps) = if dir.join(MANIFEST_FILE).is_file() {
            let s = RecordedStream::open(dir)?;
            let cam = camera.cloned().unwrap_or_else(|| s.camera.clone());
            if (cam.width, cam.height) != (s.manifest.width, s.manifest.height) {
                return Err(src(format!(
                    "the stream is {}x{} but the node's camera config says {}x{}",
                    s.manifest.width, s.manifest.height, cam.width, cam.height
                )));
            }
            (s.video_path(), s.index, cam, true, s.manifest.fps)
        } else {
            let video = dir.join("video.h264");
            let pts = dir.join("video.pts");
            if !(video.is_file() && pts.is_file()) {
                return Err(src(format!(
                    "neither a stream ({MANIFEST_FILE}) nor an rpicam-vid recording (video.h264 and video.pts)"
                )));
            }
            let cam = camera.cloned().ok_or_else(|| {
                src("an rpicam-vid recording has no camera config: give node.camera_config".into())
            })?;
            let index = index_from_pts(&read_pts(&pts)?, 0, SyncState::Unsynced, 1_000_000_000);
            let fps = cam.fps;
            (video, index, cam, false, fps)
        };
        let video_err = |message: String| CaptureError::Source {
            path: video.display().to_string(),
            message,
        };
        let file = File::open(&video).map_err(|e| video_err(e.to_string()))?;
        let len = file.metadata().map_err(|e| video_err(e.to_string()))?.len();
        if len == 0 {
            return Err(video_err(format!(
                "the video file is empty; its index has {} frames",
                index.len()
            )));
        }
        let decoder = Decoder::new().map_err(|e| src(format!("H.264 decoder: {e}")))?;
        Ok((
            Self {
                skips: Skips::new(video.display().to_string()),
                video,
                file,
                splitter: AnnexB::default(),
                units: AccessUnits::default(),
                eof: false,
                ended: false,
                decoder,
                index,
                timed,
                next: 0,
                numbering: Numbering::default(),
                damaged: false,
                delivered: 0,
                first_skip: None,
                missing: 0,
                ready: None,
                width: cam.width,
                height: cam.height,
                fps,
            },
            cam,
        ))
    }

    /// Frames in the index.
    pub fn frame_count(&self) -> usize {
        self.index.len()
    }

    fn err(&self, message: String) -> CaptureError {
        CaptureError::Source {
            path: self.video.display().to_string(),
            message,
        }
    }

    /// Counts frames `first..=last` as skipped, from now on until an intra
    /// picture decodes.
    fn skip(&mut self, first: u64, last: u64, reason: String) {
        self.damaged = true;
        let at = if first == last {
            format!("frame {first}: {reason}")
        } else {
            format!("frames {first}–{last}: {reason}")
        };
        self.first_skip.get_or_insert(at);
        self.skips.skip(first, last, || reason);
    }

    /// The number of access unit `au` (the count, checked against its
    /// `frame_num`), and whether it is in doubt.
    fn number(&mut self, au: &AccessUnit) -> (u64, bool) {
        let counted = self.next;
        let k = match self.numbering.check(au, counted) {
            Count::Fits => counted,
            Count::Doubtful => return (counted, true),
            Count::Corrected(k) => {
                tracing::warn!(
                    video = %self.video.display(),
                    counted,
                    frame = k,
                    "frame_num says access unit {counted} is frame {k}: the count is corrected"
                );
                if k > counted {
                    self.skip(counted, k - 1, "lost in a damaged part of the video".into());
                }
                k
            }
        };
        (k, false)
    }

    /// Decodes one access unit: a frame delivered, or skipped.
    fn decode(&mut self, au: AccessUnit) -> Result<(), CaptureError> {
        let Some(picture) = au.picture else {
            // Parameter sets or delimiters without a slice: no frame.
            let _ = self.decoder.decode(&au.data);
            return Ok(());
        };
        let (k, doubtful) = self.number(&au);
        self.next = k + 1;
        let Some(r) = usize::try_from(k)
            .ok()
            .and_then(|i| self.index.get(i))
            .copied()
        else {
            tracing::warn!(
                video = %self.video.display(),
                index = self.index.len(),
                "the video has more frames than the {} of its index; the rest is not replayed",
                self.index.len()
            );
            return self.end();
        };
        let accept = !doubtful && (!self.damaged || picture.intra());
        let (w, h) = (self.width as usize, self.height as usize);
        let decoded: Result<Vec<u8>, String> = match self.decoder.decode(&au.data) {
            Ok(Some(_)) if doubtful => Err("its frame_num contradicts the count of frames".into()),
            Ok(Some(_)) if !accept => Err("predicted from a frame that did not decode".into()),
            Ok(Some(yuv)) if yuv.dimensions() != (w, h) => {
                let (pw, ph) = yuv.dimensions();
                Err(format!("the picture is {pw}x{ph}; the stream is {w}x{h}"))
            }
            Ok(Some(yuv)) => {
                let mut rgb = vec![0u8; w * h * 3];
                yuv.write_rgb8(&mut rgb);
                Ok(rgb)
            }
            Ok(None) => Err("the decoder gave no picture".into()),
            Err(e) => Err(decoding_failed(&e)),
        };
        match decoded {
            Ok(rgb) => {
                self.damaged = false;
                self.skips.end_run();
                self.delivered += 1;
                self.ready = Some(Frame {
                    frame: r.frame,
                    width: self.width,
                    height: self.height,
                    rgb,
                    capture_ns: r.capture_ns,
                    host_ns: None,
                    gps: self.timed.then_some(GpsStamp {
                        gps_ns: r.gps_ns,
                        sync: r.sync,
                        sigma_ns: r.gps_sigma_ns,
                    }),
                });
            }
            Err(reason) => self.skip(k, k, reason),
        }
        Ok(())
    }

    /// The end of the video (or of its index): logs the last run of
    /// skipped frames and what is missing.
    fn end(&mut self) -> Result<(), CaptureError> {
        self.ended = true;
        self.skips.end_run();
        let left = self.decoder.flush_remaining().map_or(0, |p| p.len());
        if left > 0 {
            tracing::warn!(
                video = %self.video.display(),
                pictures = left,
                "{left} pictures left in the decoder at the end are not replayed (no frame to give them to)"
            );
        }
        let (n, m) = (self.next, self.index.len() as u64);
        if self.delivered == 0 {
            return Err(self.err(match &self.first_skip {
                Some(first) => format!(
                    "no frame could be decoded ({n} frames in the video, {m} in its index; {first})"
                ),
                None => format!("no H.264 frame in the video ({m} in its index)"),
            }));
        }
        if n < m {
            self.missing = m - n;
            tracing::warn!(
                video = %self.video.display(),
                frames = n,
                index = m,
                "video ends after {n} frames; its index has {m}"
            );
        }
        Ok(())
    }
}

impl Capture for Replay {
    fn format(&self) -> (u32, u32, f64) {
        (self.width, self.height, self.fps)
    }

    fn live(&self) -> bool {
        false
    }

    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        loop {
            if let Some(f) = self.ready.take() {
                return Ok(Some(f));
            }
            if self.ended {
                return Ok(None);
            }
            let unit = match self.splitter.next_unit() {
                Some(unit) => Some(unit),
                None if self.eof => self.splitter.finish(),
                None => {
                    let mut chunk = vec![0u8; CHUNK];
                    let n = self
                        .file
                        .read(&mut chunk)
                        .map_err(|e| self.err(e.to_string()))?;
                    if n == 0 {
                        self.eof = true;
                    } else {
                        self.splitter.push(&chunk[..n]);
                    }
                    continue;
                }
            };
            let au = match unit {
                Some(unit) => self.units.push(&unit),
                None => match self.units.finish() {
                    Some(au) => Some(au),
                    None => {
                        self.end()?;
                        continue;
                    }
                },
            };
            if let Some(au) = au {
                self.decode(au)?;
            }
        }
    }

    fn losses(&self) -> Losses {
        Losses {
            skipped: self.skips.total(),
            missing: self.missing,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn annex_b_split_across_chunks() {
        let stream: Vec<u8> = [
            &[0u8, 0, 0, 1, 0x67, 1, 2][..],
            &[0, 0, 1, 0x68, 3],
            &[0, 0, 0, 1, 0x65, 0, 0, 3, 1, 9],
        ]
        .concat();
        for cut in 1..stream.len() {
            let mut s = AnnexB::default();
            let mut units = Vec::new();
            for part in [&stream[..cut], &stream[cut..]] {
                s.push(part);
                while let Some(u) = s.next_unit() {
                    units.push(u);
                }
            }
            units.extend(s.finish());
            assert_eq!(
                units,
                vec![
                    vec![0, 0, 0, 1, 0x67, 1, 2],
                    vec![0, 0, 1, 0x68, 3, 0],
                    vec![0, 0, 1, 0x65, 0, 0, 3, 1, 9],
                ],
                "cut at {cut}"
            );
        }
    }
}
