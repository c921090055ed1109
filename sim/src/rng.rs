//! Seeded, domain-separated randomness.
//!
//! Every random quantity in the simulator comes from an [`Rng`] made by
//! [`Rng::new`] from a *domain* string, a seed and a stream number. Two
//! domains never share a stream, whatever the seeds: that is how training
//! scenes (`"labels"`) are kept apart from test renders (`"render"`, `"sway"`,
//! …) even when a user passes the same number to both.

/// SplitMix64: small, fast, and good enough for rendering noise.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
}

fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl Rng {
    pub fn new(domain: &str, seed: u64, stream: u64) -> Self {
        // FNV-1a of the domain, then mixed with seed and stream.
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in domain.bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
        let state = mix(mix(h ^ mix(seed)) ^ stream.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        Self { state }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix(self.state)
    }

    /// Uniform in `[0, 1)`.
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }

    /// Uniform integer in `0..n` (`n > 0`).
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n.max(1)
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.f64().max(1e-300);
        let u2 = self.f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    pub fn chance(&mut self, p: f64) -> bool {
        self.f64() < p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn domains_and_seeds_separate_streams() {
        let a: Vec<u64> = (0..4)
            .map(|_| Rng::new("render", 1, 0).next_u64())
            .collect();
        assert!(
            a.windows(2).all(|w| w[0] == w[1]),
            "same inputs, same stream"
        );
        assert_ne!(
            Rng::new("render", 1, 0).next_u64(),
            Rng::new("labels", 1, 0).next_u64()
        );
        assert_ne!(
            Rng::new("render", 1, 0).next_u64(),
            Rng::new("render", 2, 0).next_u64()
        );
        assert_ne!(
            Rng::new("render", 1, 0).next_u64(),
            Rng::new("render", 1, 1).next_u64()
        );
    }

    #[test]
    fn uniform_is_in_range() {
        let mut r = Rng::new("t", 0, 0);
        let mean: f64 = (0..10_000).map(|_| r.f64()).sum::<f64>() / 10_000.0;
        assert!((mean - 0.5).abs() < 0.02);
    }
}
