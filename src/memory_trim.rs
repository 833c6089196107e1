//! Gives the memory of a burst back to the system under glibc's
//! allocator (the default build): freed chunks stay in glibc's per-thread
//! arenas until something trims them, so a background thread calls
//! `malloc_trim(0)` every `PLPP_MALLOC_TRIM_MS` milliseconds (default
//! 5000; 0: never) (docs/service.md, Memory). A build
//! with the `jemalloc` or `mimalloc` feature uses that allocator instead,
//! and this does nothing.

/// Starts the trimming thread (once, at start-up).
pub(crate) fn start() {
    #[cfg(all(
        target_os = "linux",
        target_env = "gnu",
        not(feature = "jemalloc"),
        not(feature = "mimalloc")
    ))]
    {
        // How often the arenas are trimmed: after a burst, RSS falls back
        // within about this long. The attack tests trim often, so that the
        // RSS they bound is what the server holds, not what it just freed.
        let period_ms = match std::env::var("PLPP_MALLOC_TRIM_MS") {
            Err(_) => 5000,
            Ok(v) => match v.trim().parse::<u64>() {
                Ok(ms) => ms,
                Err(_) => {
                    tracing::warn!(value = %v, "PLPP_MALLOC_TRIM_MS is not a whole number of milliseconds: using 5000");
                    5000
                }
            },
        };
        if period_ms == 0 {
            return;
        }
        let period = std::time::Duration::from_millis(period_ms);
        let spawned = std::thread::Builder::new()
            .name("malloc-trim".into())
            .spawn(move || loop {
                std::thread::sleep(period);
                // SAFETY: malloc_trim has no preconditions: it takes each
                // arena's own lock while it returns that arena's free pages
                // (madvise for free chunks inside the heap, sbrk for the
                // top), so it is safe beside allocations on other threads,
                // and it touches no memory the program owns.
                unsafe {
                    libc::malloc_trim(0);
                }
            });
        if let Err(e) = spawned {
            tracing::warn!(error = %e, "the malloc-trim thread did not start: freed memory stays in glibc's arenas");
        }
    }
}
