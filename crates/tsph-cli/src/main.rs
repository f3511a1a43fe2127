//! The `tsph` binary.

use clap::Parser;

fn main() {
    let cli = tsph_cli::Cli::parse();
    if let Err(e) = tsph_cli::run(cli) {
        std::process::exit(tsph_cli::report(&e));
    }
}
