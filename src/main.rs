//! `morefusion`: the command-line front end of morefusion-rs.

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    morefusion_model::allocator::keep_freed_buffers();
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
