//! The `pcmf` command line: one file per command, each a few lines over a library call.

use anyhow::Result;
use clap::{Parser, Subcommand};

mod args;
mod bench;
mod build;
#[cfg(feature = "train")]
mod demo;
#[cfg(feature = "train")]
mod eval;
#[cfg(feature = "train")]
mod infer;
mod inspect;
mod render;
mod stats;
#[cfg(feature = "train")]
mod study;
#[cfg(feature = "train")]
mod train;
#[cfg(feature = "train")]
mod validate;

#[derive(Parser)]
#[command(name = "pcmf", version, about = "Training data for the point cloud module (PCM) of single-image 3D shape recovery")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Build(build::Args),
    Render(render::Args),
    BenchRender(bench::RenderArgs),
    BenchLoader(bench::LoaderArgs),
    Inspect(inspect::Args),
    Stats(stats::Args),
    #[cfg(feature = "train")]
    Train(train::Args),
    #[cfg(feature = "train")]
    Infer(infer::Args),
    #[cfg(feature = "train")]
    Eval(eval::Args),
    #[cfg(feature = "train")]
    Validate(validate::Args),
    #[cfg(feature = "train")]
    Study(study::Args),
    #[cfg(feature = "train")]
    Demo(demo::Args),
    #[cfg(feature = "train")]
    BenchTrain(bench::TrainArgs),
    Bench(bench::Args),
}

pub fn run() -> Result<()> {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => e.exit(), // --help, --version
        Err(e) => anyhow::bail!("{}", one_line(&e)),
    };
    match cli.command {
        Command::Build(a) => build::run(a),
        Command::Render(a) => render::run(a),
        Command::BenchRender(a) => bench::run_render(a),
        Command::BenchLoader(a) => bench::run_loader(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Stats(a) => stats::run(a),
        #[cfg(feature = "train")]
        Command::Train(a) => train::run(a),
        #[cfg(feature = "train")]
        Command::Infer(a) => infer::run(a),
        #[cfg(feature = "train")]
        Command::Eval(a) => eval::run(a),
        #[cfg(feature = "train")]
        Command::Validate(a) => validate::run(a),
        #[cfg(feature = "train")]
        Command::Study(a) => study::run(a),
        #[cfg(feature = "train")]
        Command::Demo(a) => demo::run(a),
        #[cfg(feature = "train")]
        Command::BenchTrain(a) => bench::run_train(a),
        Command::Bench(a) => bench::run(a),
    }
}

/// A command-line error on one line, as every other error: clap's own message with its
/// hint lines folded in and the closing "For more information, try '--help'." dropped.
fn one_line(e: &clap::Error) -> String {
    let text = e.render().to_string();
    let text = text.trim().trim_start_matches("error:").trim();
    let text = text.split("\n\nFor more information").next().unwrap_or(text);
    pcm_factory::util::one_line(text)
}
