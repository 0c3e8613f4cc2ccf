//! The Langevin noise: `w += scale * xi` for every parameter, each `xi` one
//! `rand_distr::StandardNormal` sample (its f64 ziggurat, then `as f32`) from the lane's own
//! xoshiro256++ stream, bit for bit as rand_distr draws it.
//!
//! Why not just call rand_distr in the loop: its sampler inlines the ziggurat's fast path
//! together with calls on its rare slow path (`exp`, `ln`), and around those calls LLVM kept
//! the loop's pointer, the scale and each normal on the stack; the loop then ran at the speed
//! of those store-to-load round trips. Here the fast path (about 99% of draws: one `u64`, a table look-up, a multiply
//! and a compare) is ours and the slow path is one out-of-line call: a candidate the fast path
//! does not accept is finished by rand_distr's own sampler on an adapter that first replays
//! the `u64` already drawn. rand_distr then redoes the fast-path test and runs its own slow
//! path, so the rare cases are rand_distr's by construction; each stream consumes the same
//! `u64`s in the same order, and every normal is the same f64 converted the same way. The
//! normals of a chunk are drawn first and added after, two f32 roundings, never a fused
//! multiply-add.
//!
//! The fast path needs rand_distr's strip table `X`, which is private to it. It is read back
//! once through the public sampler ([`Ziggurat::recover`]) and then checked by drawing normals
//! both ways; if anything disagrees, every draw goes through rand_distr.
//!
//! Drawing takes about six cycles a normal, a fifth of a ten-seed Adam LMCDQN run (perf).
//! Four lanes at once in AVX2 registers (the generators side by side, the fast path on four
//! candidates with gathered table entries) cut the function's share of the profile from 22%
//! to 17% but not the run's time (pinned, alternating: 5.82 against 5.83 s), so it is not
//! here.

use std::convert::Infallible;
use std::sync::OnceLock;

use rand::{Rng, SeedableRng, TryRng};
use rand_distr::{Distribution, StandardNormal};

use crate::rng::StreamRng;

/// Adds `scale * xi` to every element of `w`, `xi` standard normal, lane-major: lane `k`
/// perturbs the `k`-th `w.len() / streams.len()` block from `streams[k]`, so a lane draws the
/// same numbers whatever else shares the stack.
pub(super) fn add_scaled_normals(streams: &mut [StreamRng], w: &mut [f32], scale: f32) {
    match Ziggurat::verified() {
        Some(table) => add_with(streams, w, scale, |rng, xi| table.fill(rng, xi)),
        None => add_with(streams, w, scale, fill_with_rand_distr),
    }
}

/// [`add_scaled_normals`] with the normals of each chunk drawn by `fill`.
#[inline(always)]
fn add_with(
    streams: &mut [StreamRng],
    w: &mut [f32],
    scale: f32,
    mut fill: impl FnMut(&mut StreamRng, &mut [f32]),
) {
    let per_lane = w.len() / streams.len();
    assert_eq!(
        per_lane * streams.len(),
        w.len(),
        "parameters have a lane dimension"
    );
    let mut xi = [0.0f32; 256];
    for (block, stream) in w.chunks_exact_mut(per_lane).zip(streams.iter_mut()) {
        let mut rng = stream.clone();
        for chunk in block.chunks_mut(xi.len()) {
            let xi = &mut xi[..chunk.len()];
            fill(&mut rng, xi);
            for (wi, &x) in chunk.iter_mut().zip(xi.iter()) {
                *wi += scale * x;
            }
        }
        *stream = rng;
    }
}

/// One normal at a time through rand_distr: the definition [`Ziggurat::fill`] reproduces.
fn fill_with_rand_distr(rng: &mut StreamRng, out: &mut [f32]) {
    for x in out {
        *x = StandardNormal.sample(rng);
    }
}

