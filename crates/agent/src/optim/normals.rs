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
//! Where the CPU has AVX-512, groups of three to eight lanes run side by side in 512-bit
//! registers (`eight_lanes`): the fast path on eight candidates with gathered table entries,
//! a rejected lane finished by rand_distr on the spot. Every lane draws one normal per
//! iteration, so the lanes stay in lockstep and each stream is consumed as one lane alone
//! consumes it. (Measurements, and a four-lane AVX2 version that did not pay:
//! `docs/experiment-log.md`.)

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
        Some(table) => table.add_scaled_normals(streams, w, scale),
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
    /// (rejections, the slow path, the base strip's tail), one lane and five side by side (the
    /// vector path where there is one), and compares every bit.
    fn agrees_with_rand_distr(&self) -> bool {
        [1, 5].into_iter().all(|lanes| {
            let fresh = || -> Vec<StreamRng> {
                (0..lanes)
                    .map(|k| crate::rng::stream(k, "optim/ziggurat-check"))
                    .collect()
            };
            let (mut ours, mut theirs) = (fresh(), fresh());
            let mut w_ours = vec![0.0f32; lanes as usize * 20_000];
            let mut w_theirs = w_ours.clone();
            self.add_scaled_normals(&mut ours, &mut w_ours, 1.0);
            add_with(&mut theirs, &mut w_theirs, 1.0, fill_with_rand_distr);
            let same_bits = w_ours
                .iter()
                .zip(&w_theirs)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            same_bits && ours == theirs
        })
    }

    /// [`add_scaled_normals`] with this table: eight lanes at a time in AVX-512 registers
    /// where the CPU has them, one lane at a time otherwise (and for a group of one).
    fn add_scaled_normals(&self, streams: &mut [StreamRng], w: &mut [f32], scale: f32) {
        #[cfg(target_arch = "x86_64")]
        if streams.len() > 1
            && !real_results::stable::portable_kernels()
            && std::is_x86_feature_detected!("avx512f")
        {
            let per_lane = w.len() / streams.len();
            assert_eq!(
                per_lane * streams.len(),
                w.len(),
                "parameters have a lane dimension"
            );
            for (group, block) in streams
                .chunks_mut(eight_lanes::LANES)
                .zip(w.chunks_mut(eight_lanes::LANES * per_lane.max(1)))
            {
                if group.len() < 3 {
                    add_with(group, block, scale, |rng, xi| self.fill(rng, xi));
                } else {
                    // SAFETY: AVX-512F was just detected; `block` holds `group.len()` lanes
                    // of `per_lane`.
                    unsafe { eight_lanes::add_scaled_normals(self, group, block, per_lane, scale) };
                }
            }
            return;
        }
        add_with(streams, w, scale, |rng, xi| self.fill(rng, xi));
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

/// Up to eight lanes' normals side by side, lane `k` of every register one stream: its
/// generator's state words, its candidate, its strip's width and bound.
///
/// Why: one lane at a time, a normal is some 25 scalar instructions (the generator's step,
/// the candidate, two look-ups, the test), about six cycles. In 512-bit registers the same
/// instructions serve eight streams. Lanes stay in lockstep because every draw yields one
/// normal: a lane whose candidate the fast path rejects is finished on the spot by
/// rand_distr (as [`Ziggurat::fill`] does), its state words taken out of the registers and
/// put back. A group of fewer than eight lanes fills the other register lanes with a copy of
/// its last stream, whose draws are never used.
#[cfg(target_arch = "x86_64")]
mod eight_lanes {
    use std::arch::x86_64::*;

    use super::{Ziggurat, finish_with_rand_distr, from_words, state_words};
    use crate::rng::StreamRng;

    /// Streams in a register.
    pub(super) const LANES: usize = 8;

    /// Adds `scale * xi` to the `streams.len()` (up to 8) blocks of `per_lane` in `w`, block `k`
    /// from `streams[k]`, each normal as [`Ziggurat::fill`] draws it.
    ///
    /// SAFETY: the CPU has AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn add_scaled_normals(
        table: &Ziggurat,
        streams: &mut [StreamRng],
        w: &mut [f32],
        per_lane: usize,
        scale: f32,
    ) {
        let lanes = streams.len();
        assert!((1..=LANES).contains(&lanes) && w.len() == lanes * per_lane);
        let mut words = [[0u64; LANES]; 4];
        for slot in 0..LANES {
            let stream = &streams[slot.min(lanes - 1)];
            for (word, value) in words.iter_mut().zip(state_words(stream)) {
                word[slot] = value;
            }
        }
        let used = (u16::MAX >> (16 - lanes)) as __mmask8;
        // SAFETY (whole body): AVX-512F is available; every load and store below is of a
        // local array of the register's size or of eight weights of a bounds-checked
        // subslice, and the gathers' indices are `bits & 0xff`, inside the 256-entry tables.
        unsafe {
            let mut s = words.map(|word| _mm512_loadu_epi64(word.as_ptr().cast()));
            // staged[r][k]: lane k's r-th normal of the current run of up to eight.
            let mut staged = [[0.0f32; LANES]; LANES];
            let mut done = 0;
            while done < per_lane {
                let count = (per_lane - done).min(LANES);
                let mut drawn = 0;
                while let Some((at, bits, rejected)) =
                    draw_until_rejected(table, &mut s, &mut staged[drawn..count], used)
                {
                    s = finish_rejected(s, bits, rejected, &mut staged[drawn + at]);
                    drawn += at + 1;
                }
                if count == LANES {
                    // Eight normals of every lane: a transpose makes each lane's a register.
                    let columns = transpose(staged.map(|row| _mm256_loadu_ps(row.as_ptr())));
                    let scale = _mm256_set1_ps(scale);
                    for (block, column) in w.chunks_exact_mut(per_lane).zip(columns) {
                        let at = block[done..done + LANES].as_mut_ptr();
                        let noise = _mm256_mul_ps(scale, column);
                        _mm256_storeu_ps(at, _mm256_add_ps(_mm256_loadu_ps(at), noise));
                    }
                } else {
                    for (k, block) in w.chunks_exact_mut(per_lane).enumerate() {
                        for (wi, row) in block[done..done + count].iter_mut().zip(&staged) {
                            *wi += scale * row[k];
                        }
                    }
                }
                done += count;
            }
            for (word, register) in words.iter_mut().zip(s) {
                _mm512_storeu_epi64(word.as_mut_ptr().cast(), register);
            }
        }
        for (slot, stream) in streams.iter_mut().enumerate() {
            *stream = from_words(words.map(|word| word[slot]));
        }
    }

    /// Draws a normal per lane into each of `rows` in turn, until a lane's candidate is
    /// rejected: then returns that row's index, its `u64`s and the rejected lanes (among
    /// `used`), the row holding the accepted lanes' normals.
    ///
    /// No call inside, so the generators stay in registers; the caller finishes a rejection
    /// and calls again.
    ///
    /// SAFETY: the CPU has AVX-512F.
    #[inline(always)]
    unsafe fn draw_until_rejected(
        table: &Ziggurat,
        s: &mut [__m512i; 4],
        rows: &mut [[f32; LANES]],
        used: __mmask8,
    ) -> Option<(usize, __m512i, __mmask8)> {
        // SAFETY: register arithmetic, stores into `rows`, and gathers at `bits & 0xff`,
        // inside the 256-entry tables.
        unsafe {
            for (at, row) in rows.iter_mut().enumerate() {
                let bits = next_u64(s);
                let strip = _mm512_and_si512(bits, _mm512_set1_epi64(0xff));
                let mantissa = _mm512_or_si512(
                    _mm512_srli_epi64::<12>(bits),
                    _mm512_set1_epi64(0x4000_0000_0000_0000),
                );
                let u = _mm512_sub_pd(_mm512_castsi512_pd(mantissa), _mm512_set1_pd(3.0));
                let width = _mm512_i64gather_pd::<8>(strip, table.width.as_ptr());
                let bound = _mm512_i64gather_pd::<8>(strip, table.bound.as_ptr());
                let candidate = _mm512_mul_pd(u, width);
                let accepted = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(_mm512_abs_pd(candidate), bound);
                _mm256_storeu_ps(row.as_mut_ptr(), _mm512_cvtpd_ps(candidate));
                let rejected = !accepted & used;
                if rejected != 0 {
                    return Some((at, bits, rejected));
                }
            }
            None
        }
    }

    /// Finishes the normals of the `rejected` lanes with rand_distr (see
    /// [`finish_with_rand_distr`]), from their state words in `s` and their first `u64`s in
    /// `bits`; writes them to `row` and the streams' new states back into `s`.
    ///
    /// SAFETY: the CPU has AVX-512F.
    #[cold]
    #[inline(never)]
    #[target_feature(enable = "avx512f")]
    unsafe fn finish_rejected(
        s: [__m512i; 4],
        bits: __m512i,
        rejected: __mmask8,
        row: &mut [f32; LANES],
    ) -> [__m512i; 4] {
        let mut words = [[0u64; LANES]; 4];
        let mut drawn = [0u64; LANES];
        // SAFETY: local arrays of the register's size.
        unsafe {
            for (word, register) in words.iter_mut().zip(s.iter()) {
                _mm512_storeu_epi64(word.as_mut_ptr().cast(), *register);
            }
            _mm512_storeu_epi64(drawn.as_mut_ptr().cast(), bits);
        }
        let mut s = s;
        for slot in (0..LANES).filter(|slot| rejected & (1 << slot) != 0) {
            let mut stream = from_words(words.map(|word| word[slot]));
            row[slot] = finish_with_rand_distr(&mut stream, drawn[slot]);
            // Put back in the registers, not through memory: a vector load of words just
            // stored one by one would wait for the stores to retire.
            for (register, value) in s.iter_mut().zip(state_words(&stream)) {
                *register = _mm512_mask_set1_epi64(*register, 1 << slot, value as i64);
            }
        }
        s
    }

    /// The 8 x 8 transpose of `rows`: element `k` of result `r` is element `r` of row `k`.
    ///
    /// SAFETY: the CPU has AVX-512F (and so AVX).
    #[inline(always)]
    unsafe fn transpose(rows: [__m256; 8]) -> [__m256; 8] {
        // SAFETY: register shuffles only.
        unsafe {
            let [r0, r1, r2, r3, r4, r5, r6, r7] = rows;
            // Pairs of rows interleaved, then pairs of pairs: each 128-bit half then holds
            // four consecutive elements of one column.
            let (t0, t1) = (_mm256_unpacklo_ps(r0, r1), _mm256_unpackhi_ps(r0, r1));
            let (t2, t3) = (_mm256_unpacklo_ps(r2, r3), _mm256_unpackhi_ps(r2, r3));
            let (t4, t5) = (_mm256_unpacklo_ps(r4, r5), _mm256_unpackhi_ps(r4, r5));
            let (t6, t7) = (_mm256_unpacklo_ps(r6, r7), _mm256_unpackhi_ps(r6, r7));
            let q0 = _mm256_shuffle_ps::<0x44>(t0, t2);
            let q1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
            let q2 = _mm256_shuffle_ps::<0x44>(t1, t3);
            let q3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
            let q4 = _mm256_shuffle_ps::<0x44>(t4, t6);
            let q5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
            let q6 = _mm256_shuffle_ps::<0x44>(t5, t7);
            let q7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
            [
                _mm256_permute2f128_ps::<0x20>(q0, q4),
                _mm256_permute2f128_ps::<0x20>(q1, q5),
                _mm256_permute2f128_ps::<0x20>(q2, q6),
                _mm256_permute2f128_ps::<0x20>(q3, q7),
                _mm256_permute2f128_ps::<0x31>(q0, q4),
                _mm256_permute2f128_ps::<0x31>(q1, q5),
                _mm256_permute2f128_ps::<0x31>(q2, q6),
                _mm256_permute2f128_ps::<0x31>(q3, q7),
            ]
        }
    }

    /// [`super::next_u64`] on eight generators at once.
    ///
    /// SAFETY: the CPU has AVX-512F.
    #[inline(always)]
    unsafe fn next_u64(s: &mut [__m512i; 4]) -> __m512i {
        // SAFETY: register arithmetic only.
        unsafe {
            let out = _mm512_add_epi64(_mm512_rol_epi64::<23>(_mm512_add_epi64(s[0], s[3])), s[0]);
            let t = _mm512_slli_epi64::<17>(s[1]);
            s[2] = _mm512_xor_si512(s[2], s[0]);
            s[3] = _mm512_xor_si512(s[3], s[1]);
            s[1] = _mm512_xor_si512(s[1], s[2]);
            s[0] = _mm512_xor_si512(s[0], s[3]);
            s[2] = _mm512_xor_si512(s[2], t);
            s[3] = _mm512_rol_epi64::<45>(s[3]);
            out
        }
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
    /// normal at a time, with every kind of draw occurring; once with the lanes side by side
    /// where the CPU allows, once one at a time (the portable kernels forced).
    #[test]
    fn the_fast_path_draws_what_rand_distr_draws() {
        fast_path_draws_what_rand_distr_draws();
        real_results::stable::with_portable_kernels(true, fast_path_draws_what_rand_distr_draws);
    }

    fn fast_path_draws_what_rand_distr_draws() {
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
