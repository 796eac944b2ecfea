use clap::Parser;

// Counts live heap bytes for `hatn bench`'s memory per vehicle; otherwise the system allocator.
#[global_allocator]
static ALLOCATOR: hatn::heap::CountingAllocator = hatn::heap::CountingAllocator;

fn main() -> std::process::ExitCode {
    let cli = hatn::cli::Cli::parse();
    match hatn::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // One clear line for the user: the whole context chain, no backtrace.
            eprintln!("hatn: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
