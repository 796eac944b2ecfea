use clap::Parser;

// Counts live heap bytes for `hatn bench`'s memory per vehicle; otherwise the system allocator.
#[global_allocator]
static ALLOCATOR: hatn::heap::CountingAllocator = hatn::heap::CountingAllocator;

fn main() -> std::process::ExitCode {
    let cli = hatn::cli::Cli::parse();
    // Warnings of the libraries (a model directory from before, say) on stderr; daemon mode
    // prints the same level.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new("warn"))
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
    match hatn::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // One clear line for the user: the whole context chain, no backtrace.
            eprintln!("hatn: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
