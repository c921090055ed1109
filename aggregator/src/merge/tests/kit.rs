//! Builders of the merge tests' inputs: trucks' tires, and the messages
//! of cameras that see them.

use deckwatch_proto::message::TiresMessage;
use deckwatch_proto::Side;
pub(crate) use deckwatch_testkit::messages::{message, tires};

use crate::chain::complete;
use crate::merge::{Dropped, MergeParams, Merger, Passage};
use crate::smooth::{SmoothParams, Smoother};

pub(crate) const MS: i64 = 1_000_000;
pub(crate) use deckwatch_testkit::messages::FRAME;

/// The merge with the stages the chain runs after it
/// ([`crate::chain::complete`]): smoothing, then the systematic σ floor.
pub(crate) struct Run {
    pub(crate) merger: Merger,
    smoother: Smoother,
    systematic_sigma_m: f64,
}

impl Run {
    /// The merge of `params`, smoothed with the default settings.
    pub(crate) fn new(params: MergeParams) -> Self {
        Self::with_smoothing(params, SmoothParams::default())
    }

    /// The merge of `params`, smoothed with `smooth`.
    pub(crate) fn with_smoothing(params: MergeParams, smooth: SmoothParams) -> Self {
        Self {
            smoother: Smoother::new(smooth, params.period_ns),
            systematic_sigma_m: params.systematic_sigma_m,
            merger: Merger::new(params),
        }
    }

    pub(crate) fn push(&mut self, msg: &TiresMessage) {
        self.merger.push(msg);
    }

    pub(crate) fn poll(&mut self, now_ns: i64) -> Vec<Passage> {
        let done = self.merger.poll(now_ns);
        self.complete(done)
    }

    pub(crate) fn finish(&mut self) -> Vec<Passage> {
        let done = self.merger.finish();
        self.complete(done)
    }

    pub(crate) fn active(&self) -> usize {
        self.merger.active()
    }

    pub(crate) fn take_dropped(&mut self) -> Vec<Dropped> {
        self.merger.take_dropped()
    }

    fn complete(&self, done: Vec<Passage>) -> Vec<Passage> {
        done.into_iter()
            .map(|p| complete(p, &self.smoother, self.systematic_sigma_m))
            .collect()
    }
}

/// A truck as [`message`] takes it: (camera track, front X at time 0 (m),
/// velocity along X (m/s), lane centre Y (m)).
pub(crate) type Truck = (u64, f64, f64, f64);

/// A test camera: sees one side's tires within an X range (m), stamps its
/// frames `delay_ns` after the frame times, with the ±`noise` m error
/// pattern of [`message`] (default 1 cm).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Cam<'a> {
    name: &'a str,
    side: Side,
    range: (f64, f64),
    delay_ns: i64,
    noise: f64,
}

impl<'a> Cam<'a> {
    pub(crate) const fn new(name: &'a str, side: Side, range: (f64, f64)) -> Self {
        Self {
            name,
            side,
            range,
            delay_ns: 0,
            noise: 0.01,
        }
    }

    /// Frames stamped this long (ns) after the frame times.
    pub(crate) const fn delay(self, delay_ns: i64) -> Self {
        Self { delay_ns, ..self }
    }

    /// The error pattern's size (m).
    pub(crate) const fn noise(self, noise: f64) -> Self {
        Self { noise, ..self }
    }

    /// The camera's message of frame `k` (at `k` [`FRAME`]s plus its delay).
    pub(crate) fn frame(&self, k: i64, trucks: &[Truck]) -> TiresMessage {
        let mut m = message(
            self.name,
            self.side,
            self.range,
            k * FRAME + self.delay_ns,
            trucks,
            self.noise,
        );
        m.frame = k as u64;
        m.seq = Some(k as u64);
        m
    }
}

/// Camera `cam`'s `frames` of `trucks`, pushed into `mg`.
pub(crate) fn push_frames(mg: &mut Run, cam: Cam, frames: std::ops::Range<i64>, trucks: &[Truck]) {
    for k in frames {
        mg.push(&cam.frame(k, trucks));
    }
}

/// One truck at 22 m/s seen by camera `a` for 60 frames but `lost`,
/// smoothed with `smooth`.
pub(crate) fn one_camera_passage(
    params: MergeParams,
    smooth: SmoothParams,
    lost: std::ops::Range<i64>,
) -> Passage {
    let mut mg = Run::with_smoothing(params, smooth);
    let a = Cam::new("a", Side::N, (0.0, 80.0)).noise(0.02);
    for k in (0..60).filter(|k| !lost.contains(k)) {
        mg.push(&a.frame(k, &[(1, 10.0, 22.0, -1.8)]));
    }
    mg.finish().remove(0)
}

/// The trucks of the passing tests: (x0, v, y) of [`tires`].
pub(crate) const EAST: (f64, f64, f64) = (5.0, 16.0, -1.8);
pub(crate) const WEST: (f64, f64, f64) = (55.0, -16.0, 1.8);

/// Frame `k` of [`EAST`] and [`WEST`] passing: camera "n" sees both
/// (tracks 1, 2), camera "s" the trucks `s_tracks` (track, truck).
pub(crate) fn push_passing(mg: &mut Run, k: i64, s_tracks: &[(u64, (f64, f64, f64))]) {
    let trucks = [(1, EAST.0, EAST.1, EAST.2), (2, WEST.0, WEST.1, WEST.2)];
    mg.push(&Cam::new("n", Side::N, (0.0, 60.0)).frame(k, &trucks));
    let s: Vec<_> = s_tracks
        .iter()
        .map(|&(track, (x0, v, y))| (track, x0, v, y))
        .collect();
    mg.push(
        &Cam::new("s", Side::S, (0.0, 60.0))
            .delay(7 * MS)
            .frame(k, &s),
    );
}

/// `p` is the passage of truck (x0, v, y) of [`tires`]: its speed
/// within 0.2 m/s, every record within 3 cm.
pub(crate) fn assert_on_truth(p: &Passage, (x0, v, y): (f64, f64, f64)) {
    assert!((p.velocity[0] - v).abs() < 0.2, "{:?}", p.velocity);
    for r in &p.records {
        let truth = tires(x0, v, y, r.time_ns);
        let (_, _, x, yy) = truth
            .iter()
            .find(|(a, s, _, _)| *a == r.axle && *s == r.side)
            .copied()
            .expect("axle");
        assert!((x - r.x).hypot(yy - r.y) < 0.03, "{r:?} vs {x},{yy}");
    }
}
