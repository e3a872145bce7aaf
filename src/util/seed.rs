//! Seeds derived from stable identifiers, never from thread timing or order: the same
//! (dataset seed, source, frame id, task, sample) always gives the same random stream.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// FNV-1a over the parts (each followed by a 0xff separator), then a splitmix64 finaliser.
pub fn derive(dataset_seed: u64, parts: &[&[u8]]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ dataset_seed.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    for part in parts {
        for &b in part.iter().chain(std::iter::once(&0xffu8)) {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    splitmix(h)
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A counter-based stream of 64-bit values: value k is `splitmix(base + k * 0x9e37...)`
/// with `base = derive(seed, parts)` (splitmix64's own sequence). The training loader draws
/// with it because it is a few lines in any language: `tools/store_dataset.py` reproduces
/// it with numpy, so a PyTorch loader draws exactly what the Rust loader draws.
#[derive(Clone, Debug)]
pub struct Stream {
    base: u64,
    next: u64,
}

impl Stream {
    pub fn new(dataset_seed: u64, parts: &[&[u8]]) -> Self {
        Self { base: derive(dataset_seed, parts), next: 0 }
    }

    /// Value k of the stream, whatever has been drawn.
    pub fn at(&self, k: u64) -> u64 {
        splitmix(self.base.wrapping_add(k.wrapping_mul(0x9e37_79b9_7f4a_7c15)))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.next += 1;
        self.at(self.next - 1)
    }

    /// A uniform draw from [0, 1): the top 53 bits.
    pub fn next_unit(&mut self) -> f64 {
        unit(self.next_u64())
    }

    /// A uniform index in 0..n (n > 0), as floor(unit * n).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_unit() * n as f64) as usize).min(n - 1)
    }
}

/// The top 53 bits of a value as a uniform draw from [0, 1).
pub fn unit(v: u64) -> f64 {
    (v >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A portable RNG (ChaCha8: identical streams across platforms and rand versions).
pub fn rng(dataset_seed: u64, parts: &[&[u8]]) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive(dataset_seed, parts))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_depend_on_every_part_and_on_boundaries() {
        let a = derive(1, &[b"taskonomy", b"x/point_1", b"shift", b"0"]);
        assert_eq!(a, derive(1, &[b"taskonomy", b"x/point_1", b"shift", b"0"]));
        assert_ne!(a, derive(2, &[b"taskonomy", b"x/point_1", b"shift", b"0"]));
        assert_ne!(a, derive(1, &[b"taskonomy", b"x/point_1", b"focal", b"0"]));
        assert_ne!(derive(0, &[b"ab", b"c"]), derive(0, &[b"a", b"bc"]));
    }

    #[test]
    fn streams_are_splitmix64_sequences() {
        // splitmix64 seeded with 1234567 (its reference implementation's first outputs).
        let mut s = Stream { base: 1234567, next: 0 };
        assert_eq!([s.next_u64(), s.next_u64(), s.next_u64()], [6457827717110365317, 3203168211198807973, 9817491932198370423]);
        assert_eq!(s.at(1), 3203168211198807973);
        let mut s = Stream::new(7, &[b"x"]);
        let u: Vec<f64> = (0..1000).map(|_| s.next_unit()).collect();
        assert!(u.iter().all(|&v| (0.0..1.0).contains(&v)));
        let mean = u.iter().sum::<f64>() / 1000.0;
        assert!((mean - 0.5).abs() < 0.03, "{mean}");
        assert!((0..1000).all(|_| s.below(3) < 3));
    }
}
