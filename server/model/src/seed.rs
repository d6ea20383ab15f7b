//! Seeds and random generators. Every episode owns its generator (docs/model.md Sec. 11); nothing in the
//! model touches a global or thread-local one.

use rand::{RngCore, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// The random generator an episode owns: small, fast, serializable, and stable across
/// platforms and releases of `rand_pcg`'s 0.9 line.
pub type EpisodeRng = Pcg64Mcg;

/// A generator from a 64-bit seed.
pub fn rng_from_seed(seed: u64) -> EpisodeRng {
    Pcg64Mcg::seed_from_u64(seed)
}

/// The draws one operation of the model (a spawn, one radar pass, one measurement) may take from
/// the episode's generator; past it the operation draws from a SplitMix64 stream instead, so
/// that it ends whatever the generator's state. A genuine generator needs a
/// few draws per operation (a spawn at most 6 per try, [`crate::SPAWN_TRIES`] tries); only a
/// degenerate one, which restore refuses, could keep a rejection loop inside `rand_distr`
/// (the ziggurat's tail loop, for one) drawing this long.
pub const DRAW_BUDGET: u32 = 1 << 20;

/// The episode's generator, read through a budget of draws. Within [`DRAW_BUDGET`] draws it is
/// the generator itself, draw for draw (so valid episodes are bit-identical with and without
/// it); past the budget the draws come from a SplitMix64 stream instead, so that every
/// rejection loop of `rand`/`rand_distr` that the model runs ends, whatever the state of the
/// generator it was given.
#[derive(Debug)]
pub(crate) struct Budgeted<'a> {
    rng: &'a mut EpisodeRng,
    left: u32,
    escape: u64,
}

impl<'a> Budgeted<'a> {
    /// `rng` with a fresh budget of [`DRAW_BUDGET`] draws.
    pub(crate) fn new(rng: &'a mut EpisodeRng) -> Budgeted<'a> {
        Budgeted {
            rng,
            left: DRAW_BUDGET,
            escape: 0,
        }
    }
}

impl RngCore for Budgeted<'_> {
    // `Pcg64Mcg` derives its u32 from its u64 and fills bytes from its u64s: the same here.
    fn next_u32(&mut self) -> u32 {
        self.next_u64() as u32
    }

    fn next_u64(&mut self) -> u64 {
        if self.left > 0 {
            self.left -= 1;
            self.rng.next_u64()
        } else {
            self.escape = self.escape.wrapping_add(1);
            splitmix64(self.escape)
        }
    }

    fn fill_bytes(&mut self, dst: &mut [u8]) {
        rand::rand_core::impls::fill_bytes_via_next(self, dst)
    }
}

/// The serialized form of `Pcg64Mcg` (`rand_pcg`'s `Mcg128Xsl64 { state: u128 }`), which
/// keeps its state private.
#[derive(Serialize, Deserialize)]
struct McgState {
    state: u128,
}

/// The 128-bit state of a generator, read through its serialized form.
pub(crate) fn generator_state(rng: &EpisodeRng) -> Option<u128> {
    let bytes = postcard::to_stdvec(rng).ok()?;
    postcard::from_bytes::<McgState>(&bytes)
        .ok()
        .map(|s| s.state)
}

/// Whether `state` is one a `Pcg64Mcg` can be in. Its constructor sets the low bit, and a
/// multiplicative generator keeps it, so every state reachable by seeding is odd. An even
/// state is degenerate: the zero state outputs 0 forever (the ziggurat of `rand_distr`'s normal
/// distribution then loops forever in its tail case), and a state 2^k·m keeps its k trailing
/// zeros, shortening the period to 2^(126−k) (2^127 is a fixed point).
pub fn generator_state_is_valid(state: u128) -> bool {
    state & 1 == 1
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

    /// The mirror of the generator's serialized form matches `rand_pcg`'s layout, and every
    /// seeded state is odd.
    #[test]
    fn generator_state_reads_the_real_layout() {
        for seed in [0, 1, 2, 42, u64::MAX] {
            let rng = rng_from_seed(seed);
            let state = generator_state(&rng).unwrap();
            assert!(generator_state_is_valid(state), "seed {seed}: {state:#x}");
            let bytes = postcard::to_stdvec(&McgState { state }).unwrap();
            assert_eq!(postcard::from_bytes::<EpisodeRng>(&bytes).unwrap(), rng);
            assert_eq!(Pcg64Mcg::new(state), rng);
        }
        assert!(!generator_state_is_valid(0));
        assert!(!generator_state_is_valid(1 << 127));
    }

    /// Within the budget the wrapper is the generator; past it a degenerate generator no longer
    /// feeds the draws.
    #[test]
    fn budgeted_draws_are_the_generators_then_escape() {
        let mut a = rng_from_seed(9);
        let mut b = rng_from_seed(9);
        let mut budgeted = Budgeted::new(&mut b);
        for _ in 0..1000 {
            assert_eq!(budgeted.next_u64(), a.next_u64());
        }
        let mut bytes = [0u8; 13];
        budgeted.fill_bytes(&mut bytes);
        let mut want = [0u8; 13];
        a.fill_bytes(&mut want);
        assert_eq!(bytes, want);
        assert_eq!(budgeted.next_u32(), a.next_u32());

        let bytes = postcard::to_stdvec(&McgState { state: 0 }).unwrap();
        let mut stuck: EpisodeRng = postcard::from_bytes(&bytes).unwrap();
        assert_eq!(stuck.next_u64(), 0, "the zero state is stuck");
        let mut budgeted = Budgeted::new(&mut stuck);
        budgeted.left = 2;
        assert_eq!((budgeted.next_u64(), budgeted.next_u64()), (0, 0));
        assert_ne!(budgeted.next_u64(), budgeted.next_u64());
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
