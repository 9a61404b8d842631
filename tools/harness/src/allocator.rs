//! How the allocator treats the tensors of training (candle allocates a fresh buffer for every
//! intermediate of every gradient step).
//!
//! glibc serves a request above its mmap threshold (128 KiB at first, a 256 × 256 f32 tensor is
//! 256 KiB) with a fresh mapping, and returns it to the system when freed, so every gradient step
//! faulted its buffers in page by page again (a `perf record` of `pushctl sac train`: 15 % of the
//! time in the kernel's page faults and page clearing). Raising the mmap and trim thresholds keeps
//! freed memory in the heap for the next step. No well-kept crate wraps `mallopt`; a replacement
//! allocator would add a C build to the project for one setting.

/// Keeps freed memory in the process's heap (glibc: mmap threshold and trim threshold at 1 GiB,
/// the arena's top padded by 64 MiB); nothing elsewhere. It changes no result, only how often
/// memory is mapped and unmapped. Memory the process stops using stays its own until it exits,
/// which suits a training run.
#[allow(unsafe_code)]
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        const GIB: libc::c_int = 1 << 30;
        // SAFETY: mallopt only sets the allocator's tuning parameters; it takes no pointers and
        // glibc serialises it against concurrent allocations.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, GIB);
            libc::mallopt(libc::M_TRIM_THRESHOLD, GIB);
            libc::mallopt(libc::M_TOP_PAD, 64 << 20);
        }
    }
}
