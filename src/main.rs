//! `pcmf`: the command line over the pcm-factory library. Parsing only; each subcommand
//! is one function in `cli`.

mod cli;

// mimalloc keeps freed pages for reuse: the factory allocates megabyte-sized buffers per
// frame, and with the system allocator each one is fresh memory (page faults on every frame).
// Built without transparent huge pages (`no_thp`): each fresh 2 MiB page was zeroed whole
// for a few pages' use (in alternated runs the factory up to 15 % slower with them, an
// evaluation's peak RSS 2.6 GB against 1.6; docs/performance.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    if let Err(e) = cli::run() {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
