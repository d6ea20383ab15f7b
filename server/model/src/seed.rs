//! Seeds and random generators. Every episode owns its generator (docs/model.md Sec. 11); nothing in the
//! model touches a global or thread-local one.

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

/// The random generator an episode owns: small, fast, serializable, and stable across
/// platforms and releases of `rand_pcg`'s 0.9 line.
pub type EpisodeRng = Pcg64Mcg;

/// A generator from a 64-bit seed.
pub fn rng_from_seed(seed: u64) -> EpisodeRng {
    Pcg64Mcg::seed_from_u64(seed)
}

/// SplitMix64's finalizer: a bijective scramble of 64 bits.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of item `index` of a stream of seeds derived from `base` (episode i of a run,
/// the policy of episode i, …). Distinct (base, index) pairs give unrelated seeds.
pub fn derive_seed(base: u64, index: u64) -> u64 {
    splitmix64(splitmix64(base) ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_reference_value() {
        // First output of SplitMix64 seeded with 0 (Vigna's reference implementation).
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
    }

    #[test]
    fn derived_seeds_differ() {
        let a: Vec<u64> = (0..100).map(|i| derive_seed(42, i)).collect();
        let mut b = a.clone();
        b.sort_unstable();
        b.dedup();
        assert_eq!(a.len(), b.len());
        assert_ne!(derive_seed(1, 0), derive_seed(2, 0));
    }
}
