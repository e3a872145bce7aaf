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
}
