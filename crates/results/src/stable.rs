//! Small things several crates need one definition of: a stable hash, the process's CPU
//! time, and the switch that forces the portable kernels.

use std::cell::Cell;
use std::sync::OnceLock;

/// FNV-1a's offset basis: the hash of no bytes.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0100_0000_01b3;

/// FNV-1a of `bytes`: a stable hash, the same on every build and platform, so the random
/// streams it names and the cache files it keys never change under a rebuild.
pub fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    fnv1a_from(FNV_OFFSET, bytes)
}

/// FNV-1a continued from `hash` over more `bytes`.
pub fn fnv1a_from(hash: u64, bytes: impl IntoIterator<Item = u8>) -> u64 {
    bytes
        .into_iter()
        .fold(hash, |h, b| (h ^ u64::from(b)).wrapping_mul(FNV_PRIME))
}

/// CPU seconds (user and system) and peak resident memory (MB) of `who`
/// (`libc::RUSAGE_SELF`, or `RUSAGE_CHILDREN`: the children that have ended and been waited
/// for); NaN where `getrusage` fails.
pub fn usage(who: libc::c_int) -> (f64, f64) {
    // SAFETY: getrusage writes into the zeroed struct we own.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(who, &mut usage) } != 0 {
        return (f64::NAN, f64::NAN);
    }
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    // ru_maxrss is in kilobytes on Linux.
    (
        secs(usage.ru_utime) + secs(usage.ru_stime),
        usage.ru_maxrss as f64 / 1024.0,
    )
}

/// The environment variable that, set to `1`, makes every kernel with a CPU-specific version
/// (the simulator's nucleus loops, the agent's matrix products, element-wise loops and
/// Langevin normals) run its portable one: the same bits, only slower. It exists so that the
/// portable code is tested on machines whose CPU would never select it.
pub const PORTABLE_KERNELS: &str = "REAL_PORTABLE_KERNELS";

thread_local! {
    static FORCED: Cell<Option<bool>> = const { Cell::new(None) };
}

/// Whether the kernels must take their portable versions: [`with_portable_kernels`] on this
/// thread, else [`PORTABLE_KERNELS`] set to `1`.
pub fn portable_kernels() -> bool {
    static FROM_ENV: OnceLock<bool> = OnceLock::new();
    FORCED.with(Cell::get).unwrap_or_else(|| {
        *FROM_ENV.get_or_init(|| std::env::var(PORTABLE_KERNELS).is_ok_and(|v| v == "1"))
    })
}

/// Runs `f` with the portable kernels forced (`portable`) or not on this thread, whatever
/// [`PORTABLE_KERNELS`] says: the tests run every bit-identity check both ways.
pub fn with_portable_kernels<T>(portable: bool, f: impl FnOnce() -> T) -> T {
    let before = FORCED.with(|c| c.replace(Some(portable)));
    let out = f();
    FORCED.with(|c| c.set(before));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_matches_the_reference_values() {
        // The FNV test suite: "" -> cbf29ce484222325, "a" -> af63dc4c8601ec8c,
        // "foobar" -> 85944171f73967e8.
        assert_eq!(fnv1a(*b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(*b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a(*b"foobar"), 0x8594_4171_f739_67e8);
        assert_eq!(fnv1a_from(fnv1a(*b"foo"), *b"bar"), fnv1a(*b"foobar"));
    }

    #[test]
    fn the_portable_switch_holds_for_its_closure_only() {
        let outside = portable_kernels();
        assert!(with_portable_kernels(true, portable_kernels));
        assert!(!with_portable_kernels(false, portable_kernels));
        assert_eq!(portable_kernels(), outside);
    }

    #[test]
    fn this_process_has_used_some_cpu() {
        let (cpu, rss) = usage(libc::RUSAGE_SELF);
        assert!(cpu > 0.0 && rss > 0.0, "{cpu} {rss}");
    }
}
