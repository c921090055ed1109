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
//! The H.264 file is read in chunks and split into NAL units as it goes (a
//! day of video does not fit in memory); frames are decoded with OpenH264.
//! A video with more frames than its index, or fewer, is an error naming
//! both counts — after every frame that could be delivered was.

use std::collections::VecDeque;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use deckwatch_proto::stream::{index_from_pts, read_pts, RecordedStream, MANIFEST_FILE};
use deckwatch_proto::{CameraConfig, IndexRecord, SyncState};
use openh264::decoder::Decoder;
use openh264::formats::YUVSource;

use super::{Capture, CaptureError};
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

/// A recorded stream opened for replay.
pub struct Replay {
    video: PathBuf,
    file: File,
    splitter: AnnexB,
    eof: bool,
    decoder: Decoder,
    index: Vec<IndexRecord>,
    /// Whether the index carries GPS times (project streams) or not.
    timed: bool,
    next: usize,
    ready: VecDeque<Frame>,
    width: u32,
    height: u32,
    fps: f64,
}

impl Replay {
    /// Opens `dir`. `camera` is the node's camera config, required for an
    /// `rpicam-vid` recording and checked against a project stream's size.
    /// Returns the replay and the camera config to use.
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
        let file = File::open(&video).map_err(|e| CaptureError::Source {
            path: video.display().to_string(),
            message: e.to_string(),
        })?;
        let decoder = Decoder::new().map_err(|e| src(format!("H.264 decoder: {e}")))?;
        Ok((
            Self {
                video,
                file,
                splitter: AnnexB::default(),
                eof: false,
                decoder,
                index,
                timed,
                next: 0,
                ready: VecDeque::new(),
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

    fn decode_unit(&mut self, unit: &[u8]) -> Result<(), CaptureError> {
        let decoded = self
            .decoder
            .decode(unit)
            .map_err(|e| CaptureError::Source {
                path: self.video.display().to_string(),
                message: format!("frame {}: H.264 decoding failed: {e}", self.next),
            })?;
        if let Some(yuv) = decoded {
            let (w, h) = yuv.dimensions();
            let mut rgb = vec![0u8; w * h * 3];
            yuv.write_rgb8(&mut rgb);
            self.deliver(w, h, rgb)?;
        }
        Ok(())
    }

    fn deliver(&mut self, w: usize, h: usize, rgb: Vec<u8>) -> Result<(), CaptureError> {
        let k = self.next;
        if (w as u32, h as u32) != (self.width, self.height) {
            return Err(self.err(format!(
                "frame {k} is {w}x{h}; the stream is {}x{}",
                self.width, self.height
            )));
        }
        let Some(r) = self.index.get(k).copied() else {
            return Err(self.err(format!(
                "the video has more frames than the {} of its index",
                self.index.len()
            )));
        };
        self.next += 1;
        self.ready.push_back(Frame {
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
            if let Some(f) = self.ready.pop_front() {
                return Ok(Some(f));
            }
            if let Some(unit) = self.splitter.next_unit() {
                self.decode_unit(&unit)?;
                continue;
            }
            if self.eof {
                if let Some(unit) = self.splitter.finish() {
                    self.decode_unit(&unit)?;
                    continue;
                }
                let rest: Vec<Vec<u8>> = match self.decoder.flush_remaining() {
                    Ok(frames) => frames
                        .iter()
                        .map(|y| {
                            let (w, h) = y.dimensions();
                            let mut rgb = vec![0u8; w * h * 3];
                            y.write_rgb8(&mut rgb);
                            rgb
                        })
                        .collect(),
                    Err(_) => Vec::new(),
                };
                let (w, h) = (self.width as usize, self.height as usize);
                for rgb in rest {
                    if rgb.len() == w * h * 3 {
                        self.deliver(w, h, rgb)?;
                    }
                }
                if let Some(f) = self.ready.pop_front() {
                    return Ok(Some(f));
                }
                if self.next < self.index.len() {
                    return Err(self.err(format!(
                        "the video ends after {} frames; its index has {}",
                        self.next,
                        self.index.len()
                    )));
                }
                return Ok(None);
            }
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