/// A generator that yields `prefix` first and then continues from `rest`, counting the `u64`s
/// it handed out: the replay of a stream's already drawn bits, and the crafted inputs of
/// [`Ziggurat::recover`].
struct Prefixed<'a> {
    prefix: &'a [u64],
    rest: &'a mut StreamRng,
    drawn: usize,
}

impl<'a> Prefixed<'a> {
    fn new(prefix: &'a [u64], rest: &'a mut StreamRng) -> Self {
        Self {
            prefix,
            rest,
            drawn: 0,
        }
    }
}

impl TryRng for Prefixed<'_> {
    type Error = Infallible;

    /// The upper half of a `u64`, as xoshiro256++ itself forms its `u32`s.
    fn try_next_u32(&mut self) -> Result<u32, Infallible> {
        Ok((self.try_next_u64()? >> 32) as u32)
    }

    fn try_next_u64(&mut self) -> Result<u64, Infallible> {
        let bits = match self.prefix.split_first() {
            Some((&first, others)) => {
                self.prefix = others;
                first
            }
            None => self.rest.next_u64(),
        };
        self.drawn += 1;
        Ok(bits)
    }

    fn try_fill_bytes(&mut self, dest: &mut [u8]) -> Result<(), Infallible> {
        rand::rand_core::utils::fill_bytes_via_next_word(dest, || self.try_next_u64())
    }
}

/// The normal whose first `u64`, `bits`, the fast path did not accept, drawn by rand_distr.
#[cold]
#[inline(never)]
fn finish_with_rand_distr(rng: &mut StreamRng, bits: u64) -> f32 {
    StandardNormal.sample(&mut Prefixed::new(&[bits], rng))
}

/// The ziggurat's fast path, as rand_distr 0.6 runs it for `StandardNormal` (`symmetric`):
/// `bits = next_u64()`, strip `i = bits & 0xff`, `u = f64(2^1 exponent, bits >> 12) - 3` in
/// [-1, 1), candidate `x = u * X[i]`, accepted when `|x| < X[i + 1]`.
#[derive(Debug)]
struct Ziggurat {
    /// `X[i]`, the strips' widths (`X[0]` the base strip's virtual width).
    width: [f64; 256],
    /// `X[i + 1]`, the bound under which strip `i`'s candidate is accepted at once. Strip 255's
    /// bound is 0, which accepts nothing: rand_distr's `X[256]` is 0, and whatever it were, a
    /// candidate sent on to rand_distr's own sampler comes out exactly as rand_distr draws it;
    /// only a false acceptance could change a number.
    bound: [f64; 256],
}

/// The mantissa bits (`bits >> 12`) that make rand_distr's `u` exactly 1/2:
/// `2 (1 + m / 2^52) - 3 = 1/2` for `m = 2^51 + 2^50`.
const HALF_MANTISSA: u64 = (1 << 51) | (1 << 50);

