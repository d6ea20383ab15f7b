//! The learner's own loops compiled for the widest vector instructions the CPU has, chosen at
//! run time (docs/agent.md Sec. 3, "DDPG in Rust memory"). The build's baseline is x86-64's
//! SSE2; [`widest`] runs a closure compiled again for AVX-512 or for AVX2 with FMA where the
//! CPU has them (pulp's safe dispatch), and the loops inlined into it vectorize for that
//! width.
//!
//! Every width gives the same bits: Rust forms no fused multiply-add that the source does not
//! write, and every sum here keeps its order (the dot products' eight running sums are
//! written out), so a wider register only does more of the same operations at once. A test in
//! `ddpg.rs` (`updates_at_the_widest_vector_width_have_the_baselines_bits`) holds DDPG's
//! updates to that.

#[cfg(test)]
thread_local! {
    /// Tests only: run [`widest`]'s closures as the baseline build compiled them.
    static BASELINE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` compiled for AVX-512 where the CPU has it, else for AVX2 and FMA, else as built.
///
/// Write the closure `#[inline(always)] || { … }`, and mark what it calls `#[inline(always)]`
/// too: only code inlined into the dispatched function is compiled for the wider width. LLVM
/// kept a plain closure of a few loops out of line, at the baseline, and nothing got faster
/// (docs/results/benchmarks.md, "DDPG's own loops at the CPU's vector width").
#[inline(always)]
pub fn widest<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(test)]
    if BASELINE.with(|b| b.get()) {
        return f();
    }
    pulp::Arch::new().dispatch(f)
}

/// What `f` returns with every [`widest`] inside it run as the baseline build compiled it.
#[cfg(test)]
pub fn at_baseline<R>(f: impl FnOnce() -> R) -> R {
    BASELINE.with(|b| b.set(true));
    let out = f();
    BASELINE.with(|b| b.set(false));
    out
}

/// Which width [`widest`] runs at on this CPU, for reports.
pub fn width() -> &'static str {
    match pulp::Arch::new() {
        #[cfg(target_arch = "x86_64")]
        pulp::Arch::V4(_) => "AVX-512",
        #[cfg(target_arch = "x86_64")]
        pulp::Arch::V3(_) => "AVX2 + FMA",
        _ => "baseline",
    }
}
