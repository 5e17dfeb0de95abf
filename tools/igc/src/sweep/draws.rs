//! Seeded random draws: flight `i`'s value of random dimension `d` is a pure function of
//! `(seed, i, d)`, so a flight draws the same whatever thread, shard or resumed run flies it.
//!
//! The generator is SplitMix64 (Steele, Lea and Flood, 2014) used as a hash of the three
//! numbers; it is written here rather than taken from a crate so that a sweep's draws cannot
//! change with a dependency's version (a stored seed must replay the same flights for good).

/// How a random dimension draws.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distribution {
    /// Uniform on `[lo, hi)`.
    Uniform { lo: f64, hi: f64 },
    /// Normal with this mean and standard deviation.
    Normal { mean: f64, std: f64 },
    /// `exp` of a uniform on `[ln lo, ln hi)` (`0 < lo < hi`): as likely in each decade.
    LogUniform { lo: f64, hi: f64 },
}

impl Distribution {
    /// The value of flight `flight` for dimension `dim`.
    pub fn draw(&self, seed: u64, flight: u64, dim: u64) -> f64 {
        let u = |k: u64| unit(seed, flight, dim * 2 + k);
        match *self {
            Distribution::Uniform { lo, hi } => lo + (hi - lo) * u(0),
            Distribution::Normal { mean, std } => {
                // Box-Muller: 1 - u is in (0, 1], so the logarithm is finite.
                let r = (-2.0 * (1.0 - u(0)).ln()).sqrt();
                mean + std * r * (std::f64::consts::TAU * u(1)).cos()
            }
            Distribution::LogUniform { lo, hi } => (lo.ln() + (hi.ln() - lo.ln()) * u(0)).exp(),
        }
    }

    /// The range a figure bins the values over: the bounds, or the mean +- 3 standard
    /// deviations.
    pub fn range(&self) -> (f64, f64) {
        match *self {
            Distribution::Uniform { lo, hi } | Distribution::LogUniform { lo, hi } => (lo, hi),
            Distribution::Normal { mean, std } => (mean - 3.0 * std, mean + 3.0 * std),
        }
    }
}

/// SplitMix64's finaliser.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A uniform number in `[0, 1)` from `(seed, flight, stream)` (53 random bits).
fn unit(seed: u64, flight: u64, stream: u64) -> f64 {
    let h = mix(mix(mix(seed) ^ flight) ^ stream);
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}