impl Ziggurat {
    /// The table, recovered and verified at first use; `None` if recovery or the check failed.
    fn verified() -> Option<&'static Self> {
        static TABLE: OnceLock<Option<Ziggurat>> = OnceLock::new();
        TABLE
            .get_or_init(|| Self::recover().filter(Self::agrees_with_rand_distr))
            .as_ref()
    }

    /// rand_distr's `X[0..256]`, read back through its public sampler. The table is private to
    /// rand_distr and copying its literals would be a second source for the same numbers; this
    /// reads the very values the sampler multiplies by.
    ///
    /// For strip `i` the first `u64` is `i | HALF_MANTISSA << 12`, so the candidate is
    /// `x = X[i] / 2`, exact. Either the fast path accepts it (one `u64` drawn), or, for
    /// `i != 0`, the slow path draws one uniform `U` and accepts when
    /// `F[i+1] + (F[i] - F[i+1]) U < pdf(x)`; the second `u64` is `u64::MAX`, which makes `U`
    /// `1 - 2^-53`, so the left side is about `F[i] = pdf(X[i]) < pdf(X[i] / 2)` and it accepts
    /// (two drawn). Strip 255 always takes that route (`X[256] = 0`). Any other route (`i = 0`
    /// rejected: the tail draws more) means the assumptions are wrong, and the recovery gives
    /// up. After the crafted values a real stream follows, so the sampler ends whatever it
    /// does: a constant generator could make it loop for ever.
    fn recover() -> Option<Self> {
        let mut width = [0.0; 256];
        let mut rest = crate::rng::stream(0, "optim/ziggurat-recovery");
        for (i, w) in width.iter_mut().enumerate() {
            let crafted = [i as u64 | HALF_MANTISSA << 12, u64::MAX];
            let mut rng = Prefixed::new(&crafted, &mut rest);
            let x: f64 = StandardNormal.sample(&mut rng);
            if rng.drawn > 2 || !(x.is_finite() && x > 0.0) {
                return None;
            }
            *w = 2.0 * x;
        }
        // The widths shrink from the base strip up to the peak.
        if width.windows(2).any(|pair| pair[1] >= pair[0]) {
            return None;
        }
        let mut bound = [0.0; 256];
        bound[..255].copy_from_slice(&width[1..]);
        Some(Self { width, bound })
    }

    /// Draws normals both ways from fixed streams, long enough that every kind of draw occurs
    /// (rejections, the slow path, the base strip's tail), and compares every bit.
    fn agrees_with_rand_distr(&self) -> bool {
        let fresh = || crate::rng::stream(0, "optim/ziggurat-check");
        let (mut ours, mut theirs) = (fresh(), fresh());
        let mut drawn_ours = vec![0.0f32; 20_000];
        let mut drawn_theirs = drawn_ours.clone();
        self.fill(&mut ours, &mut drawn_ours);
        fill_with_rand_distr(&mut theirs, &mut drawn_theirs);
        let same_bits = drawn_ours
            .iter()
            .zip(&drawn_theirs)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        same_bits && ours == theirs
    }

    /// Fills `out` with normals from `rng`, as [`fill_with_rand_distr`] does. The generator
    /// steps on a copy of its state words in locals, so that they stay in registers; only a
    /// rejected candidate turns them back into a [`StreamRng`] for rand_distr.
    #[inline(always)]
    fn fill(&self, rng: &mut StreamRng, out: &mut [f32]) {
        let mut words = state_words(rng);
        for x in out {
            let bits = next_u64(&mut words);
            let strip = (bits & 0xff) as usize;
            let u = f64::from_bits((bits >> 12) | 0x4000_0000_0000_0000) - 3.0;
            let candidate = u * self.width[strip];
            *x = if candidate.abs() < self.bound[strip] {
                candidate as f32
            } else {
                let mut stream = from_words(words);
                let normal = finish_with_rand_distr(&mut stream, bits);
                words = state_words(&stream);
                normal
            };
        }
        *rng = from_words(words);
    }
}

/// The four state words of a xoshiro256++ generator.
fn state_words(rng: &StreamRng) -> [u64; 4] {
    let bytes = rng.state();
    std::array::from_fn(|k| u64::from_le_bytes(bytes[8 * k..8 * k + 8].try_into().unwrap()))
}

/// The generator whose state words are `words` (`state` and `from_seed` are inverses for
/// every reachable, hence nonzero, state).
fn from_words(words: [u64; 4]) -> StreamRng {
    let mut seed = [0u8; 32];
    for (chunk, word) in seed.chunks_exact_mut(8).zip(words) {
        chunk.copy_from_slice(&word.to_le_bytes());
    }
    StreamRng::from_seed(seed)
}

