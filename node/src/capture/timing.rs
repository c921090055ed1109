//! When a live frame's rows were exposed, from what its driver says.
//!
//! The pipeline takes a frame's time as the middle of its first row's
//! exposure, and each later row one line period after the one before
//! ([`deckwatch_proto::Sensor`]). Drivers stamp frames elsewhere:
//! libcamera's `SensorTimestamp` and V4L2's `V4L2_BUF_FLAG_TSTAMP_SRC_SOE`
//! at the start of the first row's exposure, V4L2's default
//! (`…_TSTAMP_SRC_EOF`) when the last row has been read. [`frame_time_ns`]
//! carries a stamp to the frame's time (V4L2 does not say a frame's
//! exposure, so its frames are taken at the start of theirs: at most 1 ms
//! early with the 2 ms exposure cap); [`sensor_timing`] puts the line
//! period a driver reports into the camera config's row timing.

use deckwatch_proto::{Sensor, Shutter};

/// Where in its frame a driver's timestamp falls.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StampPoint {
    /// The first row's exposure begins.
    FirstRowExposure,
    /// The last row has been read out (its exposure has just ended).
    FrameEnd,
}

/// The frame's time (the middle of its first row's exposure, on the
/// stamp's clock, ns) from a driver's `stamp_ns` taken at `at`:
/// half the exposure `exposure_ns` (0 when unknown) after the start, or
/// before the end of the first row's exposure, which ended the readout of
/// the other `height − 1` rows (`line_period_ns` apart) before the frame's
/// end.
pub fn frame_time_ns(
    stamp_ns: i64,
    at: StampPoint,
    exposure_ns: Option<i64>,
    line_period_ns: f64,
    height: u32,
) -> i64 {
    let half = exposure_ns.unwrap_or(0).max(0) / 2;
    match at {
        StampPoint::FirstRowExposure => stamp_ns.saturating_add(half),
        StampPoint::FrameEnd => {
            let readout = (line_period_ns.max(0.0) * f64::from(height.saturating_sub(1))).round();
            stamp_ns.saturating_sub(readout as i64).saturating_sub(half)
        }
    }
}

/// A sensor's line period from V4L2's image-source controls, ns: a line
/// is the active `width` plus the horizontal blanking `hblank`, in pixels,
/// read at `pixel_rate` pixels a second. `None` for values no sensor has.
pub fn line_period_from_controls(width: u32, hblank: i64, pixel_rate: i64) -> Option<f64> {
    let line = i64::from(width).checked_add(hblank)?;
    (hblank >= 0 && pixel_rate > 0).then(|| line as f64 * 1e9 / pixel_rate as f64)
}

/// The row timing the pipeline uses: the camera config's, with its line
/// period replaced by the one the driver reports (`driver_ns`) under a
/// rolling shutter. A driver's line timing does not say whether the shutter
/// rolls (global-shutter sensors report one too), so a global shutter in
/// the config stays global. The second value says what changed, and by how
/// much the config was off, for the log.
pub fn sensor_timing(
    config: Sensor,
    driver_ns: Option<f64>,
    height: u32,
) -> (Sensor, Option<String>) {
    let Some(driver) = driver_ns.filter(|d| d.is_finite() && *d > 0.0) else {
        return (config, None);
    };
    if config.shutter != Shutter::Rolling {
        return (config, None);
    }
    let configured = config.line_period_ns(height);
    let sensor = Sensor {
        line_period_us: Some(driver * 1e-3),
        readout_ms: None,
        ..config
    };
    let note = format!(
        "line period {:.3} µs from the driver (readout {:.2} ms for {height} rows); the camera config says {:.3} µs ({:+.1} %)",
        driver * 1e-3,
        driver * f64::from(height) * 1e-6,
        configured * 1e-3,
        (configured / driver - 1.0) * 100.0
    );
    (sensor, Some(note))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stamp_at_the_start_of_exposure_moves_by_half_the_exposure() {
        let t = 1_000_000_000;
        assert_eq!(
            frame_time_ns(
                t,
                StampPoint::FirstRowExposure,
                Some(2_000_000),
                27_777.8,
                720
            ),
            t + 1_000_000
        );
        assert_eq!(
            frame_time_ns(t, StampPoint::FirstRowExposure, None, 27_777.8, 720),
            t
        );
    }

    #[test]
    fn a_stamp_at_the_frames_end_moves_back_by_the_readout_and_half_the_exposure() {
        let t = 1_000_000_000;
        // 719 rows × 27 777.78 ns = 19 972 222 ns, and 1 ms.
        let lp = 20e6 / 720.0;
        assert_eq!(
            frame_time_ns(t, StampPoint::FrameEnd, Some(2_000_000), lp, 720),
            t - 19_972_222 - 1_000_000
        );
        // A global shutter with no known line timing: only the exposure.
        assert_eq!(
            frame_time_ns(t, StampPoint::FrameEnd, Some(2_000_000), 0.0, 720),
            t - 1_000_000
        );
    }

    #[test]
    fn the_line_period_comes_from_width_blanking_and_pixel_rate() {
        // IMX219 at 1920 wide: 3448 px a line at 182.4 Mpx/s = 18.904 µs.
        let lp = line_period_from_controls(1920, 3448 - 1920, 182_400_000).unwrap();
        assert!((lp - 18_903.5).abs() < 0.1, "{lp}");
        assert_eq!(line_period_from_controls(1920, -1, 182_400_000), None);
        assert_eq!(line_period_from_controls(1920, 100, 0), None);
    }

    #[test]
    fn the_drivers_line_period_replaces_the_configs_only_under_a_rolling_shutter() {
        let rolling = Sensor::rolling(20.0);
        let (s, note) = sensor_timing(rolling, Some(18_903.5), 720);
        assert_eq!(s.line_period_us, Some(18.9035));
        assert_eq!(s.readout_ms, None);
        assert_eq!(s.shutter, Shutter::Rolling);
        let note = note.unwrap();
        assert!(note.contains("18.904 µs from the driver"), "{note}");
        assert!(note.contains("27.778 µs"), "{note}");
        // Global stays global; no driver timing changes nothing.
        assert_eq!(
            sensor_timing(Sensor::GLOBAL, Some(18_903.5), 720),
            (Sensor::GLOBAL, None)
        );
        assert_eq!(sensor_timing(rolling, None, 720), (rolling, None));
        assert_eq!(sensor_timing(rolling, Some(f64::NAN), 720), (rolling, None));
    }
}
