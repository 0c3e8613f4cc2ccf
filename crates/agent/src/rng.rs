//! Named, seeded random streams.
//!
//! Every random number a run draws comes from a stream derived from the run seed and a stream
//! name ("agent/init", "agent/sgld-noise", "env/train", ...). Burn's process-global generator
//! is never used, so runs sharing a process (several seeds in one batched network) stay
//! independent, and a lane of a batch draws exactly what the same seed draws alone.
//!
//! The generator is xoshiro256++: Langevin noise draws one normal per parameter per gradient
//! step, so generator speed shows in the training loop (ChaCha8 cost 8% of a step).

use rand::SeedableRng;
use rand_xoshiro::SplitMix64;
pub use rand_xoshiro::Xoshiro256PlusPlus as StreamRng;

/// A stream's id: the stable hash of its name, so ids do not change between builds or
/// platforms.
fn stream_id(name: &str) -> u64 {
    real_results::stable::fnv1a(name.bytes())
}

/// The stream `name` of the run with seed `seed`: the seed is scrambled by SplitMix64, mixed
/// with the name's hash, and expanded into the 256-bit state by SplitMix64 again.
pub fn stream(seed: u64, name: &str) -> StreamRng {
    let scrambled = rand::Rng::next_u64(&mut SplitMix64::seed_from_u64(seed));
    StreamRng::seed_from_u64(scrambled ^ stream_id(name))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: u64 = stream(7, "noise").random();
        let b: u64 = stream(7, "noise").random();
        let c: u64 = stream(7, "init").random();
        let d: u64 = stream(8, "noise").random();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }
}