/// xoshiro256++'s next output and step, on its state words (the published algorithm; the
/// check against rand_xoshiro's stream states keeps it honest).
#[inline(always)]
fn next_u64(s: &mut [u64; 4]) -> u64 {
    let out = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
    let t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = s[3].rotate_left(45);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;

    /// How the draws of a run went: candidates the fast path rejected, rejections in the base
    /// strip (rand_distr's tail sampler), draws from the top strip (whose fast path accepts
    /// nothing) and slow paths that rejected again.
    #[derive(Debug, Default)]
    struct Kinds {
        rejected: usize,
        tail: usize,
        top_strip: usize,
        rejected_twice: usize,
    }

    fn count_kinds(rng: &mut StreamRng, normals: usize, kinds: &mut Kinds) {
        for _ in 0..normals {
            let strip = rng.clone().next_u64() & 0xff;
            let mut counted = Prefixed::new(&[], rng);
            let _: f64 = StandardNormal.sample(&mut counted);
            kinds.top_strip += usize::from(strip == 255);
            if counted.drawn > 1 {
                kinds.rejected += 1;
                kinds.tail += usize::from(strip == 0);
                kinds.rejected_twice += usize::from(strip != 0 && counted.drawn > 2);
            }
        }
    }

    /// One to ten lanes, many seeds, two calls in a row (the streams carry over), blocks
    /// longer than a chunk: the same f32 bits and the same stream states as rand_distr one
    /// normal at a time, with every kind of draw occurring.
    #[test]
    fn the_fast_path_draws_what_rand_distr_draws() {
        assert!(Ziggurat::verified().is_some(), "the table is recovered");
        let per_lane = 1500;
        let mut kinds = Kinds::default();
        for seed in 0..4u64 {
            for lanes in 1..=10u64 {
                let fresh = || -> Vec<StreamRng> {
                    (0..lanes)
                        .map(|k| stream(100 * seed + k, "agent/sgld-noise"))
                        .collect()
                };
                let (mut theirs, mut ours, mut counted) = (fresh(), fresh(), fresh());
                let w0: Vec<f32> = (0..lanes as usize * per_lane)
                    .map(|i| (i as f32 * 0.37).sin())
                    .collect();
                let (mut w_theirs, mut w_ours) = (w0.clone(), w0);
                for scale in [0.01, 0.3] {
                    for (block, rng) in w_theirs.chunks_exact_mut(per_lane).zip(&mut theirs) {
                        for wi in block {
                            let xi: f32 = StandardNormal.sample(rng);
                            *wi += scale * xi;
                        }
                    }
                    add_scaled_normals(&mut ours, &mut w_ours, scale);
                    for rng in &mut counted {
                        count_kinds(rng, per_lane, &mut kinds);
                    }
                }
                for (i, (a, b)) in w_theirs.iter().zip(&w_ours).enumerate() {
                    assert_eq!(
                        a.to_bits(),
                        b.to_bits(),
                        "seed {seed}, {lanes} lanes, element {i}"
                    );
                }
                assert!(
                    theirs == ours,
                    "seed {seed}, {lanes} lanes: stream states differ"
                );
                assert!(
                    counted == ours,
                    "the counting walk drew what the others drew"
                );
            }
        }
        assert!(
            kinds.rejected > 0 && kinds.tail > 0 && kinds.top_strip > 0 && kinds.rejected_twice > 0,
            "every kind of draw occurred: {kinds:?}"
        );
    }

    /// The recovered table has rand_distr's shape: widths shrinking from the base strip's
    /// virtual width (beyond the tail's start, `X[1]` about 3.65) to the top strip.
    #[test]
    fn the_recovered_table_has_the_ziggurat_shape() {
        let table = Ziggurat::recover().expect("recovered");
        assert!((3.6..3.7).contains(&table.width[1]), "{}", table.width[1]);
        assert!(table.width[0] > table.width[1]);
        assert!(table.width[255] > 0.0 && table.bound[255] == 0.0);
        assert_eq!(table.bound[..255], table.width[1..]);
    }

    /// A table that accepted one candidate too many would change numbers: the check catches
    /// it (here, strip 255 made to accept everything).
    #[test]
    fn the_check_rejects_a_wrong_table() {
        let mut table = Ziggurat::recover().expect("recovered");
        table.bound[255] = f64::INFINITY;
        assert!(!table.agrees_with_rand_distr());
    }
}
