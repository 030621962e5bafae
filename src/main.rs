fn main() {
    restore_default_sigpipe();
    std::process::exit(geowind::cli::main());
}

/// Rust ignores SIGPIPE, so `geowind city info x.npy | head -1` would panic in `println!` once
/// the reader goes away. Command-line tools should end quietly instead, as with the default
/// signal action.
fn restore_default_sigpipe() {
    #[cfg(unix)]
    {
        unsafe extern "C" {
            fn signal(signum: i32, handler: usize) -> usize;
        }
        const SIGPIPE: i32 = 13;
        const SIG_DFL: usize = 0;
        // SAFETY: setting the default action of one signal at start-up, before any threads.
        unsafe {
            signal(SIGPIPE, SIG_DFL);
        }
    }
}
