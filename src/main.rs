//! `pcmf`: the command line over the pcm-factory library. Parsing only; each subcommand
//! is one function in `cli`.

mod cli;

// mimalloc keeps freed pages for reuse: the factory allocates megabyte-sized buffers per
// frame, and with the system allocator each one is fresh memory (page faults on every frame).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    if let Err(e) = cli::run() {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
