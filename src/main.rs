//! The `handeye` command: a thin shell over the library (see `handeye --help`). The command line
//! (`cli`) belongs to the binary: a library user gets the library without it.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
