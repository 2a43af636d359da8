//! `morefusion`: the command-line front end of morefusion-rs.

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    // Every tensor of ours is made on the `--device` given; Burn itself uses its default device
    // in one place we call, `ModuleOptimizer::load_record` (the Adam state of `train --resume`,
    // moved to the parameters' device at the first step). With the wgpu feature compiled in
    // that default is a GPU adapter, so a CPU resume initialised Vulkan (and printed the
    // loader's XDG_RUNTIME_DIR complaints) for nothing: default to the CPU backend unless the
    // user chose another with BURN_DEVICE.
    if std::env::var_os("BURN_DEVICE").is_none() {
        // SAFETY: first statement of `main`, before any thread is started.
        unsafe { std::env::set_var("BURN_DEVICE", "flex") };
    }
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
