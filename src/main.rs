//! `pcmf`: the command line over the pcm-factory library. Parsing only; each subcommand
//! is one function in `cli`.

mod cli;

fn main() {
    if let Err(e) = cli::run() {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
