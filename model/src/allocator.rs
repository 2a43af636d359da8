//! Keeping freed tensor buffers in the process heap (glibc on Linux).
//!
//! glibc serves every allocation above its mmap threshold (at most 32 MiB) with a fresh `mmap`
//! and returns it to the kernel on `free`. A training step of the paper network allocates and
//! frees gigabytes of such buffers (activations, gradients, im2col tiles), so the kernel zeroes
//! every page again on first touch: `clear_page_erms` and page faults were about 9% of the
//! step's profile (`perf record`, paper preset, batch 16). With mmap and heap trimming off,
//! freed buffers are reused: the paper network's forward + backward took 60.7 s instead of
//! 69.5 s here (`morefusion bench-network --preset paper --batch 16 --iters 1`, one run each;
//! runs on this machine spread by about 10%), at the cost of the process keeping its peak heap
//! (5.0 -> 5.5 GiB peak RSS) until it exits.

/// Turn off mmap for large allocations and heap trimming, so that freed buffers are reused.
/// A no-op outside Linux with glibc. Call once at start-up, before large allocations.
pub fn keep_freed_buffers() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only changes allocator parameters; it is called before threads start
    // allocating large buffers and has no memory-safety preconditions.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, -1);
    }
}
