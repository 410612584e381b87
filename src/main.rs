//! The `handeye` command: a thin shell over the library (see `handeye --help`).

fn main() -> std::process::ExitCode {
    handeye::cli::main()
}
