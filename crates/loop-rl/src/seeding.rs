//! One master seed, named independent streams: `Seeds::new(7).rng("env")` and
//! `Seeds::new(7).rng("planner")` never share state, and adding a stream never changes another.

use rand::SeedableRng;
use rand_pcg::Pcg64;

/// Derives per-purpose seeds from the run's master seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Seeds {
    master: u64,
}

fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

fn fnv1a(name: &str) -> u64 {
    name.bytes().fold(0xCBF2_9CE4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

impl Seeds {
    pub fn new(master: u64) -> Self {
        Self { master }
    }

    pub fn master(&self) -> u64 {
        self.master
    }

    /// The seed of stream `name`.
    pub fn seed(&self, name: &str) -> u64 {
        splitmix64(splitmix64(self.master) ^ splitmix64(fnv1a(name)))
    }

    /// A portable generator (PCG64) for stream `name`: the same on every platform.
    pub fn rng(&self, name: &str) -> Pcg64 {
        Pcg64::seed_from_u64(self.seed(name))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_distinct_and_reproducible() {
        let s = Seeds::new(0);
        assert_ne!(s.seed("env"), s.seed("eval"));
        assert_ne!(Seeds::new(0).seed("env"), Seeds::new(1).seed("env"));
        assert_eq!(s.seed("env"), Seeds::new(0).seed("env"));
        let a: Vec<u64> = (0..4).map(|_| s.rng("planner").random()).collect();
        let mut r = s.rng("planner");
        let b: Vec<u64> = (0..4).map(|_| r.random()).collect();
        assert_ne!(a[0], a[1].wrapping_add(1), "sanity");
        assert_eq!(a[0], b[0]);
        assert_ne!(b[0], b[1]);
    }
}
