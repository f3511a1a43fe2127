//! The `tsph` binary.

use clap::Parser;

fn main() {
    let cli = tsph_cli::Cli::parse();
    #[cfg(feature = "mpi")]
    let mpi = tsph_cli::distributed::Mpi::init();
    let result = tsph_cli::run(cli);
    let code = result.as_ref().err().map(|e| (tsph_cli::report(e), e));
    #[cfg(feature = "mpi")]
    {
        if let Some((code, e)) = &code
            && mpi.ranks() > 1
            && !tsph_cli::met_by_every_rank(e)
        {
            mpi.abort(*code);
        }
        // MPI_Finalize, which every rank reaches
        drop(mpi);
    }
    if let Some((code, _)) = code {
        std::process::exit(code);
    }
}
