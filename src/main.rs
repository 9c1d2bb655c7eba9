fn main() {
    // Die quietly on a closed pipe (`fixedpipe expand x.pipe | head`) like any Unix tool,
    // instead of panicking inside println!.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    fixedpipe::keep_freed_memory();
    fixedpipe::files::install_cleanup();
    std::process::exit(fixedpipe::cli::main());
}
